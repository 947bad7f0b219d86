//! The rig interface: what the target (DSP role) reads from and writes to a robot.
//!
//! A real rig and the simulated one in `firmware_sim/` implement the same [`Rig`] trait, so
//! the target's loop cannot tell them apart (ros2_control's `read(time)` / `write(time)`).
//! Everything that crosses this boundary is raw I/O — encoder counts, ADC codes, DAC codes,
//! digital outputs — and [`IoConfig`] gives the scales both sides must agree on.

use serde::{Deserialize, Serialize};

pub mod registry;
pub mod testing;

/// Joints: 0 and 1 are the SCARA-like arm's revolute joints (rad), 2 is the Z ball screw (m).
pub const JOINTS: usize = 3;
/// Force-sensor bridges read by the ADC: V_x, V_y of the two-axis sensor and V_z.
pub const FORCE_CHANNELS: usize = 3;

/// What the target reads from the rig each tick.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RigInputs {
    /// Quadrature encoder counts per joint (joints 1–2 at the output shaft, Z at the motor).
    pub encoder_counts: [i64; JOINTS],
    /// Signed ADC codes of the force bridges, in `[-2^(bits-1), 2^(bits-1) - 1]`.
    pub adc_codes: [i32; FORCE_CHANNELS],
}

/// What the target writes to the rig each tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RigOutputs {
    /// Signed DAC codes to the current amplifiers, in `[-2^(bits-1), 2^(bits-1) - 1]`.
    pub dac_codes: [i32; JOINTS],
    /// Brakes engaged (joints held by friction brakes, amplifiers disabled).
    pub brake_on: bool,
    /// Cutter spindle powered.
    pub cutter_on: bool,
}

impl RigOutputs {
    /// The safe state: zero torque, brake on, cutter off.
    pub const SAFE: RigOutputs = RigOutputs { dac_codes: [0; JOINTS], brake_on: true, cutter_on: false };
}

/// A fault the rig reports: the target goes to the safe state with the matching cause in the
/// same tick (libfranka's "a fault is part of the state"; ros2_control's `return_type::ERROR`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RigFault {
    /// An encoder or its interface failed (a quadrature error, a lost index, a count that
    /// cannot be trusted) on `joint`.
    Encoder { joint: usize },
    /// An amplifier reported a fault (over-current, over-temperature, a disabled drive) on `joint`.
    Amplifier { joint: usize },
    /// The link to the rig's electronics was lost (a fieldbus frame that did not come back).
    Communication,
    /// The rig's data came later than its cycle allows (a read that missed the tick's deadline).
    LateRead,
    /// A fault the rig cannot place more precisely.
    Other,
}

impl RigFault {
    /// One line for logs and errors.
    pub fn describe(&self) -> String {
        match self {
            RigFault::Encoder { joint } => format!("encoder fault on joint {joint}"),
            RigFault::Amplifier { joint } => format!("amplifier fault on joint {joint}"),
            RigFault::Communication => "communication with the rig lost".into(),
            RigFault::LateRead => "the rig's read came late".into(),
            RigFault::Other => "rig fault".into(),
        }
    }
}

/// What the simulation knows and a real rig would not tell: for tests and plots.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GroundTruth {
    pub time_s: f64,
    /// Joint positions (rad, rad, m) and velocities.
    pub q: [f64; JOINTS],
    pub dq: [f64; JOINTS],
    /// The cutter's position in the base frame, m.
    pub x_m: [f64; JOINTS],
    /// The operator's force on the handle, N, base frame.
    pub hand_force_n: [f64; JOINTS],
    /// The cutting model's force on the cutter, N, base frame (0 without one).
    pub cutting_force_n: [f64; JOINTS],
    /// The material removed per second now, m³/s, and so far, m³ (0 without a workpiece).
    pub removal_rate_m3_per_s: f64,
    pub removed_m3: f64,
}

/// A simulated world's workpiece as the rig holds it now, borrowed: what the run's scoring
/// reads at its end (the cut against the plan), never the target or the host for control. A
/// real rig has none: its bone is measured by other means.
#[derive(Clone, Copy, Debug)]
pub struct WorkpieceView<'a> {
    /// The grid's lowest corner in the base frame, m.
    pub origin_m: [f64; 3],
    /// The voxels' edge, m.
    pub voxel_m: f64,
    /// Voxels along x, y, z.
    pub dims: [usize; 3],
    /// One material code per voxel (0 empty), voxel (i, j, k) at (i·ny + j)·nz + k.
    pub materials: &'a [u8],
    /// The material removed so far, m³.
    pub removed_m3: f64,
    /// The cutting force over the run so far.
    pub cutting: CuttingStats,
    /// Where the workpiece truly is in the base frame (a simulator's truth, for scoring only);
    /// None where it is not known.
    pub pose: Option<WorkpiecePose>,
}

/// A workpiece's pose: its frame's origin, and R = Rz(γ) Ry(β) Rx(α) for [α, β, γ].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorkpiecePose {
    pub position_m: [f64; 3],
    pub rotation_rad: [f64; 3],
}

/// The material's cutting force on the cutter over a run: in every plant step in which the
/// running cutter met material (the stopped cutter's contact is not cutting).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CuttingStats {
    /// The largest force, N (its magnitude, ripple included).
    pub peak_force_n: f64,
    /// The mean of the force's magnitude over the time spent cutting, N (0 if none).
    pub mean_force_n: f64,
    /// The time the cutter spent cutting, s.
    pub cutting_time_s: f64,
}

/// A robot as the target sees it.
///
/// The lifecycle, as ros2_control's hardware components and libfranka have it: the target
/// calls [`Rig::configure`] once before anything else, [`Rig::activate`] before the first
/// tick, then `read` and `write` once each per tick, and [`Rig::deactivate`] after the last
/// tick and on every way out of a run. `read(time_s)` samples the sensors at `time_s`;
/// `write(time_s, outputs)` applies the outputs from `time_s` on (zero-order hold until the
/// next write). A simulated rig advances its physics to `time_s` inside `read`; a real rig
/// ignores the time it is given. An `Err` from either takes the target to the safe state in
/// the same tick, with the fault's cause.
pub trait Rig {
    /// The scales of the raw I/O this rig produces and takes (the target converts with them).
    fn io(&self) -> &IoConfig;

    /// Checks the hardware and allocates what the run needs; the brakes stay on and the
    /// amplifiers off.
    fn configure(&mut self) -> Result<(), RigFault> {
        Ok(())
    }

    /// Enables the amplifiers (the target still writes zero torque with the brakes on until
    /// the host arms it).
    fn activate(&mut self) -> Result<(), RigFault> {
        Ok(())
    }

    /// Brakes on, amplifiers off, cutter off. Must succeed whatever state the rig is in; a
    /// fault here is reported, and the rig must still be left as safe as it can be.
    fn deactivate(&mut self) -> Result<(), RigFault>;

    fn read(&mut self, time_s: f64) -> Result<RigInputs, RigFault>;

    fn write(&mut self, time_s: f64, outputs: &RigOutputs) -> Result<(), RigFault>;

    /// A rig that simulates the operator takes the hand's position here (eq. 5.49's X_E2).
    /// The default ignores it, as a real rig does.
    fn set_operator_hand(&mut self, _hand: &HandAnchor) {}

    /// A simulated rig's probing hand makes this touch (JSON, the simulator's form) from the
    /// next tick on; a real rig has a real surgeon and refuses it.
    fn set_probe(&mut self, _touch_json: &str) -> Result<(), String> {
        Err("probe: this rig has no simulated probing hand".into())
    }

    /// A simulated rig's milling hand follows its path moved rigidly by this placement (JSON,
    /// the simulator's form: a registration's); a real rig's surgeon follows the display.
    fn place_hand(&mut self, _placement_json: &str) -> Result<(), String> {
        Err("placement: this rig has no simulated milling hand".into())
    }

    /// The probing hand's touch: None before the first (or on a real rig), else whether it is
    /// done and whether its approach met something.
    fn probe_state(&self) -> Option<(bool, bool)> {
        None
    }

    /// A simulated rig's ground truth; a real rig has none.
    fn ground_truth(&self) -> Option<GroundTruth> {
        None
    }

    /// A simulated rig's workpiece, for scoring the cut after the run (never for control); a
    /// real rig, and a simulated one without a workpiece, has none.
    fn workpiece_view(&self) -> Option<WorkpieceView<'_>> {
        None
    }

    /// A simulated workpiece's changes, for a viewer: up to `blocks.len()` of the 8³ voxel
    /// blocks changed since last taken, their indices into `blocks` and their voxels into
    /// `voxels` (see [`WORKPIECE_BLOCK`]); returns how many. Bounded and allocation-free, so a
    /// target may call it between two ticks. None without a workpiece.
    fn take_workpiece_blocks(&mut self, _blocks: &mut [[u32; 3]], _voxels: &mut [[u8; WORKPIECE_BLOCK_VOXELS]]) -> Option<usize> {
        None
    }
}

/// Voxels along a workpiece change block's edge ([`Rig::take_workpiece_blocks`]).
pub const WORKPIECE_BLOCK: usize = 8;
/// Voxels in a change block, (i, j, k) at (i·8 + j)·8 + k.
pub const WORKPIECE_BLOCK_VOXELS: usize = WORKPIECE_BLOCK * WORKPIECE_BLOCK * WORKPIECE_BLOCK;

/// A boxed rig (one chosen by name from a [`registry::RigRegistry`]) is a rig.
impl<R: Rig + ?Sized> Rig for Box<R> {
    #[inline]
    fn io(&self) -> &IoConfig {
        (**self).io()
    }
    fn configure(&mut self) -> Result<(), RigFault> {
        (**self).configure()
    }
    fn activate(&mut self) -> Result<(), RigFault> {
        (**self).activate()
    }
    fn deactivate(&mut self) -> Result<(), RigFault> {
        (**self).deactivate()
    }
    #[inline]
    fn read(&mut self, time_s: f64) -> Result<RigInputs, RigFault> {
        (**self).read(time_s)
    }
    #[inline]
    fn write(&mut self, time_s: f64, outputs: &RigOutputs) -> Result<(), RigFault> {
        (**self).write(time_s, outputs)
    }
    #[inline]
    fn set_operator_hand(&mut self, hand: &HandAnchor) {
        (**self).set_operator_hand(hand)
    }
    fn set_probe(&mut self, touch_json: &str) -> Result<(), String> {
        (**self).set_probe(touch_json)
    }
    fn place_hand(&mut self, placement_json: &str) -> Result<(), String> {
        (**self).place_hand(placement_json)
    }
    fn probe_state(&self) -> Option<(bool, bool)> {
        (**self).probe_state()
    }
    fn ground_truth(&self) -> Option<GroundTruth> {
        (**self).ground_truth()
    }
    fn workpiece_view(&self) -> Option<WorkpieceView<'_>> {
        (**self).workpiece_view()
    }
    fn take_workpiece_blocks(&mut self, blocks: &mut [[u32; 3]], voxels: &mut [[u8; WORKPIECE_BLOCK_VOXELS]]) -> Option<usize> {
        (**self).take_workpiece_blocks(blocks, voxels)
    }
}

/// The simulated operator's hand (eq. 5.49's X_E2): where the hand is and whether it holds
/// the handle. Not part of the robot's I/O: a simulated rig pulls its cutter toward it, a real
/// rig has a real surgeon and ignores it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HandAnchor {
    /// X_E2 in the base frame, m.
    pub x_m: [f64; JOINTS],
    /// The hand is on the handle (no force when off).
    pub on_handle: bool,
}

/// Scales of the raw I/O, shared by the rig (which produces codes) and the target (which
/// converts them). The thesis's values (7.1, Appendix B) are in `firmware_sim/rigs/thesis_3dof.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IoConfig {
    /// Encoder counts per joint unit (counts/rad for joints 1–2, counts/m for Z).
    /// 1000 lines × 4 × 50:1 = 200,000 counts/rev; Z: 500 counts/turn × 4:1 belt / 5 mm pitch.
    pub encoder_counts_per_unit: [f64; JOINTS],
    pub dac_bits: u32,
    /// DAC full scale, ±V.
    pub dac_full_scale_v: f64,
    /// Actuator chain gain, effort per DAC volt (N·m/V for joints 1–2, N/V for Z).
    /// The thesis's K = 0.135 N·m per controller unit (4.2.1) at 10 units per volt.
    pub effort_per_volt: [f64; JOINTS],
    pub adc_bits: u32,
    /// Force calibration, eqs. B.4, B.6 and 7.3–7.5 (forces in gram-weight, from ADC codes).
    pub force: ForceCalibration,
}

/// The force sensor's calibration model (Appendix B), in the thesis's units: gram-weight per
/// ADC code. `F¹ = K_xy V_xy + v_xy` (B.1/B.4) in the sensor frame; `F_z = K_z V_z + v_z −
/// (L2/L1) F¹_x` (7.5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceCalibration {
    pub k_xy_gw_per_code: [[f64; 2]; 2],
    pub offset_xy_gw: [f64; 2],
    pub k_z_gw_per_code: f64,
    pub offset_z_gw: f64,
    /// L2/L1 of eq. 7.3: how much the sensor-frame F¹_x loads the Z bridge.
    pub z_coupling: f64,
}

/// One gram-weight in newtons (the thesis's force unit).
pub const GRAM_WEIGHT_N: f64 = 9.806_65e-3;

impl IoConfig {
    pub fn dac_max_code(&self) -> i32 {
        (1i32 << (self.dac_bits - 1)) - 1
    }
    pub fn dac_min_code(&self) -> i32 {
        -(1i32 << (self.dac_bits - 1))
    }
    pub fn adc_max_code(&self) -> i32 {
        (1i32 << (self.adc_bits - 1)) - 1
    }
    pub fn adc_min_code(&self) -> i32 {
        -(1i32 << (self.adc_bits - 1))
    }
    /// Volts per DAC code.
    pub fn dac_volts_per_code(&self) -> f64 {
        self.dac_full_scale_v / (1i64 << (self.dac_bits - 1)) as f64
    }
    /// The effort a DAC code produces through the amplifier (the inverse of quantisation).
    pub fn effort_of_code(&self, joint: usize, code: i32) -> f64 {
        code as f64 * self.dac_volts_per_code() * self.effort_per_volt[joint]
    }
    /// The largest effort the DAC can command on a joint.
    pub fn max_effort(&self, joint: usize) -> f64 {
        self.effort_of_code(joint, self.dac_max_code())
    }
}

impl IoConfig {
    /// Checks the scales; the error names the field and the fix.
    pub fn validate(&self) -> Result<(), String> {
        for j in 0..JOINTS {
            let c = self.encoder_counts_per_unit[j];
            if !(c.is_finite() && c > 0.0) {
                return Err(format!("io.encoder_counts_per_unit[{j}] = {c}: must be a positive number"));
            }
            let e = self.effort_per_volt[j];
            if !(e.is_finite() && e > 0.0) {
                return Err(format!("io.effort_per_volt[{j}] = {e}: must be a positive number"));
            }
        }
        for (name, bits) in [("io.dac_bits", self.dac_bits), ("io.adc_bits", self.adc_bits)] {
            if !(2..=24).contains(&bits) {
                return Err(format!("{name} = {bits}: must be between 2 and 24"));
            }
        }
        if !(self.dac_full_scale_v.is_finite() && self.dac_full_scale_v > 0.0) {
            return Err("io.dac_full_scale_v: must be a positive number of volts".into());
        }
        let f = &self.force;
        let det = f.k_xy_gw_per_code[0][0] * f.k_xy_gw_per_code[1][1] - f.k_xy_gw_per_code[0][1] * f.k_xy_gw_per_code[1][0];
        let all = [
            f.k_xy_gw_per_code[0][0],
            f.k_xy_gw_per_code[0][1],
            f.k_xy_gw_per_code[1][0],
            f.k_xy_gw_per_code[1][1],
            f.offset_xy_gw[0],
            f.offset_xy_gw[1],
            f.k_z_gw_per_code,
            f.offset_z_gw,
            f.z_coupling,
        ];
        if all.iter().any(|v| !v.is_finite()) {
            return Err("io.force: every calibration coefficient must be a finite number".into());
        }
        if det.abs() < 1e-9 {
            return Err("io.force.k_xy_gw_per_code: the matrix is singular; give the calibrated B.4 matrix".into());
        }
        if f.k_z_gw_per_code == 0.0 {
            return Err("io.force.k_z_gw_per_code: must not be zero".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn thesis_io() -> IoConfig {
        IoConfig {
            encoder_counts_per_unit: [31830.98861837907, 31830.98861837907, 400000.0],
            dac_bits: 12,
            dac_full_scale_v: 10.0,
            effort_per_volt: [1.35, 1.35, 10.0],
            adc_bits: 12,
            force: ForceCalibration {
                k_xy_gw_per_code: [[1.781, -0.046], [-0.089, 1.750]],
                offset_xy_gw: [-0.56, 0.67],
                k_z_gw_per_code: 0.904,
                offset_z_gw: -3.014,
                z_coupling: 0.5,
            },
        }
    }

    #[test]
    fn dac_scale_matches_the_thesis_chain_constant() {
        let io = thesis_io();
        // 10 controller units = 1 V → 1.35 N·m, i.e. 0.135 N·m per unit (4.2.1).
        let per_volt_codes = 1.0 / io.dac_volts_per_code();
        let effort = io.effort_of_code(0, per_volt_codes.round() as i32);
        assert!((effort - 1.35).abs() < 2e-3, "{effort}");
        assert_eq!(io.dac_max_code(), 2047);
        assert_eq!(io.adc_min_code(), -2048);
    }

    #[test]
    fn default_io_validates_and_bad_io_is_named() {
        assert!(thesis_io().validate().is_ok());
        let mut io = thesis_io();
        io.effort_per_volt[1] = f64::NAN;
        assert!(io.validate().unwrap_err().contains("io.effort_per_volt[1]"));
    }
}
