//! The surgeon's hand and the cutting resistance.

use crate::mill::{MillConfig, MillHand, Placement};
use crate::probe::{ProbeConfig, ProbeHand};
use crate::workpiece::MaterialCutting;
use knee_hal::HandAnchor;
use nalgebra::Vector3;
use rand::Rng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

/// How the scripted hand pushes the cutter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "kebab-case", deny_unknown_fields)]
pub enum HandConfig {
    /// No hand on the handle.
    None,
    /// Eq. 6.17: `force_n` outward from `centre_m` until the cutter reaches
    /// `boundary_radius_m`; beyond it, `force_n` along the boundary (counter-clockwise) plus
    /// `noise_n` × RAND outward, RAND uniform in (0, 1), redrawn every `resample_s`.
    #[serde(rename = "eq6.17")]
    Eq617 {
        force_n: f64,
        noise_n: f64,
        centre_m: [f64; 2],
        boundary_radius_m: f64,
        start_s: f64,
        resample_s: f64,
        /// It turns along the boundary this far inside `boundary_radius_m`, m (0: at it, as
        /// eq. 6.17 reads). A wall that holds the cutter a hair inside the radius would
        /// otherwise keep the hand pushing straight out.
        #[serde(default)]
        along_within_m: f64,
    },
    /// Eq. 5.49: the operator's hand as a spring toward the hand position X_E2, with a damper,
    /// F_s = −K_E2 (X − X_E2) − B_E2 Ẋ, limited to `force_limit_n` in magnitude (5.2 note 3).
    /// X_E2 and "on the handle" are set at run time (the live view's mouse); off the handle,
    /// and until the first anchor arrives, the hand applies no force.
    #[serde(rename = "spring", alias = "eq5.49")]
    Spring {
        stiffness_n_per_m: f64,
        damping_n_s_per_m: f64,
        force_limit_n: f64,
    },
    /// The milling hand ([`crate::mill`]): passes over a planned region, layer by layer, a
    /// spring to a point that moves along the path at the feed.
    Mill(MillConfig),
}

impl HandConfig {
    pub fn validate(&self) -> Result<(), String> {
        match self {
            HandConfig::None => Ok(()),
            HandConfig::Eq617 { force_n, noise_n, centre_m, boundary_radius_m, start_s, resample_s, along_within_m } => {
                if !(along_within_m.is_finite() && *along_within_m >= 0.0 && along_within_m < boundary_radius_m) {
                    return Err(format!("hand.along_within_m = {along_within_m}: must be zero or positive and below hand.boundary_radius_m"));
                }
                let fields = [
                    ("hand.force_n", *force_n),
                    ("hand.noise_n", *noise_n),
                    ("hand.centre_m[0]", centre_m[0]),
                    ("hand.centre_m[1]", centre_m[1]),
                    ("hand.boundary_radius_m", *boundary_radius_m),
                    ("hand.start_s", *start_s),
                    ("hand.resample_s", *resample_s),
                ];
                for (name, v) in fields {
                    if !v.is_finite() {
                        return Err(format!("{name} = {v}: must be a finite number"));
                    }
                }
                if *force_n < 0.0 || *noise_n < 0.0 {
                    return Err("hand.force_n and hand.noise_n: must be zero or positive newtons".into());
                }
                if *boundary_radius_m <= 0.0 {
                    return Err("hand.boundary_radius_m: must be a positive distance in metres".into());
                }
                if *resample_s <= 0.0 {
                    return Err("hand.resample_s: must be a positive time in seconds".into());
                }
                Ok(())
            }
            HandConfig::Spring { stiffness_n_per_m, damping_n_s_per_m, force_limit_n } => {
                let fields =
                    [("hand.stiffness_n_per_m", *stiffness_n_per_m), ("hand.damping_n_s_per_m", *damping_n_s_per_m), ("hand.force_limit_n", *force_limit_n)];
                for (name, v) in fields {
                    if !(v.is_finite() && v >= 0.0) {
                        return Err(format!("{name} = {v}: must be a finite number, zero or positive"));
                    }
                }
                if *stiffness_n_per_m <= 0.0 || *force_limit_n <= 0.0 {
                    return Err("hand.stiffness_n_per_m and hand.force_limit_n: must be positive (N/m, N)".into());
                }
                Ok(())
            }
            HandConfig::Mill(m) => m.validate(),
        }
    }
}

/// The hand's state: the random draw in force and when it was drawn.
pub struct Hand {
    config: HandConfig,
    rand: f64,
    next_draw_s: f64,
    /// X_E2 and "on the handle" of the spring hand (eq. 5.49).
    anchor: HandAnchor,
    /// The milling hand's path and progress, made here: the tick allocates nothing.
    mill: Option<MillHand>,
    /// A touch of the probing hand ([`crate::probe`]): while it lasts it is the hand on the
    /// handle, and the scenario's hand takes over once it is done.
    probe: Option<ProbeHand>,
}

impl Hand {
    pub fn new(config: HandConfig) -> Hand {
        let mill = match &config {
            HandConfig::Mill(m) => Some(MillHand::new(m.clone())),
            _ => None,
        };
        Hand { config, rand: 0.0, next_draw_s: f64::NEG_INFINITY, anchor: HandAnchor::default(), mill, probe: None }
    }

    /// The milling hand's state (None for the other models).
    pub fn mill(&self) -> Option<&MillHand> {
        self.mill.as_ref()
    }

    /// The probing hand makes this touch from now on (the caller has validated it).
    pub fn set_probe(&mut self, touch: ProbeConfig) {
        self.probe = Some(ProbeHand::new(touch));
    }

    /// The milling hand's path moved by `placement` (a registration's); its pass starts over.
    pub fn place_mill(&mut self, placement: &Placement) -> Result<(), String> {
        match self.mill.as_mut() {
            Some(m) => m.place(placement),
            None => Err("placement: only the milling hand (hand.model = \"mill\") follows a placed plan".into()),
        }
    }

    /// The probing hand's touch, while it lasts and after (None before the first).
    pub fn probe(&self) -> Option<&ProbeHand> {
        self.probe.as_ref()
    }

    /// Moves the spring hand's anchor X_E2 (the caller has validated it); other models ignore it.
    pub fn set_anchor(&mut self, anchor: &HandAnchor) {
        self.anchor = *anchor;
    }

    /// The hand's force (N, base frame) on the cutter at `x` (m) moving at `v` (m/s) at time `t_s`.
    pub fn force(&mut self, t_s: f64, x: &Vector3<f64>, v: &Vector3<f64>, rng: &mut Pcg64) -> Vector3<f64> {
        if let Some(p) = self.probe.as_mut().filter(|p| !p.done()) {
            return p.force(t_s, x, v, rng);
        }
        if let Some(m) = &mut self.mill {
            return m.force(t_s, x, v, rng);
        }
        match self.config {
            HandConfig::None | HandConfig::Mill(_) => Vector3::zeros(),
            HandConfig::Spring { stiffness_n_per_m, damping_n_s_per_m, force_limit_n } => {
                if !self.anchor.on_handle {
                    return Vector3::zeros();
                }
                // Eq. 5.49 with the hand's damping; the force input limited (5.2 note 3).
                let f = -stiffness_n_per_m * (x - Vector3::from(self.anchor.x_m)) - damping_n_s_per_m * v;
                let n = f.norm();
                if n > force_limit_n {
                    f * (force_limit_n / n)
                } else {
                    f
                }
            }
            HandConfig::Eq617 { force_n, noise_n, centre_m, boundary_radius_m, start_s, resample_s, along_within_m } => {
                if t_s < start_s {
                    return Vector3::zeros();
                }
                if t_s >= self.next_draw_s {
                    self.rand = rng.random::<f64>();
                    self.next_draw_s = t_s + resample_s;
                }
                let (dx, dy) = (x[0] - centre_m[0], x[1] - centre_m[1]);
                let r = dx.hypot(dy);
                if r < 1e-9 {
                    return Vector3::new(force_n, 0.0, 0.0);
                }
                let (ux, uy) = (dx / r, dy / r);
                if r >= boundary_radius_m - along_within_m {
                    Vector3::new(-force_n * uy + noise_n * self.rand * ux, force_n * ux + noise_n * self.rand * uy, 0.0)
                } else {
                    Vector3::new(force_n * ux, force_n * uy, 0.0)
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spring() -> Hand {
        Hand::new(HandConfig::Spring { stiffness_n_per_m: 500.0, damping_n_s_per_m: 5.0, force_limit_n: 15.0 })
    }

    #[test]
    fn spring_hand_pulls_toward_the_anchor_only_on_the_handle() {
        let mut rng = Pcg64::new(1, 1);
        let mut h = spring();
        let x = Vector3::new(0.13, 0.157, 0.0);
        let still = Vector3::zeros();
        assert_eq!(h.force(0.0, &x, &still, &mut rng), Vector3::zeros(), "no force before the first anchor");
        h.set_anchor(&HandAnchor { x_m: [0.14, 0.157, 0.0], on_handle: true });
        // 10 mm at 500 N/m: 5 N toward the anchor (eq. 5.49).
        let f = h.force(0.0, &x, &still, &mut rng);
        assert!((f - Vector3::new(5.0, 0.0, 0.0)).norm() < 1e-9, "{f}");
        // The damper opposes the cutter's velocity.
        let f = h.force(0.0, &x, &Vector3::new(0.0, 0.2, 0.0), &mut rng);
        assert!((f - Vector3::new(5.0, -1.0, 0.0)).norm() < 1e-9, "{f}");
        h.set_anchor(&HandAnchor { x_m: [0.14, 0.157, 0.0], on_handle: false });
        assert_eq!(h.force(0.0, &x, &still, &mut rng), Vector3::zeros(), "off the handle: no force");
    }

    #[test]
    fn spring_hand_force_is_limited() {
        let mut rng = Pcg64::new(1, 1);
        let mut h = spring();
        h.set_anchor(&HandAnchor { x_m: [0.13, 0.257, 0.0], on_handle: true });
        let f = h.force(0.0, &Vector3::new(0.13, 0.157, 0.0), &Vector3::zeros(), &mut rng);
        assert!((f.norm() - 15.0).abs() < 1e-9 && f[1] > 0.0, "{f}");
    }

    #[test]
    fn the_scripted_hand_turns_along_the_boundary_at_its_radius_or_within_it() {
        let config = |along_within_m| HandConfig::Eq617 {
            force_n: 10.0,
            noise_n: 0.0,
            centre_m: [0.0, 0.0],
            boundary_radius_m: 0.02,
            start_s: 0.0,
            resample_s: 0.005,
            along_within_m,
        };
        let x = Vector3::new(0.0199, 0.0, 0.0); // 0.1 mm inside the radius
        let mut rng = Pcg64::new(1, 1);
        let straight_out = Hand::new(config(0.0)).force(0.0, &x, &Vector3::zeros(), &mut rng);
        assert!((straight_out - Vector3::new(10.0, 0.0, 0.0)).norm() < 1e-12, "{straight_out}");
        let along = Hand::new(config(2e-4)).force(0.0, &x, &Vector3::zeros(), &mut rng);
        assert!((along - Vector3::new(0.0, 10.0, 0.0)).norm() < 1e-12, "counter-clockwise along: {along}");
        assert!(config(0.02).validate().unwrap_err().contains("hand.along_within_m"));
        assert!(config(-1e-3).validate().unwrap_err().contains("hand.along_within_m"));
    }

    #[test]
    fn spring_hand_config_is_checked_and_named() {
        let bad = HandConfig::Spring { stiffness_n_per_m: f64::NAN, damping_n_s_per_m: 5.0, force_limit_n: 15.0 };
        assert!(bad.validate().unwrap_err().contains("hand.stiffness_n_per_m"));
        let bad = HandConfig::Spring { stiffness_n_per_m: 500.0, damping_n_s_per_m: -1.0, force_limit_n: 15.0 };
        assert!(bad.validate().unwrap_err().contains("hand.damping_n_s_per_m"));
        let parsed: HandConfig = toml::from_str("model = \"eq5.49\"\nstiffness_n_per_m = 1.0\ndamping_n_s_per_m = 0.0\nforce_limit_n = 1.0").unwrap();
        assert!(matches!(parsed, HandConfig::Spring { .. }));
    }
}

/// The cutting model, chosen by the scenario and sent by the host as JSON, tagged by `model`:
/// - `"eq6.18"`, the thesis's simulation model: F_c = −B × RAND × Ẋ while the spindle runs,
///   whether or not material is in front of the cutter (the JSON without a `model`, as the
///   host has always sent it, is this one);
/// - `"material"`: a workpiece of voxels that the cutter removes, with a mechanistic cutting
///   force from the material engaged and a stiff contact while the spindle is stopped
///   ([`crate::workpiece`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "model")]
pub enum CuttingConfig {
    /// Eq. 6.18: B of it, N·s/m (the thesis uses 10).
    #[serde(rename = "eq6.18")]
    Eq618 { b_n_s_per_m: f64 },
    #[serde(rename = "material")]
    Material(Box<MaterialCutting>),
}

/// The wire form: the same variants, read once the default tag is in place.
#[derive(Deserialize)]
#[serde(tag = "model", deny_unknown_fields)]
enum CuttingWire {
    #[serde(rename = "eq6.18")]
    Eq618 { b_n_s_per_m: f64 },
    #[serde(rename = "material")]
    Material(Box<MaterialCutting>),
}

impl<'de> Deserialize<'de> for CuttingConfig {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let mut value = serde_json::Value::deserialize(d)?;
        if let Some(fields) = value.as_object_mut() {
            fields.entry("model").or_insert_with(|| "eq6.18".into());
        }
        match CuttingWire::deserialize(value).map_err(serde::de::Error::custom)? {
            CuttingWire::Eq618 { b_n_s_per_m } => Ok(CuttingConfig::Eq618 { b_n_s_per_m }),
            CuttingWire::Material(m) => Ok(CuttingConfig::Material(m)),
        }
    }
}

impl Default for CuttingConfig {
    fn default() -> Self {
        CuttingConfig::Eq618 { b_n_s_per_m: 0.0 }
    }
}

impl CuttingConfig {
    /// Eq. 6.18 with this B, N·s/m.
    pub const fn eq618(b_n_s_per_m: f64) -> CuttingConfig {
        CuttingConfig::Eq618 { b_n_s_per_m }
    }

    /// Every field checked (for the material model, the grid's memory too, before anything
    /// is allocated); errors name the field.
    pub fn validate(&self) -> Result<(), String> {
        match self {
            CuttingConfig::Eq618 { b_n_s_per_m } => {
                if b_n_s_per_m.is_finite() && *b_n_s_per_m >= 0.0 {
                    Ok(())
                } else {
                    Err(format!("cutting.b_n_s_per_m = {b_n_s_per_m}: must be zero or positive"))
                }
            }
            CuttingConfig::Material(m) => m.validate(),
        }
    }
}

#[cfg(test)]
mod cutting_tests {
    use super::*;

    #[test]
    fn the_hosts_json_still_reads_as_eq_6_18_and_the_material_model_is_tagged() {
        let c: CuttingConfig = serde_json::from_str(r#"{"b_n_s_per_m": 10.0}"#).unwrap();
        assert_eq!(c, CuttingConfig::eq618(10.0));
        let c: CuttingConfig = serde_json::from_str(r#"{"model": "eq6.18", "b_n_s_per_m": 10.0}"#).unwrap();
        assert_eq!(c, CuttingConfig::eq618(10.0));
        let e = serde_json::from_str::<CuttingConfig>(r#"{"b": 1}"#).unwrap_err().to_string();
        assert!(e.contains("unknown field `b`"), "{e}");
        let json = r#"{"model": "material", "voxel_m": 0.0004,
            "workpiece": {"shape": "block", "size_m": [0.02, 0.02, 0.01], "position_m": [0.13, 0.157, -0.001]},
            "cutter": {"kind": "ball", "diameter_m": 0.006}}"#;
        let c: CuttingConfig = serde_json::from_str(json).unwrap();
        let CuttingConfig::Material(m) = &c else { panic!("{c:?}") };
        assert_eq!(m.cutter, crate::workpiece::CutterConfig::Ball { diameter_m: 0.006, flutes: 2 });
        assert!(c.validate().is_ok());
        // It goes back out tagged, and reads back the same.
        let back: CuttingConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        let e = serde_json::from_str::<CuttingConfig>(&json.replace("voxel_m", "voxel_mm")).unwrap_err().to_string();
        assert!(e.contains("voxel_mm"), "{e}");
        let e = serde_json::from_str::<CuttingConfig>(r#"{"model": "nope"}"#).unwrap_err().to_string();
        assert!(e.contains("nope"), "{e}");
    }

    #[test]
    fn a_grid_over_the_budget_is_refused_before_it_is_made() {
        let json = r#"{"model": "material", "voxel_m": 0.0001,
            "workpiece": {"shape": "block", "size_m": [0.08, 0.08, 0.06], "position_m": [0.13, 0.157, -0.001]}}"#;
        let c: CuttingConfig = serde_json::from_str(json).unwrap();
        let e = c.validate().unwrap_err();
        assert!(e.starts_with("cutting.voxel_m = 0.0001: ") && e.contains("MB, over the 64 MiB budget") && e.contains("use cutting.voxel_m ≥"), "{e}");
        let ok = json.replace("0.0001", "0.0002");
        assert!(serde_json::from_str::<CuttingConfig>(&ok).unwrap().validate().is_ok());
    }
}
