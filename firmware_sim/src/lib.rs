//! The simulated knee-ctl rig (the mock hardware behind [`knee_hal::Rig`]).
//!
//! The 3-DOF robot of the thesis — the two-link arm of Table 6.1 with the dynamics of eqs.
//! 6.12–6.16 and the Z ball screw — with stick–slip friction, the actuator chain (DAC code →
//! volts → torque), the encoders and force bridges, the surgeon's hand (eq. 6.17) and the
//! cutting resistance (eq. 6.18, or the material model: a workpiece of voxels that the cutter
//! removes, [`workpiece`]); and the one-link rig of chapter 4 ([`one_dof`]). No pyo3 and no
//! iceoryx2 here.

pub mod bench_cutting;
pub mod drivers;
pub mod files;
pub mod hand;
pub mod mill;
pub mod one_dof;
pub mod params;
pub mod plant;
pub mod probe;
pub mod rig;
pub mod sensors;
pub mod workpiece;

pub use drivers::{register, registry, SIMULATED_ARM, SIMULATED_ONE_LINK};
pub use files::{one_dof_rig_json, rig_json, sim_rig, truth_json};
pub use hand::{CuttingConfig, HandConfig};
pub use mill::MillConfig;
pub use one_dof::{OneDofDetail, OneDofParams, OneDofRig, THESIS_1DOF_TOML};
pub use params::{RigParams, DEFAULT_RIG_TOML};
pub use probe::ProbeConfig;
pub use rig::{CutTruth, RigTruth, SimRig};
pub use workpiece::{MaterialCutting, Workpiece};
