//! Friction compensation for the free zone (beyond the thesis, docs/wall.md "The free zone").
//!
//! The rig's joints stick (up to the break-away level s) and slide against Coulomb friction c
//! (the plant's stick–slip model). The thesis measured 3.5 N of hand force to start the cutter
//! moving in zone I with implicit control (7.3). The target cancels a share γ < 1 of the
//! friction of the rig's identified model (`knee-ctl identify --friction`):
//!
//! - sliding (|θ̇| at or above the joint's velocity band): γ c sgn θ̇, which leaves (1 − γ) c
//!   to slow a joint the hand lets go of, so it cannot drift;
//! - still: γ s sat(τ_h / ((1 − γ) s)), where τ_h = Jᵀ F is the hand's force at the sensor
//!   mapped to the joint (eq. 5.31's transpose). The joint then breaks away once
//!   |τ_h| > (1 − γ) s, at a (1 − γ)-th of the force it took, and with no hand force there
//!   is no compensation at all, so nothing moves a resting joint;
//! - in between, the two blend linearly in |θ̇| across the band.
//!
//! The host asks for it with the command's FRICTION bit (in zone I); the target refuses the
//! bit when its configuration carries no model.

use crate::tick::limits::{FRICTION_SHARE_MAX, FRICTION_VELOCITY_BAND_ABOVE};
use knee_hal::JOINTS;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// The rig's identified friction and the share of it the target cancels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrictionModel {
    /// Sliding (Coulomb) friction per joint: N·m, N·m, N.
    pub coulomb_effort: [f64; JOINTS],
    /// Break-away (stiction) level per joint, at least the sliding one: N·m, N·m, N.
    pub stiction_effort: [f64; JOINTS],
    /// Below this speed a joint counts as (partly) still: rad/s, rad/s, m/s.
    pub velocity_band: [f64; JOINTS],
    /// γ, the share of the model cancelled: 0 ..= [`FRICTION_SHARE_MAX`] (never all of it).
    pub share: f64,
}

impl FrictionModel {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.share.is_finite() && (0.0..=FRICTION_SHARE_MAX).contains(&self.share)) {
            return Err(format!("friction.share = {}: must be between 0 and {FRICTION_SHARE_MAX} (a share of 1 or more would drift)", self.share));
        }
        for j in 0..JOINTS {
            let (c, s, v) = (self.coulomb_effort[j], self.stiction_effort[j], self.velocity_band[j]);
            if !(c.is_finite() && c >= 0.0) {
                return Err(format!("friction.coulomb_effort[{j}] = {c}: must be zero or positive"));
            }
            if !(s.is_finite() && s >= c) {
                return Err(format!("friction.stiction_effort[{j}] = {s}: must be at least coulomb_effort[{j}] = {c} (break-away exceeds sliding friction)"));
            }
            if !(v.is_finite() && v > FRICTION_VELOCITY_BAND_ABOVE) {
                return Err(format!("friction.velocity_band[{j}] = {v}: must be a positive speed"));
            }
        }
        Ok(())
    }

    /// The compensating effort at joint velocity `dq`, with the measured hand force `force_n`
    /// (base frame) acting through the Jacobian `jac` of eq. 6.4.
    #[inline]
    pub fn effort(&self, jac: &Matrix3<f64>, dq: &Vector3<f64>, force_n: &Vector3<f64>) -> Vector3<f64> {
        let tau_hand = jac.transpose() * force_n;
        let g = self.share;
        Vector3::from_fn(|j, _| {
            let (c, s) = (self.coulomb_effort[j], self.stiction_effort[j]);
            let moving = (dq[j].abs() / self.velocity_band[j]).min(1.0);
            let sliding = c * dq[j].signum(); // weighed by `moving`, 0 at rest
            let linear = (1.0 - g) * s;
            let still = if linear > 0.0 { s * (tau_hand[j] / linear).clamp(-1.0, 1.0) } else { 0.0 };
            g * (moving * sliding + (1.0 - moving) * still)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(share: f64) -> FrictionModel {
        FrictionModel { coulomb_effort: [0.38, 0.38, 3.0], stiction_effort: [0.45, 0.45, 3.5], velocity_band: [0.05, 0.05, 0.01], share }
    }

    #[test]
    fn a_resting_joint_with_no_hand_gets_nothing() {
        let out = model(0.85).effort(&Matrix3::identity(), &Vector3::zeros(), &Vector3::zeros());
        assert_eq!(out, Vector3::zeros());
    }

    /// Still, the hand's torque plus the compensation reaches the break-away level s exactly
    /// when the hand alone gives (1 − γ) s; below it, the sum stays below s.
    #[test]
    fn a_still_joint_breaks_away_at_one_minus_the_share_of_its_stiction() {
        let m = model(0.85);
        for j in 0..3 {
            let s = m.stiction_effort[j];
            for (frac, breaks) in [(0.99, false), (1.0, true), (1.5, true)] {
                let mut f = Vector3::zeros();
                f[j] = frac * (1.0 - m.share) * s; // identity Jacobian: τ_h = F
                let total = f[j] + m.effort(&Matrix3::identity(), &Vector3::zeros(), &f)[j];
                assert_eq!(total >= s - 1e-12, breaks, "joint {j} at {frac}: {total} vs {s}");
                assert!(total <= f[j] + m.share * s + 1e-12, "never more than γ s");
            }
        }
    }

    /// Sliding with the hand let go, the compensation is less than the friction: the joint slows.
    #[test]
    fn a_sliding_joint_the_hand_lets_go_of_still_slows_down() {
        let m = model(0.95);
        for v in [0.001, 0.03, 0.05, 1.0, -0.2] {
            let dq = Vector3::new(v, -v, v / 10.0);
            let comp = m.effort(&Matrix3::identity(), &dq, &Vector3::zeros());
            for j in 0..3 {
                let friction = -m.coulomb_effort[j] * dq[j].signum();
                assert!((comp[j] + friction) * dq[j].signum() < 0.0, "joint {j} at {v}: net {} along the motion", comp[j] + friction);
            }
        }
    }

    #[test]
    fn the_hand_torque_goes_through_the_jacobians_transpose() {
        let m = model(0.5);
        let jac = Matrix3::new(-0.157, -0.157, 0.0, 0.13, 0.0, 0.0, 0.0, 0.0, 1.0);
        let f = Vector3::new(0.1, 0.0, 0.0);
        let out = m.effort(&jac, &Vector3::zeros(), &f);
        // τ_h = Jᵀ F = (−0.0157, −0.0157, 0); linear region (|τ_h| < 0.225): γ s τ_h/((1−γ)s) = τ_h.
        assert!((out[0] + 0.0157).abs() < 1e-12 && (out[1] + 0.0157).abs() < 1e-12 && out[2] == 0.0, "{out}");
    }

    #[test]
    fn a_share_of_one_and_stiction_below_coulomb_are_refused() {
        assert!(model(0.85).validate().is_ok());
        assert!(model(1.0).validate().unwrap_err().contains("friction.share"));
        let mut m = model(0.5);
        m.stiction_effort[2] = 2.0;
        assert!(m.validate().unwrap_err().contains("stiction_effort[2]"));
        m = model(0.5);
        m.velocity_band[0] = 0.0;
        assert!(m.validate().unwrap_err().contains("velocity_band[0]"));
    }
}
