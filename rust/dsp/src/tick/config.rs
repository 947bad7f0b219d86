//! The target's configuration (from the resolved scenario, as JSON).

use crate::tick::limits::{
    COMMAND_BOUND_MIN, HANDPIECE_TIMEOUT_S_MAX, HANDPIECE_TIMEOUT_TICKS_MIN, TICKS_PER_HOST_MIN, TS2_S_MAX, TS2_S_MIN, VELOCITY_FILTER_HZ_ABOVE,
    VELOCITY_WINDOW_S_ABOVE, VELOCITY_WINDOW_S_MAX, WALL_DAMPING_N_S_PER_M_MAX, WALL_STIFFNESS_N_PER_M_MAX, WATCHDOG_S_ABOVE,
};
use crate::tick::monitor::MonitorConfig;
use crate::tick::validate::CommandBounds;
use knee_hal::IoConfig;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetConfig {
    /// Inner period Ts2, s.
    pub ts2_s: f64,
    /// Ticks per host period: Ts1 = ticks_per_host × Ts2. The host's wake-up event fires
    /// every `ticks_per_host` ticks.
    pub ticks_per_host: u32,
    /// Cut-off of the velocity filter, Hz.
    pub velocity_filter_hz: f64,
    /// Span of the encoder-count difference behind θ̇, s.
    pub velocity_window_s: f64,
    /// With a handpiece on the run's CAN bus: the `handpiece` service must deliver a fresh
    /// valid sample at least this often or the target goes safe, s. None: no handpiece.
    #[serde(default)]
    pub handpiece_timeout_s: Option<f64>,
    pub bounds: CommandBounds,
    pub monitor: MonitorConfig,
    pub io: IoConfig,
}

impl TargetConfig {
    pub fn from_json(text: &str) -> Result<TargetConfig, String> {
        let c: TargetConfig = serde_json::from_str(text).map_err(|e| format!("target config: {e}"))?;
        c.validate()?;
        Ok(c)
    }

    /// This configuration for a rig with I/O scales `rig_io`: one set of scales for both ends
    /// of the wire (a real rig's would come from its file).
    pub fn for_rig(self, rig_io: &IoConfig) -> Result<TargetConfig, String> {
        if &self.io != rig_io {
            return Err("target io differs from the rig file's io; give the rig's [io] to both".into());
        }
        Ok(self)
    }

    pub fn validate(&self) -> Result<(), String> {
        if !(self.ts2_s.is_finite() && (TS2_S_MIN..=TS2_S_MAX).contains(&self.ts2_s)) {
            return Err(format!("ts2_s = {}: the inner period must be between {:.0} µs and {:.0} ms", self.ts2_s, TS2_S_MIN * 1e6, TS2_S_MAX * 1e3));
        }
        // One tick per host period (Ts2 = Ts1) is allowed for Fig. 6.11's study; the host's
        // scenario check refuses it for real-time runs.
        if self.ticks_per_host < TICKS_PER_HOST_MIN {
            return Err(format!("ticks_per_host: must be at least {TICKS_PER_HOST_MIN} inner period per host period"));
        }
        if !(self.velocity_filter_hz.is_finite() && self.velocity_filter_hz > VELOCITY_FILTER_HZ_ABOVE) {
            return Err("velocity_filter_hz: must be a positive frequency".into());
        }
        if !(self.velocity_window_s.is_finite() && self.velocity_window_s > VELOCITY_WINDOW_S_ABOVE && self.velocity_window_s <= VELOCITY_WINDOW_S_MAX) {
            return Err(format!("velocity_window_s: must be a positive time up to {:.0} ms", VELOCITY_WINDOW_S_MAX * 1e3));
        }
        if let Some(t) = self.handpiece_timeout_s {
            let lo = HANDPIECE_TIMEOUT_TICKS_MIN as f64 * self.ts2_s;
            if !(t.is_finite() && t >= lo && t <= HANDPIECE_TIMEOUT_S_MAX) {
                return Err(format!("handpiece_timeout_s = {t}: must be between {HANDPIECE_TIMEOUT_TICKS_MIN} inner periods and {HANDPIECE_TIMEOUT_S_MAX} s"));
            }
        }
        let b = &self.bounds;
        for (name, a) in [("kp_max", b.kp_max), ("kd_max", b.kd_max), ("ki_max", b.ki_max), ("effort_max", b.effort_max)] {
            if a.iter().any(|x| !(x.is_finite() && *x >= COMMAND_BOUND_MIN)) {
                return Err(format!("bounds.{name}: every entry must be zero or positive"));
            }
        }
        if !(b.watchdog_min_s > WATCHDOG_S_ABOVE && b.watchdog_min_s <= b.watchdog_max_s && b.watchdog_max_s.is_finite()) {
            return Err("bounds.watchdog_min_s/watchdog_max_s: need 0 < min ≤ max".into());
        }
        if !(0.0..=WALL_STIFFNESS_N_PER_M_MAX).contains(&b.wall_stiffness_max_n_per_m) {
            return Err(format!("bounds.wall_stiffness_max_n_per_m: must be between 0 and {WALL_STIFFNESS_N_PER_M_MAX:.0} N/m"));
        }
        if !(0.0..=WALL_DAMPING_N_S_PER_M_MAX).contains(&b.wall_damping_max_n_s_per_m) {
            return Err(format!("bounds.wall_damping_max_n_s_per_m: must be between 0 and {WALL_DAMPING_N_S_PER_M_MAX:.0} N·s/m"));
        }
        self.monitor.validate()?;
        self.io.validate()
    }
}
