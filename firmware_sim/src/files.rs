//! The rig as the host describes it: a rig file (TOML) and the hand and cutting models
//! (JSON), parsed and validated here; bad input gets an error naming the field.

use crate::one_dof::OneDofParams;
use crate::params::RigParams;
use knee_hal::registry::{BoxedRig, RigRequest, SimWorld};
use knee_hal::GroundTruth;

/// The simulated rig its rig file's `driver` names (the 3-DOF arm, or chapter 4's one-link
/// rig), with the hand and cutting models given as JSON, stepped every `tick_s`, configured.
pub fn sim_rig(rig_toml: &str, hand_json: &str, cutting_json: &str, seed: u64, tick_s: f64) -> Result<BoxedRig, String> {
    crate::drivers::registry().build(&RigRequest { rig_toml, tick_s, seed, world: SimWorld { hand_json, cutting_json } })
}

/// A 3-DOF rig file, parsed and validated, as JSON.
pub fn rig_json(rig_toml: &str) -> Result<String, String> {
    let p = RigParams::from_toml(rig_toml)?;
    serde_json::to_string(&p).map_err(|e| e.to_string())
}

/// A one-link rig file (chapter 4), parsed and validated, as JSON, with `io` the scales in
/// effect (ideal ones when `ideal_io` is set).
pub fn one_dof_rig_json(rig_toml: &str) -> Result<String, String> {
    let p = OneDofParams::from_toml(rig_toml)?;
    let mut v = serde_json::to_value(&p).map_err(|e| e.to_string())?;
    v["io"] = serde_json::to_value(p.io()).map_err(|e| e.to_string())?;
    Ok(v.to_string())
}

/// A simulation's ground truth as JSON: `time_s`, `q`, `dq`, `x_m` (the cutter), `hand_force_n`,
/// `cutting_force_n`, `removal_rate_m3_per_s`, `removed_m3`.
pub fn truth_json(t: &GroundTruth) -> serde_json::Value {
    serde_json::json!({
        "time_s": t.time_s, "q": t.q, "dq": t.dq, "x_m": t.x_m, "hand_force_n": t.hand_force_n,
        "cutting_force_n": t.cutting_force_n, "removal_rate_m3_per_s": t.removal_rate_m3_per_s, "removed_m3": t.removed_m3,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use knee_hal::Rig;

    #[test]
    fn the_shipped_rig_files_parse_and_bad_models_are_named() {
        let v: serde_json::Value = serde_json::from_str(&rig_json(crate::DEFAULT_RIG_TOML).unwrap()).unwrap();
        assert!(v["io"].is_object());
        let v: serde_json::Value = serde_json::from_str(&one_dof_rig_json(crate::THESIS_1DOF_TOML).unwrap()).unwrap();
        assert!(v["io"].is_object() && v["link"]["viscous_nm_s_per_rad"].is_number(), "{v}");
        let none = r#"{"model": "none"}"#;
        let cut = r#"{"b_n_s_per_m": 0.0}"#;
        assert!(sim_rig(crate::DEFAULT_RIG_TOML, none, cut, 1, 625e-6).is_ok());
        let err = sim_rig(crate::DEFAULT_RIG_TOML, r#"{"model": "nope"}"#, cut, 1, 625e-6).err().unwrap();
        assert!(err.starts_with("hand: "), "{err}");
        let err = sim_rig(crate::DEFAULT_RIG_TOML, none, r#"{"b": 1}"#, 1, 625e-6).err().unwrap();
        assert!(err.starts_with("cutting: "), "{err}");
    }

    #[test]
    fn the_truth_names_every_quantity() {
        let rig = sim_rig(crate::DEFAULT_RIG_TOML, r#"{"model": "none"}"#, r#"{"b_n_s_per_m": 0.0}"#, 1, 625e-6).unwrap();
        let t = truth_json(&rig.ground_truth().unwrap());
        for k in ["time_s", "q", "dq", "x_m", "hand_force_n", "cutting_force_n", "removal_rate_m3_per_s", "removed_m3"] {
            assert!(!t[k].is_null(), "{k}");
        }
        assert_eq!(t["q"].as_array().unwrap().len(), 3);
    }
}
