//! What the integration tests share: a valid target configuration for the shipped thesis rig.

use firmware_sim::RigParams;
use knee_dsp::tick::monitor::{MonitorConfig, SafeRegion};
use knee_dsp::tick::validate::CommandBounds;
use knee_dsp::TargetConfig;

/// Ts2 = 625 µs, Ts1 = 8 ticks, the thesis rig's I/O, the position monitor's region `region`.
pub fn target_config(region: SafeRegion) -> TargetConfig {
    TargetConfig {
        ts2_s: 625e-6,
        ticks_per_host: 8,
        ts1_s: None,
        compute_delay_ticks: 0.0,
        velocity_filter_hz: 150.0,
        velocity_window_s: 625e-6,
        handpiece_timeout_s: None,
        bounds: CommandBounds {
            kp_max: [5000.0, 5000.0, 1e5],
            kd_max: [50.0, 50.0, 2000.0],
            ki_max: [1e4, 1e4, 1e6],
            effort_max: [13.0, 13.0, 100.0],
            watchdog_min_s: 0.002,
            watchdog_max_s: 1.0,
            wall_stiffness_max_n_per_m: 5e5,
            wall_damping_max_n_s_per_m: 2e3,
        },
        friction: None,
        wall_hand_force_share: 0.0,
        monitor: MonitorConfig { force_limit_n: 25.0, region, l1_m: 0.13, l2_m: 0.157 },
        io: RigParams::default().io,
    }
}
