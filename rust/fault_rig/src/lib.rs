//! The fault-injection rig: another rig (by default the simulated arm) with faults at given
//! times, as a real rig's electronics would report them. It lives outside `firmware_sim` and
//! outside the target, and joins a target's process by registering [`FAULT_INJECTION`]: the
//! proof that choosing a rig is open (docs/real_rig.md).
//!
//! Its rig file is the inner rig's, with `driver = "fault-injection"` and a table of its own:
//!
//! ```toml
//! driver = "fault-injection"
//! [fault_injection]
//! inner_driver = "simulated-arm"
//! [[fault_injection.fault]]
//! kind = "amplifier"        # encoder, amplifier, communication, late-read
//! at_s = 0.5                # rig time of the first faulty read or write, s
//! joint = 0                 # encoder and amplifier faults
//! duration_s = 0.0          # 0: one read (encoder, late-read) or one write (amplifier); else this long
//! ```
//!
//! Encoder, communication and late-read faults fail reads (an encoder interface's quadrature
//! error, a fieldbus frame that did not come back, one that missed its cycle); amplifier
//! faults fail writes while the amplifiers are enabled (the brake off): a drive that trips.
//! Outside its faults the wrapped rig is untouched.

use knee_hal::registry::{self, BoxedRig, RigEntry, RigRegistry, RigRequest};
use knee_hal::{GroundTruth, HandAnchor, IoConfig, Rig, RigFault, RigInputs, RigOutputs, WorkpieceView, JOINTS};
use serde::Deserialize;

/// The registry entry.
pub const FAULT_INJECTION: RigEntry = RigEntry {
    name: "fault-injection",
    summary: "another rig with faults injected on schedule (encoder, amplifier, communication, late read), for testing the target's response",
    describe,
    build,
};

/// Adds the fault-injection rig to `registry`.
pub fn register(registry: &mut RigRegistry) -> Result<(), String> {
    registry.register(FAULT_INJECTION)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    Encoder,
    Amplifier,
    Communication,
    LateRead,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    pub kind: FaultKind,
    /// Rig time of the first faulty read or write, s.
    pub at_s: f64,
    /// The joint, for encoder and amplifier faults.
    #[serde(default)]
    pub joint: Option<usize>,
    /// 0: one read (or one driving write); else every call in [at_s, at_s + duration_s].
    #[serde(default)]
    pub duration_s: f64,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultTable {
    /// The wrapped rig's driver (only the simulated rigs: [`firmware_sim::registry`]).
    pub inner_driver: String,
    #[serde(default, rename = "fault")]
    pub faults: Vec<FaultSpec>,
}

/// At most this many faults in a rig file.
pub const MAX_FAULTS: usize = 64;

impl FaultTable {
    fn validate(&self) -> Result<(), String> {
        if self.inner_driver == FAULT_INJECTION.name {
            return Err("fault_injection.inner_driver: a fault-injection rig cannot wrap itself; name the rig to wrap, for example \"simulated-arm\"".into());
        }
        if self.faults.len() > MAX_FAULTS {
            return Err(format!("fault_injection.fault: {} faults, at most {MAX_FAULTS}", self.faults.len()));
        }
        for (i, f) in self.faults.iter().enumerate() {
            let name = format!("fault_injection.fault[{i}]");
            if !(f.at_s.is_finite() && f.at_s >= 0.0) {
                return Err(format!("{name}.at_s = {}: must be a time of zero or more seconds", f.at_s));
            }
            if !(f.duration_s.is_finite() && f.duration_s >= 0.0) {
                return Err(format!("{name}.duration_s = {}: must be zero or more seconds", f.duration_s));
            }
            let needs_joint = matches!(f.kind, FaultKind::Encoder | FaultKind::Amplifier);
            match (needs_joint, f.joint) {
                (true, None) => return Err(format!("{name}.joint: an {:?} fault names its joint (0, 1 or 2)", f.kind).to_lowercase()),
                (true, Some(j)) if j >= JOINTS => return Err(format!("{name}.joint = {j}: must be 0, 1 or 2")),
                (false, Some(_)) => return Err(format!("{name}.joint: only encoder and amplifier faults name a joint")),
                _ => {}
            }
        }
        Ok(())
    }
}

/// The rig file split: its fault table, and the inner rig's file (driver = the inner's).
fn split(rig_toml: &str) -> Result<(FaultTable, String), String> {
    let mut table = registry::without_driver(rig_toml)?;
    let faults = table.remove("fault_injection").ok_or("rig file: driver = \"fault-injection\" needs a [fault_injection] table with inner_driver")?;
    let faults: FaultTable = faults.try_into().map_err(|e| format!("rig file: fault_injection: {e}"))?;
    faults.validate()?;
    table.insert("driver".into(), toml::Value::String(faults.inner_driver.clone()));
    let inner = toml::to_string(&table).map_err(|e| format!("rig file: {e}"))?;
    Ok((faults, inner))
}

/// The host's model of the robot is the wrapped rig's.
fn describe(rig_toml: &str) -> Result<String, String> {
    let (_, inner) = split(rig_toml)?;
    firmware_sim::registry().describe(&inner)
}

fn build(request: &RigRequest<'_>) -> Result<BoxedRig, String> {
    let (table, inner_toml) = split(request.rig_toml)?;
    let inner = firmware_sim::registry().build(&RigRequest { rig_toml: &inner_toml, ..*request })?;
    Ok(Box::new(FaultRig::new(inner, table.faults)))
}

/// A rig with faults on schedule.
pub struct FaultRig<R> {
    inner: R,
    faults: Vec<FaultSpec>,
    /// Faults already fired once (a zero-length fault fires on one call only).
    fired: Vec<bool>,
    /// The faults that took effect, in order: (rig time s, fault); the first [`MAX_FAULTS`]
    /// (the log is allocated once: the tick allocates nothing).
    pub injected: Vec<(f64, RigFault)>,
}

impl<R: Rig> FaultRig<R> {
    pub fn new(inner: R, faults: Vec<FaultSpec>) -> FaultRig<R> {
        let fired = vec![false; faults.len()];
        // The log is bounded: one entry per zero-length fault, and at most a run's calls for the rest.
        FaultRig { inner, faults, fired, injected: Vec::with_capacity(MAX_FAULTS) }
    }

    /// The first read fault (`reads`) or write fault due at `time_s`, marking a one-shot one
    /// as fired; `enabled`: the amplifiers are on (a write with the brake off).
    fn due(&mut self, time_s: f64, reads: bool, enabled: bool) -> Option<RigFault> {
        for (i, f) in self.faults.iter().enumerate() {
            let on_read = !matches!(f.kind, FaultKind::Amplifier);
            if on_read != reads {
                continue;
            }
            if f.kind == FaultKind::Amplifier && !enabled {
                continue; // a drive trips while it is enabled
            }
            let due = if f.duration_s > 0.0 {
                time_s >= f.at_s && time_s <= f.at_s + f.duration_s
            } else {
                !self.fired[i] && time_s >= f.at_s
            };
            if due {
                self.fired[i] = true;
                let fault = match f.kind {
                    FaultKind::Encoder => RigFault::Encoder { joint: f.joint.unwrap_or(0) },
                    FaultKind::Amplifier => RigFault::Amplifier { joint: f.joint.unwrap_or(0) },
                    FaultKind::Communication => RigFault::Communication,
                    FaultKind::LateRead => RigFault::LateRead,
                };
                if self.injected.len() < self.injected.capacity() {
                    self.injected.push((time_s, fault));
                }
                return Some(fault);
            }
        }
        None
    }
}

impl<R: Rig> Rig for FaultRig<R> {
    fn io(&self) -> &IoConfig {
        self.inner.io()
    }
    fn configure(&mut self) -> Result<(), RigFault> {
        self.inner.configure()
    }
    fn activate(&mut self) -> Result<(), RigFault> {
        self.inner.activate()
    }
    fn deactivate(&mut self) -> Result<(), RigFault> {
        self.inner.deactivate()
    }

    fn read(&mut self, time_s: f64) -> Result<RigInputs, RigFault> {
        // The wrapped rig is read whatever happens: a simulated world goes on moving.
        let inputs = self.inner.read(time_s)?;
        match self.due(time_s, true, false) {
            Some(fault) => Err(fault),
            None => Ok(inputs),
        }
    }

    fn write(&mut self, time_s: f64, outputs: &RigOutputs) -> Result<(), RigFault> {
        match self.due(time_s, false, !outputs.brake_on) {
            // The tripped drive gives no current: the rig gets the safe outputs.
            Some(fault) => {
                self.inner.write(time_s, &RigOutputs::SAFE)?;
                Err(fault)
            }
            None => self.inner.write(time_s, outputs),
        }
    }

    fn set_operator_hand(&mut self, hand: &HandAnchor) {
        self.inner.set_operator_hand(hand)
    }
    fn ground_truth(&self) -> Option<GroundTruth> {
        self.inner.ground_truth()
    }
    fn workpiece_view(&self) -> Option<WorkpieceView<'_>> {
        self.inner.workpiece_view()
    }
    fn take_workpiece_blocks(&mut self, blocks: &mut [[u32; 3]], voxels: &mut [[u8; knee_hal::WORKPIECE_BLOCK_VOXELS]]) -> Option<usize> {
        self.inner.take_workpiece_blocks(blocks, voxels)
    }
}
