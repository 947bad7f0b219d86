//! The target's own safety checks (thesis 2.4, layers 1 and 3): the hand force against its
//! safe level, and an independent position monitor with its own region, slightly larger than
//! the constraint (Fig. 2.4). It has its own forward kinematics on purpose: it must not share
//! the host interpreter's code path for deciding where the cutter is.

use crate::tick::emulation::Measured;
use crate::tick::limits::{FORCE_LIMIT_N_ABOVE, LENGTH_M_ABOVE};
use crate::wire::layout::SafeCause;
use serde::{Deserialize, Serialize};

/// A vertical cylinder the cutter must stay inside.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafeRegion {
    pub centre_m: [f64; 2],
    pub radius_m: f64,
    pub z_min_m: f64,
    pub z_max_m: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonitorConfig {
    /// Above this hand force (N, magnitude) the target goes safe; chapter 8 recommends 25 N.
    pub force_limit_n: f64,
    pub region: SafeRegion,
    /// The arm's link lengths, for the monitor's own forward kinematics (eq. 6.1).
    pub l1_m: f64,
    pub l2_m: f64,
}

impl MonitorConfig {
    pub fn validate(&self) -> Result<(), String> {
        let r = &self.region;
        let all = [self.force_limit_n, r.centre_m[0], r.centre_m[1], r.radius_m, r.z_min_m, r.z_max_m, self.l1_m, self.l2_m];
        if all.iter().any(|v| !v.is_finite()) {
            return Err("monitor: every value must be a finite number".into());
        }
        if self.force_limit_n <= FORCE_LIMIT_N_ABOVE {
            return Err("monitor.force_limit_n: must be a positive force in newtons".into());
        }
        if r.radius_m <= LENGTH_M_ABOVE || r.z_max_m <= r.z_min_m {
            return Err("monitor.region: needs a positive radius and z_min_m < z_max_m".into());
        }
        if self.l1_m <= LENGTH_M_ABOVE || self.l2_m <= LENGTH_M_ABOVE {
            return Err("monitor.l1_m/l2_m: link lengths must be positive".into());
        }
        Ok(())
    }

    /// The first check that fails, if any.
    #[inline]
    pub fn check(&self, m: &Measured) -> Option<SafeCause> {
        if m.force_n.norm() > self.force_limit_n {
            return Some(SafeCause::Force);
        }
        let ((s1, c1), (s12, c12)) = (m.q[0].sin_cos(), (m.q[0] + m.q[1]).sin_cos());
        let x = self.l1_m * c1 + self.l2_m * c12 - self.region.centre_m[0];
        let y = self.l1_m * s1 + self.l2_m * s12 - self.region.centre_m[1];
        let z = m.q[2];
        if x * x + y * y > self.region.radius_m * self.region.radius_m || z < self.region.z_min_m || z > self.region.z_max_m {
            return Some(SafeCause::Position);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn monitor() -> MonitorConfig {
        MonitorConfig {
            force_limit_n: 25.0,
            region: SafeRegion { centre_m: [0.13, 0.157], radius_m: 0.023, z_min_m: -0.03, z_max_m: 0.03 },
            l1_m: 0.13,
            l2_m: 0.157,
        }
    }

    fn at(q: [f64; 3], f: [f64; 3]) -> Measured {
        Measured { q: Vector3::from(q), dq: Vector3::zeros(), force_n: Vector3::from(f) }
    }

    #[test]
    fn force_above_the_safe_level_trips() {
        let m = monitor();
        let home = [0.0, core::f64::consts::FRAC_PI_2, 0.0];
        assert_eq!(m.check(&at(home, [10.0, 20.0, 0.0])), None);
        assert_eq!(m.check(&at(home, [20.0, 20.0, 0.0])), Some(SafeCause::Force));
    }

    #[test]
    fn leaving_the_region_trips() {
        let m = monitor();
        assert_eq!(m.check(&at([0.0, core::f64::consts::FRAC_PI_2, 0.0], [0.0; 3])), None);
        // θ1 = 0.2 rad moves the cutter ~40 mm: outside the 23 mm region.
        assert_eq!(m.check(&at([0.2, core::f64::consts::FRAC_PI_2, 0.0], [0.0; 3])), Some(SafeCause::Position));
        assert_eq!(m.check(&at([0.0, core::f64::consts::FRAC_PI_2, 0.05], [0.0; 3])), Some(SafeCause::Position));
    }
}
