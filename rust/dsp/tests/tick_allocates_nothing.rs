//! The hot path — rig read, command offer, law, rig write, telemetry block — allocates nothing.

use firmware_sim::{CuttingConfig, HandConfig, RigParams, SimRig};
use knee_dsp::drive::cycle::{run_tick, TelemetryBuilder};
use knee_dsp::wire::layout::command_flags;
use knee_dsp::tick::monitor::SafeRegion;
use knee_dsp::{Command, TargetCore};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

mod common;

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_tick_allocates_nothing() {
    let params = RigParams::default();
    let cfg = common::target_config(SafeRegion { centre_m: [0.13, 0.157], radius_m: 0.023, z_min_m: -0.03, z_max_m: 0.03 });
    let hand = HandConfig::Eq617 { force_n: 10.0, noise_n: 10.0, centre_m: [0.13, 0.157], boundary_radius_m: 0.02, start_s: 0.0, resample_s: 0.001 };
    let mut rig = SimRig::new(params, hand, CuttingConfig { b_n_s_per_m: 10.0 }, 1, 625e-6);
    let mut core = TargetCore::new(cfg);
    let mut cmd = Command::safe();
    cmd.flags = command_flags::SERVO_ENABLE | command_flags::REARM | command_flags::CUTTER | command_flags::INTEGRAL_ENABLE | command_flags::DEADMAN;
    cmd.kp = [[1350.0, 0.0, 0.0], [0.0, 1350.0, 0.0], [0.0, 0.0, 2e4]];
    cmd.ki = [[10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 10.0]];
    cmd.integral_limit = [1.0; 3];
    cmd.effort_limit = [8.0, 8.0, 60.0];
    cmd.q_d = [0.0, core::f64::consts::FRAC_PI_2, 0.0];
    let mut telemetry = TelemetryBuilder::default();
    let mut sent = 0;
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    for tick in 0..1000u64 {
        cmd.seq = tick + 1;
        let t = tick as f64 * 625e-6;
        let state = run_tick(&mut core, &mut rig, tick, t, t, |core| {
            let _ = core.offer(&cmd, tick, t);
        });
        telemetry.push(&state, |_| sent += 1);
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert_eq!(after - before, 0, "the hot path allocated");
    assert!(!core.is_safe(), "the law must have run armed, not in the safe state");
    assert!(sent > 0);
}
