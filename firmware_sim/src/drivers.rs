//! The simulated rigs as registry entries: a rig file's `driver` chooses one.

use crate::hand::{CuttingConfig, HandConfig};
use crate::one_dof::{OneDofParams, OneDofRig};
use crate::params::RigParams;
use crate::rig::SimRig;
use knee_hal::registry::{BoxedRig, RigEntry, RigRegistry, RigRequest};

/// The thesis's 3-DOF arm (Table 6.1, eqs. 6.12–6.16) with its hand and cutting models.
pub const SIMULATED_ARM: RigEntry = RigEntry {
    name: "simulated-arm",
    summary: "the thesis's 3-DOF arm, simulated (Table 6.1, eqs. 6.12-6.16), with the scenario's hand and cutting",
    describe: crate::files::rig_json,
    build: build_arm,
};

/// Chapter 4's one-link rig (eq. 4.80), whose load is its rig file's `[load]`.
pub const SIMULATED_ONE_LINK: RigEntry = RigEntry {
    name: "simulated-one-link",
    summary: "chapter 4's one-link rig, simulated (eq. 4.80), loaded by its rig file's [load]",
    describe: crate::files::one_dof_rig_json,
    build: build_one_link,
};

/// Adds the simulated rigs to `registry`.
pub fn register(registry: &mut RigRegistry) -> Result<(), String> {
    registry.register(SIMULATED_ARM)?;
    registry.register(SIMULATED_ONE_LINK)
}

/// A registry of the simulated rigs alone.
pub fn registry() -> RigRegistry {
    let mut r = RigRegistry::new();
    register(&mut r).expect("the simulated rigs have distinct names");
    r
}

fn models(request: &RigRequest<'_>) -> Result<(HandConfig, CuttingConfig), String> {
    let hand: HandConfig = serde_json::from_str(request.world.hand_json).map_err(|e| format!("hand: {e}"))?;
    hand.validate()?;
    let cutting: CuttingConfig = serde_json::from_str(request.world.cutting_json).map_err(|e| format!("cutting: {e}"))?;
    cutting.validate()?;
    Ok((hand, cutting))
}

fn build_arm(request: &RigRequest<'_>) -> Result<BoxedRig, String> {
    let (hand, cutting) = models(request)?;
    Ok(Box::new(SimRig::try_new(RigParams::from_toml(request.rig_toml)?, hand, cutting, request.seed, request.tick_s)?))
}

fn build_one_link(request: &RigRequest<'_>) -> Result<BoxedRig, String> {
    let (hand, cutting) = models(request)?;
    if hand != HandConfig::None {
        return Err("hand: the one-link rig has no hand model; set hand.model = \"none\" (its load is the rig file's [load])".into());
    }
    if matches!(cutting, CuttingConfig::Material(_)) {
        return Err(
            "cutting.model = \"material\": the one-link rig has no cutter and no workpiece; use the 3-DOF arm's rig or cutting.model = \"eq6.18\"".into()
        );
    }
    Ok(Box::new(OneDofRig::new(OneDofParams::from_toml(request.rig_toml)?, request.seed, request.tick_s)))
}
