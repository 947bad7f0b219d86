//! The simulated operator's hand (eq. 5.49) end to end: over the `hand` service into the
//! real-time loop and the rig, and through the lockstep's `set_hand`, with the same checks.

// Over the DPM: iceoryx2 services.
#![cfg(feature = "dpm")]

use core::time::Duration;
use firmware_sim::{CuttingConfig, HandConfig, RigParams, SimRig};
use knee_dsp::drive::driver::Driver;
use knee_dsp::drive::lockstep::Lockstep;
use knee_dsp::drive::realtime::{run, RealtimeOptions};
use knee_dsp::tick::hand_input::HandRejection;
use knee_dsp::tick::monitor::SafeRegion;
use knee_dsp::wire::layout::command_flags;
use knee_dsp::wire::layout::HandInput;
use knee_dsp::wire::ports::{Allowed, HandWriter, HostPorts, HostWriters, TargetPorts, TargetWriters};
use knee_dsp::wire::run_files::remove_run_files;
use knee_dsp::{Command, TargetConfig, TargetCore};

mod common;

const SPRING: HandConfig = HandConfig::Spring { stiffness_n_per_m: 500.0, damping_n_s_per_m: 5.0, force_limit_n: 15.0 };

fn config(centre: [f64; 2]) -> TargetConfig {
    common::target_config(SafeRegion { centre_m: centre, radius_m: 0.05, z_min_m: -0.05, z_max_m: 0.05 })
}

fn spring_rig() -> (SimRig, [f64; 3]) {
    let rig = SimRig::new(RigParams::default(), SPRING, CuttingConfig::default(), 1, 625e-6);
    let x = rig.truth().x_m;
    (rig, x)
}

#[test]
fn the_hand_service_carries_the_newest_anchor_into_the_loop() {
    let prefix = format!("h{}", std::process::id());
    {
        let (rig, x0) = spring_rig();
        {
            let writer = HandWriter::open(&prefix, "test-hand").unwrap();
            let only = TargetWriters { command: Allowed::Nobody, hand: Allowed::Only(writer.publisher_id()), handpiece: Allowed::Nobody };
            let target = TargetPorts::open(&prefix, only).unwrap();
            // Latest value: of three samples the target sees the last.
            for seq in 1..=3 {
                writer.publish(&HandInput::new(seq, [0.1, 0.1, seq as f64 * 1e-3], true)).unwrap();
            }
            let got = target.latest_hand().unwrap().unwrap();
            assert_eq!((got.seq, got.anchor_m[2]), (3, 3e-3));
            assert!(target.latest_hand().unwrap().is_none());
            // Another process may not write while the run's writer lives, and one that takes
            // the slot after it is gone is refused and counted.
            let e = HandWriter::open(&prefix, "test-intruder").err().expect("a second hand publisher must be refused");
            assert!(e.contains("one publisher"), "{e}");
            drop(writer);
            let intruder = HandWriter::open(&prefix, "test-intruder").unwrap();
            intruder.publish(&HandInput::new(4, [0.1, 0.1, 0.0], true)).unwrap();
            assert!(target.latest_hand().unwrap().is_none(), "a stale writer's sample must not reach the loop");
            assert_eq!(target.intake_counts().foreign_hands, 1);
        }
        // The loop's own writers: the first to send is taken (the thread's).
        let target = TargetPorts::open(&prefix, TargetWriters { command: Allowed::First, hand: Allowed::First, handpiece: Allowed::Nobody }).unwrap();

        // The loop: a valid anchor 10 mm beyond the cutter, then an invalid one that must not land.
        let mut driver = Driver::new(TargetCore::new(config([x0[0], x0[1]])), rig).unwrap();
        let p = prefix.clone();
        // Paced by the loop's own ticks (read from its state), not by the wall clock, and ended
        // by a STOP command once both samples have been through it.
        let hand_thread = std::thread::spawn(move || {
            let writer = HandWriter::open(&p, "test-hand-2").unwrap();
            let observer = HostPorts::open(&p, "test-observer", HostWriters { handpiece: Allowed::Nobody, constraint: Allowed::Nobody }).unwrap();
            let mut tick = 0;
            let mut wait_until = |t: u64| {
                while tick < t {
                    if let Some(s) = observer.latest_state().unwrap() {
                        tick = s.tick;
                    }
                    std::thread::sleep(Duration::from_millis(1));
                }
                tick
            };
            let t = wait_until(50);
            writer.publish(&HandInput::new(10, [x0[0] + 0.01, x0[1], x0[2]], true)).unwrap();
            let t = wait_until(t + 300); // the spring's force settles in the sensor's filter
            writer.publish(&HandInput::new(11, [f64::NAN, 0.0, 0.0], true)).unwrap();
            wait_until(t + 50);
            let mut stop = Command::safe();
            stop.seq = 1;
            stop.flags = command_flags::STOP;
            observer.publish(&stop).unwrap();
        });
        // The robot stays braked (no host arms it): the force sensor still feels the hand. The
        // tick limit is only a safety net (16 s).
        let report = run(&mut driver, &target, &RealtimeOptions { spin_ns: 0, max_ticks: Some(25_600), setup: Default::default() }).unwrap();
        hand_thread.join().unwrap();
        drop(target);
        assert_eq!((report.hands_accepted, report.hands_rejected), (1, 1));
        let f = report.final_state.force_n;
        assert!((f[0] - 5.0).abs() < 0.5 && f[1].abs() < 0.5, "the sensor should read 500 N/m × 10 mm along +x: {f:?}");
        assert!((driver.rig().truth().hand_force_n[0] - 5.0).abs() < 1e-6);
    }
    remove_run_files(&prefix).unwrap();
}

#[test]
fn lockstep_hand_pulls_the_cutter_and_refuses_invalid_anchors() {
    let (rig, x0) = spring_rig();
    let core = TargetCore::new(config([x0[0], x0[1]]));
    let mut ls = Lockstep::new(core, rig, 1).unwrap();
    let mut cmd = Command::safe();
    cmd.flags = command_flags::SERVO_ENABLE | command_flags::REARM | command_flags::DEADMAN;
    // Zone I of the thesis's implicit control: no stiffness, some damping.
    cmd.kd = [[2.7, 0.0, 0.0], [0.0, 2.7, 0.0], [0.0, 0.0, 300.0]];
    cmd.effort_limit = [8.0, 8.0, 60.0];
    let anchor = [x0[0] + 0.01, x0[1] - 0.005, x0[2]];
    ls.set_hand(&HandInput::new(1, anchor, true)).unwrap();
    assert_eq!(ls.set_hand(&HandInput::new(2, [0.0, 0.0, 7.0], true)), Err(HandRejection::OutsideBox));
    for seq in 1..=400 {
        cmd.seq = seq;
        if seq > 1 {
            cmd.flags &= !command_flags::REARM;
        }
        ls.step(Some(&cmd));
    }
    let x = ls.rig().truth().x_m;
    let (d0, d1) = ((anchor[0] - x0[0]).hypot(anchor[1] - x0[1]), (anchor[0] - x[0]).hypot(anchor[1] - x[1]));
    // It stops where the spring's pull falls below the joints' stiction (0.45 N·m, 6.2).
    assert!(d1 < 0.5 * d0, "the cutter should follow the hand: {:.2} mm from it, was {:.2} mm", d1 * 1e3, d0 * 1e3);
    assert_eq!(ls.hand_counts(), (1, 1));
    // Off the handle: no force.
    ls.set_hand(&HandInput::new(3, anchor, false)).unwrap();
    cmd.seq += 1;
    ls.step(Some(&cmd));
    assert_eq!(ls.rig().truth().hand_force_n, [0.0; 3]);
}
