//! The jitter benchmark runs the shipped driver: its blocks are the driver's ticks, numbered
//! on from one block to the next, with the synthetic host's commands reaching the core. Only
//! counts are checked here; the timings belong to `knee-ctl bench`.

// Over the DPM: iceoryx2 services.
#![cfg(feature = "dpm")]

use firmware_sim::{CuttingConfig, HandConfig, RigParams, SimRig};
use knee_dsp::drive::bench::{jitter, JitterOptions};
use knee_dsp::drive::driver::{Driver, Part};
use knee_dsp::tick::monitor::SafeRegion;
use knee_dsp::wire::layout::command_flags;
use knee_dsp::wire::ports::{Allowed, HostPorts, HostWriters, TargetPorts, TargetWriters};
use knee_dsp::wire::run_files::remove_run_files;
use knee_dsp::{Command, TargetCore};

mod common;

#[test]
fn the_jitter_benchmark_times_the_driver_the_runs_use() {
    let prefix = format!("j{}", std::process::id());
    {
        let rig = SimRig::new(RigParams::default(), HandConfig::None, CuttingConfig::default(), 1, 625e-6);
        let x = rig.truth().x_m;
        let cfg = common::target_config(SafeRegion { centre_m: [x[0], x[1]], radius_m: 0.05, z_min_m: -0.05, z_max_m: 0.05 });
        let mut driver = Driver::new(TargetCore::new(cfg), rig).unwrap();
        let ports = TargetPorts::open(&prefix, TargetWriters { command: Allowed::First, hand: Allowed::First, handpiece: Allowed::Nobody }).unwrap();
        let observer = HostPorts::open(&prefix, "test-observer", HostWriters { handpiece: Allowed::Nobody, constraint: Allowed::Nobody }).unwrap();
        let mut arm = Command::safe();
        arm.flags = command_flags::SERVO_ENABLE | command_flags::REARM | command_flags::DEADMAN;
        arm.effort_limit = [1.0, 1.0, 10.0];
        let opts = JitterOptions { blocks: 2, block_ticks: 40, spin_ns: 0, setup: Default::default() };
        let report = jitter(&mut driver, &ports, arm, &opts).unwrap();
        assert_eq!(report.knee.compute.len(), 80, "every tick of both blocks ran on the real-time clock");
        assert_eq!(report.floor.lateness.len(), 80);
        for p in Part::ALL {
            assert_eq!(report.parts.histogram(p).len(), 40, "{p:?} timed once per tick of the parts block");
        }
        // 80 real-time ticks (plus the deadlines they skipped) and 40 simulated ones.
        let missed = report.knee_missed;
        assert_eq!(driver.next_tick(), 120 + missed);
        let last = observer.latest_state().unwrap().unwrap();
        assert_eq!(last.tick, driver.next_tick() - 1, "the driver published over the DPM");
        // At least the five host periods of the simulated block (real-time ticks may skip the
        // tick where the host's command lands).
        assert!(last.commands_accepted >= 5, "the synthetic host's commands reached the core: {}", last.commands_accepted);
        let json = report.to_json();
        for k in ["floor", "knee", "floor_missed", "knee_missed", "plant", "core", "parts", "realtime"] {
            assert!(!json[k].is_null(), "{k}");
        }
    }
    remove_run_files(&prefix).unwrap();
}
