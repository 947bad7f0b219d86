//! The inner law (docs/architecture.md §5, eqs. 5.23 and 5.31 with the integral of 5.3.1.2's note):
//!
//!   τ = K_p (θ_d − θ) + K_d (θ̇_d − θ̇) + clamp(K_i ∫(θ_d − θ) dt) + τ_ff + τ_wall,   |τ_i| ≤ τ_max,i
//!
//! where τ_wall is the wall's share at the inner rate ([`crate::tick::wall`]), zero without one.
//! The target adds its friction compensation to the host's part ([`host_law`]) and, while the
//! wall pushes, takes that sum's outward push up at the plane
//! ([`crate::tick::wall::without_outward_push`]) before τ_wall and the limit ([`limited`]).
//!
//! The integral runs only while the host sets `INTEGRAL_ENABLE`; otherwise it is reset, so it
//! never winds up outside zone III. While its output is at the clamp it stops integrating.

use crate::wire::layout::{command_flags, Command};
use nalgebra::{Matrix3, Vector3};

#[inline]
fn mat(m: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| m[i][j])
}

/// The law's effort for one tick with the wall's share, and the integrator's new state in
/// `integral` (the tests' shorthand; the tick adds the friction compensation and the take-up
/// between [`host_law`] and [`limited`]).
#[cfg(test)]
pub fn effort(cmd: &Command, q: &Vector3<f64>, dq: &Vector3<f64>, integral: &mut Vector3<f64>, tick_s: f64, tau_wall: &Vector3<f64>) -> Vector3<f64> {
    limited(cmd, &(host_law(cmd, q, dq, integral, tick_s) + tau_wall))
}

/// The host's part, K_p e + K_d ė + clamp(K_i ∫e dt) + τ_ff, before the target adds its own
/// (the wall, friction compensation) and before the effort limit.
pub fn host_law(cmd: &Command, q: &Vector3<f64>, dq: &Vector3<f64>, integral: &mut Vector3<f64>, tick_s: f64) -> Vector3<f64> {
    let e = Vector3::from(cmd.q_d) - q;
    let de = Vector3::from(cmd.dq_d) - dq;
    let mut tau = mat(&cmd.kp) * e + mat(&cmd.kd) * de + Vector3::from(cmd.tau_ff);
    if cmd.flags & command_flags::INTEGRAL_ENABLE != 0 {
        let ki = mat(&cmd.ki);
        let limit = Vector3::from(cmd.integral_limit);
        let candidate = *integral + e * tick_s;
        let mut u = ki * candidate;
        if (0..3).all(|i| u[i].abs() <= limit[i]) {
            *integral = candidate;
        } else {
            u = ki * *integral; // anti-windup: the integrator holds
        }
        tau += Vector3::from_fn(|i, _| u[i].clamp(-limit[i], limit[i]));
    } else {
        *integral = Vector3::zeros();
    }
    tau
}

/// |τ_i| ≤ τ_max,i, the command's effort limit.
#[inline]
pub fn limited(cmd: &Command, tau: &Vector3<f64>) -> Vector3<f64> {
    Vector3::from_fn(|i, _| tau[i].clamp(-cmd.effort_limit[i], cmd.effort_limit[i]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd() -> Command {
        let mut c = Command::safe();
        c.flags = command_flags::SERVO_ENABLE;
        c.kp = [[100.0, 10.0, 0.0], [10.0, 50.0, 0.0], [0.0, 0.0, 1000.0]];
        c.kd = [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 20.0]];
        c.effort_limit = [10.0, 10.0, 50.0];
        c
    }

    #[test]
    fn known_error_gives_known_torque() {
        let mut c = cmd();
        c.q_d = [0.01, -0.02, 0.003];
        c.tau_ff = [0.1, 0.0, -0.5];
        let mut i = Vector3::zeros();
        let tau = effort(&c, &Vector3::zeros(), &Vector3::new(0.5, 0.0, -0.01), &mut i, 1e-3, &Vector3::zeros());
        // Row 0: 100·0.01 + 10·(−0.02) − 2·0.5 + 0.1 = −0.1
        assert!((tau[0] - (-0.1)).abs() < 1e-12, "{tau}");
        // Row 1: 10·0.01 + 50·(−0.02) = −0.9
        assert!((tau[1] - (-0.9)).abs() < 1e-12);
        // Row 2: 1000·0.003 + 20·0.01 − 0.5 = 2.7
        assert!((tau[2] - 2.7).abs() < 1e-12);
    }

    #[test]
    fn effort_saturates_at_the_limit() {
        let mut c = cmd();
        c.q_d = [1.0, -1.0, 0.0];
        let tau = effort(&c, &Vector3::zeros(), &Vector3::zeros(), &mut Vector3::zeros(), 1e-3, &Vector3::zeros());
        assert_eq!(tau[0], 10.0);
        assert_eq!(tau[1], -10.0);
    }

    #[test]
    fn integral_is_clamped_and_stops_winding_up() {
        let mut c = cmd();
        c.kp = [[0.0; 3]; 3];
        c.kd = [[0.0; 3]; 3];
        c.ki = [[100.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]];
        c.integral_limit = [0.5, 0.5, 0.5];
        c.flags |= command_flags::INTEGRAL_ENABLE;
        c.q_d = [0.01, 0.0, 0.0];
        let mut integ = Vector3::zeros();
        let mut tau = Vector3::zeros();
        for _ in 0..10_000 {
            tau = effort(&c, &Vector3::zeros(), &Vector3::zeros(), &mut integ, 1e-3, &Vector3::zeros());
        }
        assert!((tau[0] - 0.5).abs() < 1e-3 + 1e-12, "{tau}");
        assert!(tau[0] <= 0.5);
        assert!(100.0 * integ[0] <= 0.5 + 1e-12, "integrator wound up: {}", integ[0]);
        // Reversing the error unwinds at once (no stored excess).
        c.q_d = [-0.01, 0.0, 0.0];
        let tau = effort(&c, &Vector3::zeros(), &Vector3::zeros(), &mut integ, 1e-3, &Vector3::zeros());
        assert!(tau[0] < 0.5);
        // Disabling the integral resets it.
        c.flags &= !command_flags::INTEGRAL_ENABLE;
        effort(&c, &Vector3::zeros(), &Vector3::zeros(), &mut integ, 1e-3, &Vector3::zeros());
        assert_eq!(integ, Vector3::zeros());
    }
}
