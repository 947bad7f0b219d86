//! Command validation: the target applies no command that fails these checks (docs/architecture.md §4).

use crate::tick::limits::{WALL_CURVATURE_PER_M_MAX, WALL_DAMPING_N_S_PER_M_MAX, WALL_NORMAL_UNIT_TOLERANCE, WALL_POINT_M_ABS_MAX, WALL_STIFFNESS_N_PER_M_MAX};
use crate::wire::layout::{command_flags, Command, Rejection, SafeCause, LAYOUT_VERSION};
use knee_hal::JOINTS;
use serde::{Deserialize, Serialize};

/// What the target accepts. Rows of the gain matrices are bounded per joint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandBounds {
    /// Largest |K_p| entry in joint i's row, N·m/rad (N/m for Z).
    pub kp_max: [f64; JOINTS],
    pub kd_max: [f64; JOINTS],
    pub ki_max: [f64; JOINTS],
    /// Largest effort limit (and integral clamp) a command may ask for.
    pub effort_max: [f64; JOINTS],
    pub watchdog_min_s: f64,
    pub watchdog_max_s: f64,
    /// The stiffest and most damped wall a command may ask for (0: no wall), N/m and N·s/m;
    /// at most [`WALL_STIFFNESS_N_PER_M_MAX`] and [`WALL_DAMPING_N_S_PER_M_MAX`].
    #[serde(default)]
    pub wall_stiffness_max_n_per_m: f64,
    #[serde(default)]
    pub wall_damping_max_n_s_per_m: f64,
}

fn finite3(a: &[f64; 3]) -> bool {
    a.iter().all(|x| x.is_finite())
}

fn gains_ok(m: &[[f64; 3]; 3], max: &[f64; 3]) -> bool {
    (0..3).all(|i| m[i][i] >= 0.0 && (0..3).all(|j| m[i][j].abs() <= max[i]))
}

/// Checks `cmd` against the bounds and the last accepted sequence number; `friction_model`:
/// the target has a friction model for the FRICTION bit to use.
pub fn validate(cmd: &Command, last_seq: Option<u64>, b: &CommandBounds, friction_model: bool) -> Result<(), Rejection> {
    if cmd.layout_version != LAYOUT_VERSION {
        return Err(Rejection::LayoutVersion);
    }
    if cmd.flags & !command_flags::ALL != 0 {
        return Err(Rejection::UnknownFlags);
    }
    if cmd.flags & command_flags::FAULT != 0 && SafeCause::from_fault_code(cmd.fault_code).is_none() {
        return Err(Rejection::UnknownFaultCode);
    }
    let mats = [&cmd.kp, &cmd.kd, &cmd.ki];
    let finite = cmd.host_time_s.is_finite()
        && cmd.watchdog_s.is_finite()
        && [&cmd.q_d, &cmd.dq_d, &cmd.integral_limit, &cmd.tau_ff, &cmd.effort_limit].iter().all(|a| finite3(a))
        && mats.iter().all(|m| m.iter().all(finite3))
        && finite3(&cmd.wall_point_m)
        && finite3(&cmd.wall_normal)
        && cmd.wall_stiffness_n_per_m.is_finite()
        && cmd.wall_damping_n_s_per_m.is_finite()
        && finite3(&cmd.wall_tangent)
        && cmd.wall_curvature_per_m.is_finite();
    if !finite {
        return Err(Rejection::NonFinite);
    }
    if !(gains_ok(&cmd.kp, &b.kp_max) && gains_ok(&cmd.kd, &b.kd_max) && gains_ok(&cmd.ki, &b.ki_max)) {
        return Err(Rejection::GainOutOfBounds);
    }
    let within = |a: &[f64; 3]| (0..3).all(|i| a[i] >= 0.0 && a[i] <= b.effort_max[i]);
    if !within(&cmd.effort_limit) || !within(&cmd.integral_limit) || !(0..3).all(|i| cmd.tau_ff[i].abs() <= b.effort_max[i]) {
        return Err(Rejection::EffortLimitOutOfBounds);
    }
    if !(cmd.watchdog_s >= b.watchdog_min_s && cmd.watchdog_s <= b.watchdog_max_s) {
        return Err(Rejection::WatchdogOutOfBounds);
    }
    if cmd.flags & command_flags::WALL != 0 {
        let unit = |a: &[f64; 3]| ((a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt() - 1.0).abs() <= WALL_NORMAL_UNIT_TOLERANCE;
        let (n, t) = (cmd.wall_normal, cmd.wall_tangent);
        let k = (0.0..=b.wall_stiffness_max_n_per_m.min(WALL_STIFFNESS_N_PER_M_MAX)).contains(&cmd.wall_stiffness_n_per_m);
        let d = (0.0..=b.wall_damping_max_n_s_per_m.min(WALL_DAMPING_N_S_PER_M_MAX)).contains(&cmd.wall_damping_n_s_per_m);
        // A bend needs its direction: a unit tangent normal to n. A plane needs none (zero).
        let kappa = cmd.wall_curvature_per_m;
        let tangent = if t == [0.0; 3] {
            kappa == 0.0
        } else {
            unit(&t) && (n[0] * t[0] + n[1] * t[1] + n[2] * t[2]).abs() <= WALL_NORMAL_UNIT_TOLERANCE
        };
        let bend = kappa.abs() <= WALL_CURVATURE_PER_M_MAX && tangent;
        let near = cmd.wall_point_m.iter().all(|c| c.abs() <= WALL_POINT_M_ABS_MAX);
        if !(unit(&n) && k && d && bend && near) {
            return Err(Rejection::WallOutOfBounds);
        }
    }
    if cmd.flags & command_flags::FRICTION != 0 && !friction_model {
        return Err(Rejection::FrictionNotConfigured);
    }
    if let Some(last) = last_seq {
        if cmd.seq <= last {
            return Err(Rejection::StaleSequence);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bounds() -> CommandBounds {
        CommandBounds {
            kp_max: [5000.0, 5000.0, 1e5],
            kd_max: [50.0, 50.0, 2000.0],
            ki_max: [1e4, 1e4, 1e6],
            effort_max: [13.0, 13.0, 100.0],
            watchdog_min_s: 0.002,
            watchdog_max_s: 1.0,
            wall_stiffness_max_n_per_m: 5e5,
            wall_damping_max_n_s_per_m: 2e3,
        }
    }

    fn good() -> Command {
        let mut c = Command::safe();
        c.seq = 10;
        c.kp[0][0] = 1350.0;
        c.effort_limit = [8.0, 8.0, 60.0];
        c
    }

    #[test]
    fn a_good_command_passes() {
        assert_eq!(validate(&good(), Some(9), &bounds(), false), Ok(()));
    }

    #[test]
    fn nan_and_inf_are_refused() {
        let mut c = good();
        c.kd[2][1] = f64::NAN;
        assert_eq!(validate(&c, None, &bounds(), false), Err(Rejection::NonFinite));
        let mut c = good();
        c.q_d[0] = f64::INFINITY;
        assert_eq!(validate(&c, None, &bounds(), false), Err(Rejection::NonFinite));
    }

    #[test]
    fn out_of_bound_gains_and_limits_are_refused() {
        let mut c = good();
        c.kp[1][0] = 6000.0;
        assert_eq!(validate(&c, None, &bounds(), false), Err(Rejection::GainOutOfBounds));
        let mut c = good();
        c.kd[0][0] = -1.0;
        assert_eq!(validate(&c, None, &bounds(), false), Err(Rejection::GainOutOfBounds));
        let mut c = good();
        c.effort_limit[2] = 1000.0;
        assert_eq!(validate(&c, None, &bounds(), false), Err(Rejection::EffortLimitOutOfBounds));
        let mut c = good();
        c.watchdog_s = 10.0;
        assert_eq!(validate(&c, None, &bounds(), false), Err(Rejection::WatchdogOutOfBounds));
    }

    #[test]
    fn stale_sequence_and_wrong_layout_are_refused() {
        assert_eq!(validate(&good(), Some(10), &bounds(), false), Err(Rejection::StaleSequence));
        assert_eq!(validate(&good(), Some(11), &bounds(), false), Err(Rejection::StaleSequence));
        let mut c = good();
        c.layout_version = 99;
        assert_eq!(validate(&c, None, &bounds(), false), Err(Rejection::LayoutVersion));
        let mut c = good();
        c.flags = 1 << 20;
        assert_eq!(validate(&c, None, &bounds(), false), Err(Rejection::UnknownFlags));
        let mut c = good();
        c.flags = command_flags::FAULT;
        c.fault_code = 77;
        assert_eq!(validate(&c, None, &bounds(), false), Err(Rejection::UnknownFaultCode));
        let mut c = good();
        c.flags = command_flags::FRICTION;
        assert_eq!(validate(&c, None, &bounds(), false), Err(Rejection::FrictionNotConfigured));
        assert_eq!(validate(&c, None, &bounds(), true), Ok(()));
    }

    #[test]
    fn a_wall_needs_a_unit_normal_and_gains_within_the_bounds() {
        let mut c = good();
        c.flags |= command_flags::WALL;
        c.wall_normal = [0.0, 1.0, 0.0];
        c.wall_stiffness_n_per_m = 2e5;
        c.wall_damping_n_s_per_m = 100.0;
        assert_eq!(validate(&c, None, &bounds(), false), Ok(()));
        for bad in [[0.0, 0.0, 0.0], [0.0, 1.01, 0.0], [f64::NAN, 1.0, 0.0]] {
            let mut w = c;
            w.wall_normal = bad;
            assert!(validate(&w, None, &bounds(), false).is_err(), "{bad:?}");
        }
        let mut w = c;
        w.wall_stiffness_n_per_m = 6e5; // above this scenario's bound
        assert_eq!(validate(&w, None, &bounds(), false), Err(Rejection::WallOutOfBounds));
        w.wall_stiffness_n_per_m = -1.0;
        assert_eq!(validate(&w, None, &bounds(), false), Err(Rejection::WallOutOfBounds));
        let mut w = c;
        w.wall_damping_n_s_per_m = 1e9;
        assert_eq!(validate(&w, None, &bounds(), false), Err(Rejection::WallOutOfBounds));
        // A bend: at most the sharpest allowed, along a unit tangent normal to n.
        let mut w = c;
        w.wall_curvature_per_m = 50.0;
        assert_eq!(validate(&w, None, &bounds(), false), Err(Rejection::WallOutOfBounds), "a bend with no tangent");
        w.wall_tangent = [1.0, 0.0, 0.0];
        assert_eq!(validate(&w, None, &bounds(), false), Ok(()));
        w.wall_curvature_per_m = -50.0;
        assert_eq!(validate(&w, None, &bounds(), false), Ok(()));
        for bad in [[0.0, 1.0, 0.0], [0.8, 0.6, 0.0], [2.0, 0.0, 0.0]] {
            w.wall_tangent = bad;
            assert_eq!(validate(&w, None, &bounds(), false), Err(Rejection::WallOutOfBounds), "{bad:?}");
        }
        // A plane may carry its tangent, but not one that is neither zero nor unit.
        w.wall_curvature_per_m = 0.0;
        w.wall_tangent = [1.0, 0.0, 0.0];
        assert_eq!(validate(&w, None, &bounds(), false), Ok(()));
        w.wall_tangent = [1e200, 0.0, 0.0];
        assert_eq!(validate(&w, None, &bounds(), false), Err(Rejection::WallOutOfBounds));
        // The model's point must be in the robot's workspace.
        let mut far = c;
        far.wall_point_m = [0.0, -WALL_POINT_M_ABS_MAX * 1.01, 0.0];
        assert_eq!(validate(&far, None, &bounds(), false), Err(Rejection::WallOutOfBounds));
        far.wall_point_m = [1e306, 0.0, 0.0];
        assert_eq!(validate(&far, None, &bounds(), false), Err(Rejection::WallOutOfBounds));
        w.wall_tangent = [1.0, 0.0, 0.0];
        w.wall_curvature_per_m = WALL_CURVATURE_PER_M_MAX * 1.01;
        assert_eq!(validate(&w, None, &bounds(), false), Err(Rejection::WallOutOfBounds));
        w.wall_curvature_per_m = f64::NAN;
        assert_eq!(validate(&w, None, &bounds(), false), Err(Rejection::NonFinite));
        // Without the WALL bit the model is not used, but it must still be finite.
        let mut w = c;
        w.flags &= !command_flags::WALL;
        w.wall_stiffness_n_per_m = 6e5;
        assert_eq!(validate(&w, None, &bounds(), false), Ok(()));
        w.wall_point_m[0] = f64::INFINITY;
        assert_eq!(validate(&w, None, &bounds(), false), Err(Rejection::NonFinite));
    }
}
