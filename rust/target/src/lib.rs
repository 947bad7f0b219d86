//! The knee-ctl target: the DSP role of the thesis's split-rate controller (4.1.1, 7.1.2).
//!
//! - [`layout`]: the DPM's `#[repr(C)]` samples and their layout version;
//! - [`emulation`]: encoder counts → θ, θ̇; ADC codes → calibrated force; effort → DAC code;
//! - [`law`]: the PD/PID law with full 3×3 gains, integral clamp and effort limit;
//! - [`validate`]: the checks every command passes before it is applied;
//! - [`hand_input`]: the simulated operator's hand (eq. 5.49's X_E2), validated before the rig;
//! - [`monitor`]: the target's own force and position checks;
//! - [`core`]: one tick as a pure function of inputs, commands and time;
//! - [`cycle`]: read → offer → tick → write, shared by both ways of running;
//! - [`realtime`]: the fixed-rate loop over the [`dpm`] (iceoryx2), timed by [`timing`];
//! - [`lockstep`]: the same ticks on simulated time, for tests and studies.

pub mod config;
pub mod core;
pub mod bench;
pub mod cycle;
pub mod dpm;
pub mod emulation;
pub mod hand_input;
pub mod law;
pub mod layout;
pub mod lockstep;
pub mod monitor;
pub mod realtime;
pub mod timing;
pub mod validate;

pub use crate::config::TargetConfig;
pub use crate::core::TargetCore;
pub use crate::layout::{Command, State, TelemetryBlock, LAYOUT_VERSION};
