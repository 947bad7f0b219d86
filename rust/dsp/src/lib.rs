//! The knee-ctl DSP: the target role of the thesis's split-rate controller (4.1.1, 7.1.2).
//!
//! Three layers, each a folder:
//!
//! - [`tick`]: the tick's state machine (a tick is a function of its state, the rig's
//!   inputs, the commands offered and the time given), and its parts:
//!   - [`tick::config`]: the target's configuration;
//!   - [`tick::limits`]: every fixed limit the checks use (exported to Python as `LIMITS`);
//!   - [`tick::emulation`]: encoder counts → θ, θ̇; ADC codes → calibrated force; effort → DAC code;
//!   - [`tick::law`]: the PD/PID law with full 3×3 gains, integral clamp and effort limit;
//!   - [`tick::validate`]: the checks every command passes before it is applied;
//!   - [`tick::hand_input`], [`tick::handpiece_input`]: the side inputs' checks (the simulated
//!     operator's hand, eq. 5.49's X_E2, before the rig; the handpiece's interlock);
//!   - [`tick::monitor`]: the target's own force and position checks;
//!   - [`tick::core`]: the tick itself;
//! - [`wire`]: the DPM: [`wire::layout`], every `#[repr(C)]` sample and its layout version
//!   (the tick depends on it, never the reverse), and, with the `dpm` feature,
//!   [`wire::run_files`] (a run's prefix and its files), [`wire::services`] (the iceoryx2
//!   services and the publisher gate) and [`wire::ports`] (each role's ends of them);
//! - [`drive`]: the only places that own a clock: [`drive::driver`], the one tick driver
//!   (side inputs → read → offer → tick → write → publish) that every mode runs, with a clock
//!   and a link for each: [`drive::lockstep`] (simulated time, an in-process slot) and, with
//!   the `dpm` feature, [`drive::realtime`] (absolute deadlines, timed by [`drive::timing`],
//!   over the DPM) and [`drive::bench`] (the benchmarks, a synthetic host).
//!
//! Without the `dpm` feature (`--no-default-features`) the crate has no iceoryx2 in it: the
//! tick, the layout, the driver and the lockstep build and test alone.

pub mod drive;
pub mod tick;
pub mod wire;

pub use crate::tick::config::TargetConfig;
pub use crate::tick::core::TargetCore;
pub use crate::wire::layout::{Command, State, TelemetryBlock, LAYOUT_VERSION};
