//! Where the workpiece truly is: its pose in the base frame differs from the nominal one (the
//! one the plan assumes) by a rigid displacement, as a bone clamped in a real rig does. The
//! scenario gives the displacement or bounds one that the rig draws from its seed; only the
//! rig knows the drawn value, and it reports the true pose for scoring alone.

use super::shapes::{Pose, WorkpieceConfig};
use nalgebra::{Rotation3, Vector3};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// The largest displacement accepted: 20 mm and 20 degrees (a clamp, not a different bone).
pub const MAX_TRANSLATION_M: f64 = 0.02;
pub const MAX_ROTATION_RAD: f64 = 20.0 * core::f64::consts::PI / 180.0;

/// The workpiece turned by a rotation vector about its own origin, then moved in the base
/// frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Displacement {
    /// This displacement exactly.
    Given { rotation_rad: [f64; 3], translation_m: [f64; 3] },
    /// Drawn from the rig's seed: a direction uniform on the sphere for each part, its size
    /// uniform up to the bound.
    Drawn { max_rotation_rad: f64, max_translation_m: f64 },
}

impl Displacement {
    pub fn validate(&self) -> Result<(), String> {
        let check = |name: &str, v: f64, max: f64, unit: &str| {
            if v.is_finite() && v.abs() <= max {
                Ok(())
            } else {
                Err(format!("cutting.displacement.{name} = {v}: must be at most {max:.4} {unit} in size"))
            }
        };
        match self {
            Displacement::Given { rotation_rad, translation_m } => {
                check("rotation_rad", Vector3::from(*rotation_rad).norm(), MAX_ROTATION_RAD, "rad")?;
                check("translation_m", Vector3::from(*translation_m).norm(), MAX_TRANSLATION_M, "m")
            }
            Displacement::Drawn { max_rotation_rad, max_translation_m } => {
                check("max_rotation_rad", *max_rotation_rad, MAX_ROTATION_RAD, "rad")?;
                check("max_translation_m", *max_translation_m, MAX_TRANSLATION_M, "m")?;
                if *max_rotation_rad < 0.0 || *max_translation_m < 0.0 {
                    return Err("cutting.displacement: the bounds must not be negative".to_string());
                }
                Ok(())
            }
        }
    }

    /// (rotation vector, translation), drawing from `rng` if it is drawn.
    pub fn resolve<R: Rng>(&self, rng: &mut R) -> (Vector3<f64>, Vector3<f64>) {
        match self {
            Displacement::Given { rotation_rad, translation_m } => (Vector3::from(*rotation_rad), Vector3::from(*translation_m)),
            Displacement::Drawn { max_rotation_rad, max_translation_m } => {
                (uniform_ball_shell(rng, *max_rotation_rad), uniform_ball_shell(rng, *max_translation_m))
            }
        }
    }
}

fn uniform_ball_shell<R: Rng>(rng: &mut R, max: f64) -> Vector3<f64> {
    let v = Vector3::from_fn(|_, _| StandardNormal.sample(rng));
    let size: f64 = rng.random::<f64>() * max;
    v.normalize() * size
}

/// The pose of `pose` displaced: R' = R_d R, p' = p + t.
pub fn displaced_pose(pose: Pose, rotation: Vector3<f64>, translation: Vector3<f64>) -> Pose {
    let r = Rotation3::new(rotation) * Rotation3::from_euler_angles(pose.rotation_rad[0], pose.rotation_rad[1], pose.rotation_rad[2]);
    let (a, b, g) = r.euler_angles();
    Pose { position_m: (Vector3::from(pose.position_m) + translation).into(), rotation_rad: [a, b, g] }
}

/// `workpiece` at `pose`.
pub fn with_pose(workpiece: &WorkpieceConfig, pose: Pose) -> WorkpieceConfig {
    let mut w = workpiece.clone();
    let (p, r) = match &mut w {
        WorkpieceConfig::Block { position_m, rotation_rad, .. } => (position_m, rotation_rad),
        WorkpieceConfig::Femur { position_m, rotation_rad, .. } => (position_m, rotation_rad),
        WorkpieceConfig::Tibia { position_m, rotation_rad, .. } => (position_m, rotation_rad),
        // Refused with a displacement by `MaterialCutting::validate`: its voxels are fixed.
        WorkpieceConfig::Grid { .. } => return w,
    };
    *p = pose.position_m;
    *r = pose.rotation_rad;
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_pcg::Pcg64;

    #[test]
    fn a_given_displacement_turns_about_the_workpiece_and_moves_it() {
        let nominal = Pose { position_m: [0.15, 0.157, -0.003], rotation_rad: [0.0, 0.0, 0.3] };
        let rot = Vector3::new(0.02, -0.05, 0.04);
        let t = Vector3::new(0.004, -0.002, 0.001);
        let p = displaced_pose(nominal, rot, t);
        // A point of the workpiece's frame lands where R_d (R x) + p + t puts it.
        let x = Vector3::new(0.01, -0.02, 0.03);
        let want = Rotation3::new(rot) * (nominal.rotation() * x) + Vector3::from(nominal.position_m) + t;
        let got = p.rotation() * x + Vector3::from(p.position_m);
        assert!((want - got).norm() < 1e-12, "{want} {got}");
    }

    #[test]
    fn a_drawn_displacement_stays_within_its_bounds_and_follows_the_seed() {
        let d = Displacement::Drawn { max_rotation_rad: 5f64.to_radians(), max_translation_m: 0.005 };
        d.validate().unwrap();
        let mut rng = Pcg64::new(7, 0x2e915);
        for _ in 0..1000 {
            let (r, t) = d.resolve(&mut rng);
            assert!(r.norm() <= 5f64.to_radians() && t.norm() <= 0.005);
        }
        let a = d.resolve(&mut Pcg64::new(1, 0x2e915));
        assert_eq!(a, d.resolve(&mut Pcg64::new(1, 0x2e915)));
        assert_ne!(a, d.resolve(&mut Pcg64::new(2, 0x2e915)));
    }

    #[test]
    fn a_displacement_too_large_is_refused_naming_its_field() {
        let d = Displacement::Given { rotation_rad: [0.0; 3], translation_m: [0.03, 0.0, 0.0] };
        assert!(d.validate().unwrap_err().starts_with("cutting.displacement.translation_m = 0.03: must be at most"));
        let d = Displacement::Drawn { max_rotation_rad: 1.0, max_translation_m: 0.0 };
        assert!(d.validate().unwrap_err().starts_with("cutting.displacement.max_rotation_rad = 1: must be at most"));
    }
}
