//! Either simulated rig, chosen by its rig file: the 3-DOF arm (`[arm]`) or chapter 4's
//! one-link rig (`[link]`).

use crate::hand::{CuttingConfig, HandConfig};
use crate::one_dof::{OneDofParams, OneDofRig};
use crate::params::RigParams;
use crate::rig::{RigTruth, SimRig};
use knee_hal::{HandAnchor, IoConfig, OperatorHook, Rig, RigInputs, RigOutputs};

// One rig per run, made once and never moved in the loop: boxing the larger variant would
// only add an indirection to every tick's read.
#[allow(clippy::large_enum_variant)]
pub enum AnyRig {
    Arm(SimRig),
    OneDof(OneDofRig),
}

impl AnyRig {
    /// The rig a rig file describes. The hand and cutting models drive the 3-DOF arm; the
    /// one-link rig has its own load (its `[load]` table) and refuses a hand.
    pub fn from_toml(text: &str, hand: HandConfig, cutting: CuttingConfig, seed: u64, tick_s: f64) -> Result<AnyRig, String> {
        let is_one_dof = text.lines().any(|l| l.trim() == "[link]");
        if is_one_dof {
            if hand != HandConfig::None {
                return Err("hand: the one-link rig has no hand model; set hand.model = \"none\" (its load is the rig file's [load])".into());
            }
            Ok(AnyRig::OneDof(OneDofRig::new(OneDofParams::from_toml(text)?, seed, tick_s)))
        } else {
            Ok(AnyRig::Arm(SimRig::new(RigParams::from_toml(text)?, hand, cutting, seed, tick_s)))
        }
    }

    /// The I/O scales in effect (the target must use the same).
    pub fn io(&self) -> &IoConfig {
        match self {
            AnyRig::Arm(r) => &r.params().io,
            AnyRig::OneDof(r) => r.io(),
        }
    }

    pub fn truth(&self) -> RigTruth {
        match self {
            AnyRig::Arm(r) => r.truth(),
            AnyRig::OneDof(r) => r.truth(),
        }
    }
}

impl Rig for AnyRig {
    #[inline]
    fn read(&mut self, time_s: f64) -> RigInputs {
        match self {
            AnyRig::Arm(r) => r.read(time_s),
            AnyRig::OneDof(r) => r.read(time_s),
        }
    }

    #[inline]
    fn write(&mut self, time_s: f64, outputs: &RigOutputs) {
        match self {
            AnyRig::Arm(r) => r.write(time_s, outputs),
            AnyRig::OneDof(r) => r.write(time_s, outputs),
        }
    }
}

impl OperatorHook for AnyRig {
    fn set_operator_hand(&mut self, hand: &HandAnchor) {
        match self {
            AnyRig::Arm(r) => r.set_operator_hand(hand),
            AnyRig::OneDof(r) => r.set_operator_hand(hand),
        }
    }
}
