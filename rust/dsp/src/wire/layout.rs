//! The dual-ported memory's layout: every sample that crosses the shared memory.
//!
//! All structs are `#[repr(C)]`, fixed-size and carry [`LAYOUT_VERSION`]; iceoryx2 also
//! checks the type name (which includes the version), size and alignment when a port opens a
//! service (with the `dpm` feature, which derives its `ZeroCopySend`; the tick reads these
//! structs without it). docs/dpm.md documents the byte layout for clients in other languages.
//!
//! For Python the command and state travel as flat `f64` vectors in the order of
//! [`COMMAND_FIELDS`] and [`STATE_COLUMNS`]; integers are exact in an f64 up to 2^53.

#[cfg(feature = "dpm")]
use iceoryx2::prelude::ZeroCopySend;
use knee_hal::JOINTS;

/// Bumped on any change to [`Command`], [`State`] or [`TelemetryBlock`], and to the set of
/// services (6: the `workpiece` service).
pub const LAYOUT_VERSION: u32 = 6;

/// Ticks per telemetry sample.
pub const TELEMETRY_BLOCK: usize = 32;

/// Bits of [`Command::flags`].
pub mod command_flags {
    /// Drive the motors (otherwise zero effort and brake on).
    pub const SERVO_ENABLE: u32 = 1 << 0;
    /// Power the cutter spindle.
    pub const CUTTER: u32 = 1 << 1;
    /// Clear a latched safe state (the host has re-armed).
    pub const REARM: u32 = 1 << 2;
    /// Integrate the position error (the host sets it in zone III beyond a set distance).
    pub const INTEGRAL_ENABLE: u32 = 1 << 3;
    /// End of run: go to the safe state, publish the final state and stop.
    pub const STOP: u32 = 1 << 4;
    /// The host has detected a fault: go to the safe state with cause [`Command::fault_code`].
    pub const FAULT: u32 = 1 << 5;
    /// The dead-man switch is held (thesis 2.4); without it the target goes safe.
    pub const DEADMAN: u32 = 1 << 6;
    /// The emergency stop is pressed.
    pub const ESTOP: u32 = 1 << 7;
    /// Render the unilateral wall of the command's local boundary model every tick.
    pub const WALL: u32 = 1 << 8;
    /// Cancel part of the rig's friction from the target's identified model (the free zone).
    pub const FRICTION: u32 = 1 << 9;
    pub const ALL: u32 = (1 << 10) - 1;
    /// Every bit by its name (exported to Python as `COMMAND_FLAGS`).
    pub const NAMED: [(&str, u32); 10] = [
        ("SERVO_ENABLE", SERVO_ENABLE),
        ("CUTTER", CUTTER),
        ("REARM", REARM),
        ("INTEGRAL_ENABLE", INTEGRAL_ENABLE),
        ("STOP", STOP),
        ("FAULT", FAULT),
        ("DEADMAN", DEADMAN),
        ("ESTOP", ESTOP),
        ("WALL", WALL),
        ("FRICTION", FRICTION),
    ];
}

/// Bits of [`State::flags`].
pub mod state_flags {
    /// The safe state is latched (zero torque, brake on, cutter off).
    pub const SAFE: u32 = 1 << 0;
    /// The motors are driven this tick.
    pub const SERVO_ON: u32 = 1 << 1;
    pub const BRAKE_ON: u32 = 1 << 2;
    pub const CUTTER_ON: u32 = 1 << 3;
    /// The last state of the run: the target has stopped.
    pub const FINAL: u32 = 1 << 4;
    /// Every bit by its name (exported to Python as `STATE_FLAGS`).
    pub const NAMED: [(&str, u32); 5] = [("SAFE", SAFE), ("SERVO_ON", SERVO_ON), ("BRAKE_ON", BRAKE_ON), ("CUTTER_ON", CUTTER_ON), ("FINAL", FINAL)];
}

/// Why the safe state was entered ([`State::safe_cause`]).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SafeCause {
    None = 0,
    /// The target starts safe and waits for the host to arm it.
    Startup = 1,
    /// No fresh command within the command's watchdog timeout.
    Watchdog = 2,
    /// The host or a signal stopped the run.
    Stop = 3,
    /// The host raised its fault bit without a more specific cause.
    HostFault = 4,
    /// The dead-man switch was released (2.4, layer 2).
    Deadman = 5,
    /// The emergency stop was pressed.
    EStop = 6,
    /// The measured hand force exceeded the safe level (2.4, layer 1; chapter 8: 25 N).
    Force = 7,
    /// The cutter left the position monitor's own safe region (2.4, layer 3; Fig. 2.4).
    Position = 8,
    /// A CAN peripheral's heartbeat was lost (the handpiece's verdict, or the host's fault code).
    Heartbeat = 9,
    /// The `handpiece` service went quiet for longer than its timeout (or never spoke).
    Handpiece = 10,
    /// The effort the law gave was not a number (a valid command can still overflow: gains at
    /// their bounds times a set-point far from the arm); nothing was applied.
    Effort = 11,
    /// The rig reported an encoder fault ([`knee_hal::RigFault::Encoder`]).
    Encoder = 12,
    /// The rig reported an amplifier fault ([`knee_hal::RigFault::Amplifier`]).
    Amplifier = 13,
    /// The rig reported its communication lost ([`knee_hal::RigFault::Communication`]).
    RigCommunication = 14,
    /// The rig's read came late ([`knee_hal::RigFault::LateRead`]).
    RigLate = 15,
    /// The rig reported a fault it could not place ([`knee_hal::RigFault::Other`]).
    RigFault = 16,
}

impl SafeCause {
    /// Indexed by the discriminant (the names Python and docs/dpm.md use).
    pub const NAMES: [&'static str; 17] = [
        "none",
        "startup",
        "watchdog",
        "stop",
        "host_fault",
        "deadman",
        "estop",
        "force",
        "position",
        "heartbeat",
        "handpiece",
        "effort",
        "encoder",
        "amplifier",
        "rig_communication",
        "rig_late",
        "rig_fault",
    ];
    /// The causes a host may ask for with the FAULT bit.
    const HOST_FAULTS: [SafeCause; 6] =
        [SafeCause::HostFault, SafeCause::Deadman, SafeCause::EStop, SafeCause::Force, SafeCause::Position, SafeCause::Heartbeat];

    /// The cause of a fault the rig reports.
    pub fn of_rig(fault: &knee_hal::RigFault) -> SafeCause {
        match fault {
            knee_hal::RigFault::Encoder { .. } => SafeCause::Encoder,
            knee_hal::RigFault::Amplifier { .. } => SafeCause::Amplifier,
            knee_hal::RigFault::Communication => SafeCause::RigCommunication,
            knee_hal::RigFault::LateRead => SafeCause::RigLate,
            knee_hal::RigFault::Other => SafeCause::RigFault,
        }
    }

    /// The cause a host may ask for with the FAULT bit.
    pub fn from_fault_code(code: u32) -> Option<SafeCause> {
        Self::HOST_FAULTS.into_iter().find(|c| *c as u32 == code)
    }
}

/// Why a command was refused ([`State::last_rejection`]).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejection {
    None = 0,
    LayoutVersion = 1,
    NonFinite = 2,
    GainOutOfBounds = 3,
    EffortLimitOutOfBounds = 4,
    WatchdogOutOfBounds = 5,
    StaleSequence = 6,
    UnknownFlags = 7,
    UnknownFaultCode = 8,
    /// From a publisher other than the run's host (refused before validation).
    ForeignPublisher = 9,
    /// With the WALL bit: a normal that is not a unit vector, or a stiffness or damping
    /// outside the bounds.
    WallOutOfBounds = 10,
    /// The FRICTION bit, to a target whose configuration has no friction model.
    FrictionNotConfigured = 11,
}

impl Rejection {
    pub const NAMES: [&'static str; 12] = [
        "none",
        "layout_version",
        "non_finite",
        "gain_out_of_bounds",
        "effort_limit_out_of_bounds",
        "watchdog_out_of_bounds",
        "stale_sequence",
        "unknown_flags",
        "unknown_fault_code",
        "foreign_publisher",
        "wall_out_of_bounds",
        "friction_not_configured",
    ];
}

/// Host → target, every host cycle (Ts1). Joint units: rad for joints 1–2, m for Z; efforts
/// in N·m and N. Gains are full 3×3 matrices, row i giving joint i's effort, so a
/// Cartesian stiffness's joint image Jᵀ K J (eq. 5.31) needs no special case.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "dpm", derive(ZeroCopySend), type_name("knee_ctl.Command.v6"))]
pub struct Command {
    pub layout_version: u32,
    /// [`command_flags`]
    pub flags: u32,
    /// With the FAULT bit: the [`SafeCause`] the host asks for (0 with no fault).
    pub fault_code: u32,
    pub reserved: u32,
    /// Strictly increasing; the target refuses a sequence number that does not move forward.
    pub seq: u64,
    /// Tick of the state this command was computed from.
    pub state_tick: u64,
    /// Host time when the command was written, s (host clock; simulated time in lockstep).
    pub host_time_s: f64,
    /// Desired joint position θ_d.
    pub q_d: [f64; JOINTS],
    /// Desired joint velocity θ̇_d.
    pub dq_d: [f64; JOINTS],
    /// K_p, N·m/rad (N/m for Z), row-major.
    pub kp: [[f64; JOINTS]; JOINTS],
    /// K_d, N·m·s/rad (N·s/m for Z).
    pub kd: [[f64; JOINTS]; JOINTS],
    /// K_i, N·m/(rad·s) (N/(m·s) for Z).
    pub ki: [[f64; JOINTS]; JOINTS],
    /// Clamp of the integral term's output, N·m (N for Z).
    pub integral_limit: [f64; JOINTS],
    /// Feed-forward effort τ_ff.
    pub tau_ff: [f64; JOINTS],
    /// Saturation of the total effort, per joint.
    pub effort_limit: [f64; JOINTS],
    /// Safe state if no fresh command arrives within this time, s.
    pub watchdog_s: f64,
    /// With the WALL bit: the local boundary model, the boundary through this point (base
    /// frame, m)...
    pub wall_point_m: [f64; JOINTS],
    /// ...with this unit outward normal there (toward the region the cutter must not enter)...
    pub wall_normal: [f64; JOINTS],
    /// The wall's stiffness and damping along the normal, N/m and N·s/m.
    pub wall_stiffness_n_per_m: f64,
    pub wall_damping_n_s_per_m: f64,
    /// ...bending along this unit tangent (normal to `wall_normal`)...
    pub wall_tangent: [f64; JOINTS],
    /// ...with this curvature, 1/m: > 0 toward the cutter's side (the inside of a circle), < 0
    /// away from it, 0 a plane (then the tangent may be zero). The target renders the circle of
    /// that curvature, swept along the normal to both (a cylinder), or the plane.
    pub wall_curvature_per_m: f64,
}

/// Target → host, every tick (Ts2); also the row of the full-rate telemetry.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "dpm", derive(ZeroCopySend), type_name("knee_ctl.State.v6"))]
pub struct State {
    pub layout_version: u32,
    /// [`state_flags`]
    pub flags: u32,
    /// [`SafeCause`] of the latched safe state (`None` when armed).
    pub safe_cause: u32,
    /// [`Rejection`] of the last refused command.
    pub last_rejection: u32,
    pub tick: u64,
    /// Target time of this tick, s: tick × Ts2 (deadlines skipped by an overrun included).
    pub time_s: f64,
    /// θ from the encoder counts.
    pub q: [f64; JOINTS],
    /// θ̇: difference of counts, low-pass filtered.
    pub dq: [f64; JOINTS],
    /// θ_d of the command in force.
    pub q_d: [f64; JOINTS],
    /// Effort sent this tick (after saturation and DAC quantisation).
    pub effort: [f64; JOINTS],
    /// Calibrated hand force, base frame, N (eqs. 7.2, 7.5, B.4, B.6).
    pub force_n: [f64; JOINTS],
    pub encoder_counts: [i64; JOINTS],
    pub adc_codes: [i32; JOINTS],
    pub dac_codes: [i32; JOINTS],
    /// Sequence number of the command in force (0: none yet).
    pub cmd_seq: u64,
    /// `state_tick` of the command in force.
    pub cmd_state_tick: u64,
    /// Tick at which the command in force was accepted.
    pub cmd_accepted_tick: u64,
    pub commands_accepted: u64,
    pub commands_rejected: u64,
    /// Times the safe state was entered after start-up.
    pub safe_entries: u64,
    /// Deadlines missed (ticks skipped, never caught up in a burst).
    pub overruns: u64,
    /// Measured time since the previous tick, s (Ts2 in lockstep).
    pub period_s: f64,
    /// How late this tick woke after its deadline, s (0 in lockstep).
    pub lateness_s: f64,
    /// Compute time of the previous tick (emulation, law, plant, publish), s (0 in lockstep).
    pub compute_s: f64,
    /// The wall's force along its normal this tick, N (≤ 0: it pushes back; 0 off the wall).
    pub wall_force_n: f64,
    /// The passivity observer's energy, J: what the wall has absorbed so far (eq. 7 of
    /// Hannaford and Ryu); its controller keeps it from going below zero.
    pub wall_energy_j: f64,
}

/// Bumped on any change to [`HostCycle`].
pub const HOST_CYCLE_LAYOUT_VERSION: u32 = 1;

/// Bumped on any change to [`DrawnConstraint`].
pub const DRAWN_LAYOUT_VERSION: u32 = 1;

/// Bumped on any change to [`CanFrame`].
pub const CAN_FRAME_LAYOUT_VERSION: u32 = 1;

/// Handpiece process → readers (the recorder): one frame seen on the handpiece's CAN bus,
/// either direction, stamped on the handpiece's clock (the target's time). A pass-through for
/// the run's log: the target and the host never read it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "dpm", derive(ZeroCopySend), type_name("knee_ctl.CanFrame.v1"))]
pub struct CanFrame {
    pub layout_version: u32,
    /// Arbitration identifier (11 bits, or 29 with [`can_frame_flags::EXTENDED`]).
    pub arbitration_id: u32,
    /// [`can_frame_flags`] bits.
    pub flags: u32,
    /// Bytes used of `data` (0 to 8).
    pub dlc: u32,
    /// Counts the frames published (1, 2, …): a gap is a frame a reader lost.
    pub seq: u64,
    /// Time of the handpiece step that took the frame in, target time, s.
    pub time_s: f64,
    pub data: [u8; 8],
}

/// Bits of [`CanFrame::flags`].
pub mod can_frame_flags {
    /// A 29-bit identifier.
    pub const EXTENDED: u32 = 1;
    /// Received from a device (clear: sent by the host's node).
    pub const RX: u32 = 2;
    /// Every bit by its name (exported to Python as `CAN_FRAME_FLAGS`).
    pub const NAMED: [(&str, u32); 2] = [("EXTENDED", EXTENDED), ("RX", RX)];
}

impl CanFrame {
    /// A frame of at most 8 data bytes (CAN 2.0).
    pub fn new(seq: u64, time_s: f64, arbitration_id: u32, flags: u32, data: &[u8]) -> Result<CanFrame, String> {
        if data.len() > 8 {
            return Err(format!("data: a CAN frame carries at most 8 bytes, got {}", data.len()));
        }
        let mut f = CanFrame { layout_version: CAN_FRAME_LAYOUT_VERSION, arbitration_id, flags, dlc: data.len() as u32, seq, time_s, data: [0; 8] };
        f.data[..data.len()].copy_from_slice(data);
        Ok(f)
    }
}

/// Host → readers (live view, recorder), once per host cycle: what the interpreter decided.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "dpm", derive(ZeroCopySend), type_name("knee_ctl.HostCycle.v1"))]
pub struct HostCycle {
    pub layout_version: u32,
    /// Zone of the cutter (1, 2 or 3; 0 before the first cycle).
    pub zone: u32,
    /// Sequence number of the command this cycle wrote.
    pub cmd_seq: u64,
    /// Tick of the state the cycle read.
    pub state_tick: u64,
    /// Target time of that state, s.
    pub time_s: f64,
    /// Signed distance to the zone II/III boundary, m (> 0 beyond it).
    pub distance_m: f64,
    /// The host's compute time for this cycle, s.
    pub compute_s: f64,
    /// Constraints swapped in so far (0: the scenario's own).
    pub constraint_swaps: u32,
    /// 1 when this cycle asked the target to re-arm.
    pub rearm: u32,
    /// `seq` of the last drawn constraint the host has answered (0: none yet).
    pub drawn_seq: u64,
    /// The answer: [`drawn_result`] codes.
    pub drawn_result: u32,
    pub reserved: u32,
}

/// Values of [`HostCycle::drawn_result`].
pub mod drawn_result {
    pub const NONE: u32 = 0;
    /// Swapped in between two cycles.
    pub const IN_FORCE: u32 = 1;
    /// The curve fails the host's checks (the table cannot describe it, or it leaves the
    /// monitor region's margin).
    pub const REFUSED_CURVE: u32 = 2;
    /// The cutter was in the new constraint's zone III at the swap.
    pub const REFUSED_CUTTER: u32 = 3;
    /// Every code by its name (exported to Python as `DRAWN_RESULTS`).
    pub const NAMED: [(&str, u32); 4] = [("NONE", NONE), ("IN_FORCE", IN_FORCE), ("REFUSED_CURVE", REFUSED_CURVE), ("REFUSED_CUTTER", REFUSED_CUTTER)];
}

/// Points a drawn constraint may carry.
pub const DRAWN_MAX_POINTS: usize = 512;

/// Live view → host: a closed curve drawn on the page, to become the constraint (5.1.1). The
/// host builds and checks it itself before it swaps it in between two cycles.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "dpm", derive(ZeroCopySend), type_name("knee_ctl.DrawnConstraint.v1"))]
pub struct DrawnConstraint {
    pub layout_version: u32,
    /// Points used of `points_m`.
    pub count: u32,
    /// Strictly increasing.
    pub seq: u64,
    /// The curve's points in the base frame's XY plane, m.
    pub points_m: [[f64; 2]; DRAWN_MAX_POINTS],
}

impl DrawnConstraint {
    /// A drawing of `points` (1 to [`DRAWN_MAX_POINTS`]); the host checks the curve itself.
    pub fn new(seq: u64, points: &[[f64; 2]]) -> Result<DrawnConstraint, String> {
        if points.is_empty() || points.len() > DRAWN_MAX_POINTS {
            return Err(format!("points_m: give 1 to {DRAWN_MAX_POINTS} points, got {}", points.len()));
        }
        let mut c = DrawnConstraint { layout_version: DRAWN_LAYOUT_VERSION, count: points.len() as u32, seq, points_m: [[0.0; 2]; DRAWN_MAX_POINTS] };
        c.points_m[..points.len()].copy_from_slice(points);
        Ok(c)
    }

    /// The points used, if the sample is one this layout can read.
    pub fn points(&self) -> Result<&[[f64; 2]], String> {
        if self.layout_version != DRAWN_LAYOUT_VERSION || self.count as usize > DRAWN_MAX_POINTS {
            return Err(format!("constraint: layout_version {} with {} points refused", self.layout_version, self.count));
        }
        Ok(&self.points_m[..self.count as usize])
    }
}

/// Bumped on any change to [`WorkpieceBlocks`].
pub const WORKPIECE_LAYOUT_VERSION: u32 = 1;

/// Change blocks a [`WorkpieceBlocks`] sample carries (32 KiB of voxels).
pub const WORKPIECE_MAX_BLOCKS: usize = 64;

/// Target → readers (the recorder, the live view), between ticks at 5 Hz while material goes:
/// the simulated workpiece's 8³ voxel blocks changed since the last sample, each whole as it
/// is now, so a later sample of a block supersedes a lost one. Never read for control.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
#[cfg_attr(feature = "dpm", derive(ZeroCopySend), type_name("knee_ctl.WorkpieceBlocks.v1"))]
pub struct WorkpieceBlocks {
    pub layout_version: u32,
    /// Blocks used of `blocks` and `voxels`.
    pub count: u32,
    /// Increments by one per sample: a gap is a sample a reader lost.
    pub seq: u64,
    /// Target time of the tick after which the blocks were taken, s.
    pub time_s: f64,
    /// The material removed so far, m³.
    pub removed_m3: f64,
    /// The grid's lowest corner in the base frame, m, and its voxels' edge, m.
    pub origin_m: [f64; 3],
    pub voxel_m: f64,
    /// Voxels along x, y, z.
    pub dims: [u32; 3],
    /// 1: blocks changed before this sample's time are still to come in the next samples.
    pub more: u32,
    /// Block (bi, bj, bk) holds voxels 8bi..8bi + 8, …
    pub blocks: [[u32; 3]; WORKPIECE_MAX_BLOCKS],
    /// Each block's voxel codes (0 empty), (i, j, k) at (i·8 + j)·8 + k; past the grid's end 0.
    pub voxels: [[u8; knee_hal::WORKPIECE_BLOCK_VOXELS]; WORKPIECE_MAX_BLOCKS],
}

impl WorkpieceBlocks {
    pub fn zeroed() -> WorkpieceBlocks {
        WorkpieceBlocks {
            layout_version: WORKPIECE_LAYOUT_VERSION,
            count: 0,
            seq: 0,
            time_s: 0.0,
            removed_m3: 0.0,
            origin_m: [0.0; 3],
            voxel_m: 0.0,
            dims: [0; 3],
            more: 0,
            blocks: [[0; 3]; WORKPIECE_MAX_BLOCKS],
            voxels: [[0; knee_hal::WORKPIECE_BLOCK_VOXELS]; WORKPIECE_MAX_BLOCKS],
        }
    }
}

/// Target → host: [`TELEMETRY_BLOCK`] consecutive states, so the host records every tick.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
#[cfg_attr(feature = "dpm", derive(ZeroCopySend), type_name("knee_ctl.TelemetryBlock.v6"))]
pub struct TelemetryBlock {
    pub layout_version: u32,
    /// Valid entries in `states` (the last block of a run may be partial).
    pub count: u32,
    /// Increments by one per block.
    pub block_seq: u64,
    pub states: [State; TELEMETRY_BLOCK],
}

/// Names of the f64 vector that carries a [`Command`] across the Python boundary.
#[rustfmt::skip] // laid out by field group
pub const COMMAND_FIELDS: [&str; 61] = [
    "layout_version", "flags", "fault_code", "seq", "state_tick", "host_time_s",
    "q_d0", "q_d1", "q_d2", "dq_d0", "dq_d1", "dq_d2",
    "kp00", "kp01", "kp02", "kp10", "kp11", "kp12", "kp20", "kp21", "kp22",
    "kd00", "kd01", "kd02", "kd10", "kd11", "kd12", "kd20", "kd21", "kd22",
    "ki00", "ki01", "ki02", "ki10", "ki11", "ki12", "ki20", "ki21", "ki22",
    "integral_limit0", "integral_limit1", "integral_limit2",
    "tau_ff0", "tau_ff1", "tau_ff2", "effort_limit0", "effort_limit1", "effort_limit2",
    "watchdog_s",
    "wall_point_m0", "wall_point_m1", "wall_point_m2", "wall_normal0", "wall_normal1", "wall_normal2",
    "wall_stiffness_n_per_m", "wall_damping_n_s_per_m",
    "wall_tangent0", "wall_tangent1", "wall_tangent2", "wall_curvature_per_m",
];

/// Names of the f64 row of a [`State`] (and of each telemetry row).
#[rustfmt::skip] // laid out by field group
pub const STATE_COLUMNS: [&str; 42] = [
    "tick", "time_s", "flags", "safe_cause", "last_rejection",
    "q0", "q1", "q2", "dq0", "dq1", "dq2", "q_d0", "q_d1", "q_d2",
    "effort0", "effort1", "effort2", "force_n0", "force_n1", "force_n2",
    "counts0", "counts1", "counts2", "adc0", "adc1", "adc2", "dac0", "dac1", "dac2",
    "cmd_seq", "cmd_state_tick", "cmd_accepted_tick", "commands_accepted", "commands_rejected",
    "safe_entries", "overruns", "period_s", "lateness_s", "compute_s", "wall_force_n", "wall_energy_j", "layout_version",
];

fn exact_u64(name: &str, v: f64) -> Result<u64, String> {
    if v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v < 9.007_199_254_740_992e15 {
        Ok(v as u64)
    } else {
        Err(format!("command field {name} = {v}: must be a whole number in [0, 2^53)"))
    }
}

fn exact_u32(name: &str, v: f64) -> Result<u32, String> {
    let x = exact_u64(name, v)?;
    u32::try_from(x).map_err(|_| format!("command field {name} = {v}: must fit in 32 bits"))
}

impl Command {
    /// A command that keeps the robot safe: servo off, zero gains.
    pub fn safe() -> Command {
        Command {
            layout_version: LAYOUT_VERSION,
            flags: 0,
            fault_code: 0,
            reserved: 0,
            seq: 0,
            state_tick: 0,
            host_time_s: 0.0,
            q_d: [0.0; JOINTS],
            dq_d: [0.0; JOINTS],
            kp: [[0.0; JOINTS]; JOINTS],
            kd: [[0.0; JOINTS]; JOINTS],
            ki: [[0.0; JOINTS]; JOINTS],
            integral_limit: [0.0; JOINTS],
            tau_ff: [0.0; JOINTS],
            effort_limit: [0.0; JOINTS],
            watchdog_s: 0.03,
            wall_point_m: [0.0; JOINTS],
            wall_normal: [0.0; JOINTS],
            wall_stiffness_n_per_m: 0.0,
            wall_damping_n_s_per_m: 0.0,
            wall_tangent: [0.0; JOINTS],
            wall_curvature_per_m: 0.0,
        }
    }

    /// From the vector of [`COMMAND_FIELDS`]. Only the integer fields are checked here; the
    /// target validates everything else before it applies a command.
    pub fn from_slice(v: &[f64]) -> Result<Command, String> {
        if v.len() != COMMAND_FIELDS.len() {
            return Err(format!("command vector has {} values; the layout has {}", v.len(), COMMAND_FIELDS.len()));
        }
        let a3 = |i: usize| [v[i], v[i + 1], v[i + 2]];
        let m3 = |i: usize| [a3(i), a3(i + 3), a3(i + 6)];
        Ok(Command {
            layout_version: exact_u32("layout_version", v[0])?,
            flags: exact_u32("flags", v[1])?,
            fault_code: exact_u32("fault_code", v[2])?,
            reserved: 0,
            seq: exact_u64("seq", v[3])?,
            state_tick: exact_u64("state_tick", v[4])?,
            host_time_s: v[5],
            q_d: a3(6),
            dq_d: a3(9),
            kp: m3(12),
            kd: m3(21),
            ki: m3(30),
            integral_limit: a3(39),
            tau_ff: a3(42),
            effort_limit: a3(45),
            watchdog_s: v[48],
            wall_point_m: a3(49),
            wall_normal: a3(52),
            wall_stiffness_n_per_m: v[55],
            wall_damping_n_s_per_m: v[56],
            wall_tangent: a3(57),
            wall_curvature_per_m: v[60],
        })
    }

    pub fn to_vec(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(COMMAND_FIELDS.len());
        v.extend([self.layout_version as f64, self.flags as f64, self.fault_code as f64, self.seq as f64, self.state_tick as f64, self.host_time_s]);
        v.extend(self.q_d);
        v.extend(self.dq_d);
        for m in [&self.kp, &self.kd, &self.ki] {
            for row in m.iter() {
                v.extend(row);
            }
        }
        v.extend(self.integral_limit);
        v.extend(self.tau_ff);
        v.extend(self.effort_limit);
        v.push(self.watchdog_s);
        v.extend(self.wall_point_m);
        v.extend(self.wall_normal);
        v.extend([self.wall_stiffness_n_per_m, self.wall_damping_n_s_per_m]);
        v.extend(self.wall_tangent);
        v.push(self.wall_curvature_per_m);
        v
    }
}

impl State {
    pub fn zeroed() -> State {
        State {
            layout_version: LAYOUT_VERSION,
            flags: 0,
            safe_cause: 0,
            last_rejection: 0,
            tick: 0,
            time_s: 0.0,
            q: [0.0; JOINTS],
            dq: [0.0; JOINTS],
            q_d: [0.0; JOINTS],
            effort: [0.0; JOINTS],
            force_n: [0.0; JOINTS],
            encoder_counts: [0; JOINTS],
            adc_codes: [0; JOINTS],
            dac_codes: [0; JOINTS],
            cmd_seq: 0,
            cmd_state_tick: 0,
            cmd_accepted_tick: 0,
            commands_accepted: 0,
            commands_rejected: 0,
            safe_entries: 0,
            overruns: 0,
            period_s: 0.0,
            lateness_s: 0.0,
            compute_s: 0.0,
            wall_force_n: 0.0,
            wall_energy_j: 0.0,
        }
    }

    /// The row of [`STATE_COLUMNS`].
    pub fn write_row(&self, row: &mut [f64]) {
        let mut i = 0;
        let mut put = |x: f64| {
            row[i] = x;
            i += 1;
        };
        put(self.tick as f64);
        put(self.time_s);
        put(self.flags as f64);
        put(self.safe_cause as f64);
        put(self.last_rejection as f64);
        for a in [&self.q, &self.dq, &self.q_d, &self.effort, &self.force_n] {
            a.iter().for_each(|&x| put(x));
        }
        self.encoder_counts.iter().for_each(|&x| put(x as f64));
        self.adc_codes.iter().for_each(|&x| put(x as f64));
        self.dac_codes.iter().for_each(|&x| put(x as f64));
        for x in [self.cmd_seq, self.cmd_state_tick, self.cmd_accepted_tick, self.commands_accepted, self.commands_rejected, self.safe_entries, self.overruns] {
            put(x as f64);
        }
        put(self.period_s);
        put(self.lateness_s);
        put(self.compute_s);
        put(self.wall_force_n);
        put(self.wall_energy_j);
        put(self.layout_version as f64);
    }
}

// -- The side inputs' samples: the simulated operator's hand and the handpiece. --

/// Bumped on any change to [`HandInput`].
pub const HAND_LAYOUT_VERSION: u32 = 1;

/// Host → target, whenever the operator's hand moves.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "dpm", derive(ZeroCopySend), type_name("knee_ctl.HandInput.v1"))]
pub struct HandInput {
    pub layout_version: u32,
    /// 1: the hand holds the handle; 0: it is off (no force).
    pub on_handle: u32,
    /// Strictly increasing.
    pub seq: u64,
    /// X_E2 in the base frame, m.
    pub anchor_m: [f64; 3],
}

impl HandInput {
    pub fn new(seq: u64, anchor_m: [f64; 3], on_handle: bool) -> HandInput {
        HandInput { layout_version: HAND_LAYOUT_VERSION, on_handle: on_handle as u32, seq, anchor_m }
    }
}

/// Bumped on any change to [`HandpieceSample`].
pub const HANDPIECE_LAYOUT_VERSION: u32 = 1;

/// Bits of [`HandpieceSample::flags`].
pub mod handpiece_flags {
    /// The dead-man switch is held.
    pub const DEADMAN_HELD: u32 = 1 << 0;
    /// The emergency stop is pressed.
    pub const ESTOP_PRESSED: u32 = 1 << 1;
    /// The handle's frames arrive with an advancing alive counter within the heartbeat timeout.
    pub const HANDLE_ALIVE: u32 = 1 << 2;
    /// The e-stop's frames arrive likewise.
    pub const ESTOP_ALIVE: u32 = 1 << 3;
    /// The spindle's frames arrive likewise.
    pub const SPINDLE_ALIVE: u32 = 1 << 4;
    /// The spindle reports that it turns.
    pub const SPINDLE_RUNNING: u32 = 1 << 5;
    /// The spindle reports a fault.
    pub const SPINDLE_FAULT: u32 = 1 << 6;
    pub const ALL: u32 = (1 << 7) - 1;
    /// Every bit by its name (exported to Python as `HANDPIECE_FLAGS`).
    pub const NAMED: [(&str, u32); 7] = [
        ("DEADMAN_HELD", DEADMAN_HELD),
        ("ESTOP_PRESSED", ESTOP_PRESSED),
        ("HANDLE_ALIVE", HANDLE_ALIVE),
        ("ESTOP_ALIVE", ESTOP_ALIVE),
        ("SPINDLE_ALIVE", SPINDLE_ALIVE),
        ("SPINDLE_RUNNING", SPINDLE_RUNNING),
        ("SPINDLE_FAULT", SPINDLE_FAULT),
    ];
}

/// Handpiece process → target (and host, and any reader), on every change and every cycle.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "dpm", derive(ZeroCopySend), type_name("knee_ctl.Handpiece.v1"))]
pub struct HandpieceSample {
    pub layout_version: u32,
    /// [`handpiece_flags`]
    pub flags: u32,
    /// Strictly increasing.
    pub seq: u64,
    /// The handpiece process's time of the poll behind this sample, s (its clock).
    pub time_s: f64,
    /// The spindle's reported speed, rpm.
    pub spindle_speed_rpm: f64,
    /// The spindle's reported motor current, A.
    pub spindle_current_a: f64,
    /// CAN frames taken in since the process started (the devices' and unknown ones).
    pub frames_received: u64,
}

impl HandpieceSample {
    pub fn new(seq: u64, time_s: f64, flags: u32) -> HandpieceSample {
        HandpieceSample { layout_version: HANDPIECE_LAYOUT_VERSION, flags, seq, time_s, spindle_speed_rpm: 0.0, spindle_current_a: 0.0, frames_received: 0 }
    }

    /// Why this handpiece does not allow motion, most serious first; None when it does.
    pub fn interlock(&self) -> Option<SafeCause> {
        use handpiece_flags as hf;
        if self.flags & hf::ESTOP_PRESSED != 0 {
            Some(SafeCause::EStop)
        } else if self.flags & hf::ESTOP_ALIVE == 0 || self.flags & hf::HANDLE_ALIVE == 0 {
            Some(SafeCause::Heartbeat)
        } else if self.flags & hf::DEADMAN_HELD == 0 {
            Some(SafeCause::Deadman)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn command_round_trips_through_its_vector() {
        let mut c = Command::safe();
        c.seq = 42;
        c.flags = command_flags::SERVO_ENABLE | command_flags::REARM;
        c.kp[1][2] = 3.5;
        c.ki[2][0] = -1.0;
        c.effort_limit = [1.0, 2.0, 3.0];
        let v = c.to_vec();
        assert_eq!(v.len(), COMMAND_FIELDS.len());
        assert_eq!(v[COMMAND_FIELDS.iter().position(|&n| n == "kp12").unwrap()], 3.5);
        assert_eq!(Command::from_slice(&v).unwrap(), c);
    }

    #[test]
    fn integer_fields_must_be_whole() {
        let mut v = Command::safe().to_vec();
        v[3] = 1.5;
        assert!(Command::from_slice(&v).unwrap_err().contains("seq"));
        v[3] = f64::NAN;
        assert!(Command::from_slice(&v).is_err());
    }

    /// docs/dpm.md names the three structs' iceoryx2 types by the layout version.
    #[cfg(feature = "dpm")]
    #[test]
    fn the_type_names_carry_the_layout_version() {
        // SAFETY: type_name only returns the derive's string.
        let names = unsafe { [<Command as ZeroCopySend>::type_name(), <State as ZeroCopySend>::type_name(), <TelemetryBlock as ZeroCopySend>::type_name()] };
        for (name, structure) in names.iter().zip(["Command", "State", "TelemetryBlock"]) {
            assert_eq!(*name, format!("knee_ctl.{structure}.v{LAYOUT_VERSION}"));
        }
    }

    #[test]
    fn state_row_fills_every_column() {
        let mut row = vec![-1.0; STATE_COLUMNS.len()];
        State::zeroed().write_row(&mut row);
        assert!(row.iter().all(|&x| x != -1.0));
    }
}

/// One field of a DPM struct, for documentation and for clients in other languages.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldInfo {
    pub structure: &'static str,
    pub name: &'static str,
    pub offset: usize,
    pub size: usize,
    pub rust_type: &'static str,
}

fn field_of<T, F>(_: fn(&T) -> &F) -> (usize, &'static str) {
    (core::mem::size_of::<F>(), core::any::type_name::<F>())
}

macro_rules! describe {
    ($t:ident: $($f:ident),* $(,)?) => {
        vec![$({
            let (size, rust_type) = field_of(|s: &$t| &s.$f);
            FieldInfo { structure: stringify!($t), name: stringify!($f), offset: core::mem::offset_of!($t, $f), size, rust_type }
        }),*]
    };
}

/// The byte layout of every DPM struct, in field order.
pub fn describe_layout() -> Vec<FieldInfo> {
    let mut v = describe!(Command: layout_version, flags, fault_code, reserved, seq, state_tick, host_time_s, q_d, dq_d, kp, kd, ki,
        integral_limit, tau_ff, effort_limit, watchdog_s, wall_point_m, wall_normal, wall_stiffness_n_per_m, wall_damping_n_s_per_m,
        wall_tangent, wall_curvature_per_m);
    v.extend(describe!(State: layout_version, flags, safe_cause, last_rejection, tick, time_s, q, dq, q_d, effort,
        force_n, encoder_counts, adc_codes, dac_codes, cmd_seq, cmd_state_tick, cmd_accepted_tick, commands_accepted,
        commands_rejected, safe_entries, overruns, period_s, lateness_s, compute_s, wall_force_n, wall_energy_j));
    v.extend(describe!(TelemetryBlock: layout_version, count, block_seq, states));
    v.extend(describe!(HandpieceSample: layout_version, flags, seq, time_s, spindle_speed_rpm, spindle_current_a, frames_received));
    v.extend(describe!(HostCycle: layout_version, zone, cmd_seq, state_tick, time_s, distance_m, compute_s, constraint_swaps, rearm, drawn_seq,
        drawn_result, reserved));
    v.extend(describe!(DrawnConstraint: layout_version, count, seq, points_m));
    v.extend(describe!(HandInput: layout_version, on_handle, seq, anchor_m));
    v.extend(describe!(CanFrame: layout_version, arbitration_id, flags, dlc, seq, time_s, data));
    v.extend(describe!(WorkpieceBlocks: layout_version, count, seq, time_s, removed_m3, origin_m, voxel_m, dims, more, blocks, voxels));
    v
}

/// Size in bytes of each DPM struct.
pub fn struct_sizes() -> [(&'static str, usize); 9] {
    [
        ("Command", core::mem::size_of::<Command>()),
        ("State", core::mem::size_of::<State>()),
        ("TelemetryBlock", core::mem::size_of::<TelemetryBlock>()),
        ("HandpieceSample", core::mem::size_of::<HandpieceSample>()),
        ("HostCycle", core::mem::size_of::<HostCycle>()),
        ("DrawnConstraint", core::mem::size_of::<DrawnConstraint>()),
        ("HandInput", core::mem::size_of::<HandInput>()),
        ("CanFrame", core::mem::size_of::<CanFrame>()),
        ("WorkpieceBlocks", core::mem::size_of::<WorkpieceBlocks>()),
    ]
}

#[cfg(test)]
mod layout_tests {
    use super::*;

    #[test]
    fn the_name_tables_end_with_the_last_variant() {
        assert_eq!(SafeCause::NAMES.len(), SafeCause::RigFault as usize + 1);
        assert_eq!(Rejection::NAMES.len(), Rejection::FrictionNotConfigured as usize + 1);
        assert_eq!(SafeCause::NAMES[SafeCause::HostFault as usize], "host_fault");
        assert_eq!(SafeCause::from_fault_code(SafeCause::Heartbeat as u32), Some(SafeCause::Heartbeat));
        assert_eq!(SafeCause::from_fault_code(SafeCause::Watchdog as u32), None, "only the host's causes");
        assert_eq!(SafeCause::from_fault_code(SafeCause::Handpiece as u32), None, "the target's own verdict");
        assert_eq!(SafeCause::from_fault_code(11), None);
    }

    #[test]
    fn the_description_covers_every_byte_without_padding() {
        let fields = describe_layout();
        for (name, size) in struct_sizes() {
            let mut end = 0;
            for f in fields.iter().filter(|f| f.structure == name) {
                assert_eq!(f.offset, end, "{name}.{}: a gap (padding) before it", f.name);
                end = f.offset + f.size;
            }
            assert_eq!(end, size, "{name}: fields do not reach the end of the struct");
        }
    }
}
