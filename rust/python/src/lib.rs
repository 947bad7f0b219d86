//! `knee_ctl._native`: the thin pyo3 layer over the target and the simulated rig. It only
//! converts types and maps errors; the algorithms live in `knee-target` and `firmware-sim`.

use core::time::Duration;
use firmware_sim::{AnyRig, CuttingConfig, HandConfig, RigParams};
use knee_dsp::tick::hand_input::HandInput;
use knee_dsp::tick::handpiece_input::{handpiece_flags, HandpieceSample};
use knee_dsp::wire::layout::{
    self, command_flags, state_flags, Command, DrawnConstraint, HostCycle, Rejection, SafeCause, State, COMMAND_FIELDS, DRAWN_LAYOUT_VERSION,
    DRAWN_MAX_POINTS, HOST_CYCLE_LAYOUT_VERSION, STATE_COLUMNS,
};
use knee_dsp::wire::ports::{self, CommandWriter, HandWriter, HandpiecePorts, HostPorts, ReaderPorts, TargetPorts};
use knee_dsp::drive::lockstep::Lockstep as CoreLockstep;
use knee_dsp::drive::realtime::{self, RealtimeOptions};
use knee_dsp::drive::timing::{apply_realtime, LoopTiming, RealtimeGranted, RealtimeSetup};
use knee_dsp::{TargetConfig, TargetCore};
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1};
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

create_exception!(_native, ConfigError, PyValueError, "A configuration (rig, target, hand) is invalid; the message names the field.");
create_exception!(_native, DpmError, PyRuntimeError, "The shared memory (iceoryx2) failed.");

fn config_err(e: String) -> PyErr {
    ConfigError::new_err(e)
}
fn dpm_err(e: String) -> PyErr {
    DpmError::new_err(e)
}

/// The simulated rig its rig file describes (the 3-DOF arm, or chapter 4's one-link rig).
fn sim_rig(rig_toml: &str, hand_json: &str, cutting_json: &str, seed: u64, ts2_s: f64) -> PyResult<AnyRig> {
    let hand: HandConfig = serde_json::from_str(hand_json).map_err(|e| config_err(format!("hand: {e}")))?;
    hand.validate().map_err(config_err)?;
    let cutting: CuttingConfig = serde_json::from_str(cutting_json).map_err(|e| config_err(format!("cutting: {e}")))?;
    cutting.validate().map_err(config_err)?;
    AnyRig::from_toml(rig_toml, hand, cutting, seed, ts2_s).map_err(config_err)
}

fn target_core(cfg: TargetConfig, rig: &AnyRig) -> PyResult<TargetCore> {
    if &cfg.io != rig.io() {
        // One set of scales for both ends of the wire (a real rig's would come from its file).
        return Err(config_err("target io differs from the rig file's io; give the rig's [io] to both".into()));
    }
    Ok(TargetCore::new(cfg))
}

fn state_row<'py>(py: Python<'py>, s: &State) -> Bound<'py, PyArray1<f64>> {
    let mut row = vec![0.0; STATE_COLUMNS.len()];
    s.write_row(&mut row);
    PyArray1::from_vec(py, row)
}

fn rows<'py>(py: Python<'py>, states: impl ExactSizeIterator<Item = State>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let n = states.len();
    let w = STATE_COLUMNS.len();
    let mut data = vec![0.0; n * w];
    for (i, s) in states.enumerate() {
        s.write_row(&mut data[i * w..(i + 1) * w]);
    }
    PyArray1::from_vec(py, data).reshape([n, w])
}

fn command(v: &PyReadonlyArray1<f64>) -> PyResult<Command> {
    Command::from_slice(v.as_slice()?).map_err(PyValueError::new_err)
}

/// The shipped thesis rig file (`firmware_sim/rigs/thesis_3dof.toml`).
#[pyfunction]
fn default_rig_toml() -> &'static str {
    firmware_sim::DEFAULT_RIG_TOML
}

/// Parses and validates a rig file; returns it as JSON (ConfigError names a bad field).
#[pyfunction]
fn parse_rig(toml_text: &str) -> PyResult<String> {
    let p = RigParams::from_toml(toml_text).map_err(config_err)?;
    serde_json::to_string(&p).map_err(|e| config_err(e.to_string()))
}

/// Parses and validates a one-link rig file (chapter 4); returns it as JSON, with `io` the
/// scales in effect (ideal ones when `ideal_io` is set).
#[pyfunction]
fn parse_one_dof_rig(toml_text: &str) -> PyResult<String> {
    let p = firmware_sim::OneDofParams::from_toml(toml_text).map_err(config_err)?;
    let mut v = serde_json::to_value(&p).map_err(|e| config_err(e.to_string()))?;
    v["io"] = serde_json::to_value(p.io()).map_err(|e| config_err(e.to_string()))?;
    Ok(v.to_string())
}

/// The shipped one-link rig file of chapter 4 (`firmware_sim/rigs/thesis_1dof.toml`).
#[pyfunction]
fn one_dof_rig_toml() -> &'static str {
    firmware_sim::THESIS_1DOF_TOML
}

/// Validates a target configuration (JSON); ConfigError names a bad field.
#[pyfunction]
fn check_target_config(target_json: &str) -> PyResult<()> {
    TargetConfig::from_json(target_json).map(|_| ()).map_err(config_err)
}

/// The shared-memory files of a run, by its prefix.
#[pyfunction]
fn run_files(prefix: &str) -> PyResult<Vec<String>> {
    Ok(ports::run_files(prefix).map_err(dpm_err)?.into_iter().map(|p| p.display().to_string()).collect())
}

/// Removes a finished run's shared-memory files; fails while a process of it is alive.
#[pyfunction]
fn remove_run_files(prefix: &str) -> PyResult<usize> {
    ports::remove_run_files(prefix).map_err(dpm_err)
}

/// Removes the shared memory of crashed runs (no process of theirs alive); returns their prefixes.
#[pyfunction]
fn clean_stale_runs() -> PyResult<Vec<String>> {
    ports::clean_stale_runs().map_err(dpm_err)
}

/// Spectral radius of the sampled PD inner loop (knee_stability) over a grid: float64 array
/// (len(ts2), len(kp), len(kd)); < 1 is stable. SI units. ConfigError names a bad point.
#[pyfunction]
#[pyo3(signature = (inertia, viscous, ts2_values, kp_values, kd_values, delay_samples=1, velocity_filter_hz=None))]
#[allow(clippy::too_many_arguments)]
fn stability_map<'py>(
    py: Python<'py>, inertia: f64, viscous: f64, ts2_values: PyReadonlyArray1<'py, f64>, kp_values: PyReadonlyArray1<'py, f64>,
    kd_values: PyReadonlyArray1<'py, f64>, delay_samples: usize, velocity_filter_hz: Option<f64>,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let base = knee_stability::LoopParams::new(inertia, viscous, 0.0, 0.0, 1.0)
        .with_delay(delay_samples)
        .with_velocity_filter(velocity_filter_hz);
    let vec = |a: &PyReadonlyArray1<f64>| a.as_array().iter().copied().collect::<Vec<f64>>();
    let (ts2, kp, kd) = (vec(&ts2_values), vec(&kp_values), vec(&kd_values));
    let grid = py.detach(|| knee_stability::map_with(&base, &ts2, &kp, &kd, true)).map_err(|e| config_err(e.to_string()))?;
    let flat: Vec<f64> = grid.into_iter().flatten().flatten().collect();
    PyArray1::from_vec(py, flat).reshape([ts2.len(), kp.len(), kd.len()])
}

/// The DPM's byte layout: (struct, field, offset, size, Rust type) for every field, in order.
#[pyfunction]
fn dpm_layout() -> Vec<(&'static str, &'static str, usize, usize, &'static str)> {
    layout::describe_layout().into_iter().map(|f| (f.structure, f.name, f.offset, f.size, f.rust_type)).collect()
}

/// Size in bytes of each DPM struct.
#[pyfunction]
fn dpm_struct_sizes() -> Vec<(&'static str, usize)> {
    layout::struct_sizes().to_vec()
}

/// The lockstep simulation: target ticks and the simulated rig on simulated time.
#[pyclass(unsendable, module = "knee_ctl._native")]
struct Lockstep {
    inner: CoreLockstep<AnyRig>,
    hand_seq: u64,
}

#[pymethods]
impl Lockstep {
    #[new]
    fn new(target_json: &str, rig_toml: &str, hand_json: &str, cutting_json: &str, seed: u64, host_delay_ticks: u32) -> PyResult<Self> {
        let cfg = TargetConfig::from_json(target_json).map_err(config_err)?;
        let rig = sim_rig(rig_toml, hand_json, cutting_json, seed, cfg.ts2_s)?;
        let core = target_core(cfg, &rig)?;
        Ok(Lockstep { inner: CoreLockstep::new(core, rig, host_delay_ticks).map_err(config_err)?, hand_seq: 0 })
    }

    /// The latest state as a row of STATE_COLUMNS.
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        state_row(py, self.inner.state())
    }

    /// One host period with `command` (a COMMAND_FIELDS vector) or none.
    #[pyo3(signature = (command=None))]
    fn step(&mut self, command: Option<PyReadonlyArray1<f64>>) -> PyResult<()> {
        let cmd = command.as_ref().map(self::command).transpose()?;
        self.inner.step(cmd.as_ref());
        Ok(())
    }

    /// The simulated operator's hand (eq. 5.49's X_E2, m, base frame) from the next tick on,
    /// through the target's checks (ValueError names what is wrong; nothing changes then).
    fn set_hand(&mut self, anchor_m: [f64; 3], on_handle: bool) -> PyResult<()> {
        self.hand_seq += 1;
        self.inner.set_hand(&HandInput::new(self.hand_seq, anchor_m, on_handle)).map_err(|e| PyValueError::new_err(e.message()))
    }

    /// The handpiece's sample (the `handpiece` service's fields) from the next tick on,
    /// through the target's checks (ValueError names what is wrong; nothing changes then).
    fn set_handpiece(&mut self, seq: u64, time_s: f64, flags: u32, spindle_speed_rpm: f64, spindle_current_a: f64, frames_received: u64) -> PyResult<()> {
        let h = HandpieceSample { spindle_speed_rpm, spindle_current_a, frames_received, ..HandpieceSample::new(seq, time_s, flags) };
        self.inner.set_handpiece(&h).map_err(|e| PyValueError::new_err(e.message()))
    }

    /// Handpiece samples taken and refused by the target.
    #[getter]
    fn handpiece_counts(&self) -> (u64, u64) {
        self.inner.handpiece_counts()
    }

    /// Ends the run: one last tick in the safe state.
    fn finish(&mut self) {
        self.inner.finish();
    }

    /// Every tick's state since the last drain, one row per tick.
    fn drain<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        rows(py, self.inner.drain().into_iter())
    }

    /// The simulation's ground truth (no real rig has it): time, q, dq, cutter position, hand force.
    fn truth<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let t = self.inner.rig().truth();
        let d = PyDict::new(py);
        d.set_item("time_s", t.time_s)?;
        d.set_item("q", t.q.to_vec())?;
        d.set_item("dq", t.dq.to_vec())?;
        d.set_item("x_m", t.x_m.to_vec())?;
        d.set_item("hand_force_n", t.hand_force_n.to_vec())?;
        Ok(d)
    }
}

/// A reference carried into `py.detach`, which runs its closure on this same thread: the
/// iceoryx2 ports (single-threaded) never reach another thread.
struct SameThread<'a, T>(&'a T);
// SAFETY: `Python::detach` calls the closure on the calling thread and returns before the
// reference's owner can be touched again; nothing is sent to another thread.
unsafe impl<T> Send for SameThread<'_, T> {}
unsafe impl<T> Sync for SameThread<'_, T> {}
impl<T> SameThread<'_, T> {
    fn get(&self) -> &T {
        self.0
    }
}

/// The host's ends of the DPM of run `prefix`.
#[pyclass(unsendable, module = "knee_ctl._native")]
struct HostPort {
    inner: HostPorts,
    telemetry: TelemetryGaps,
}

/// Waits in slices of at most 50 ms with the GIL released, checking for signals between them.
fn wait_interruptible(py: Python<'_>, timeout_s: f64, wait: impl Fn(Duration) -> Result<bool, String> + Sync) -> PyResult<bool> {
    let mut left = timeout_s.max(0.0);
    loop {
        let slice = left.min(0.05);
        let woke = py.detach(|| wait(Duration::from_secs_f64(slice)));
        if woke.map_err(dpm_err)? {
            return Ok(true);
        }
        left -= slice;
        py.check_signals()?;
        if left <= 0.0 {
            return Ok(false);
        }
    }
}

/// A telemetry subscriber's bookkeeping: the blocks it should see next, and those it lost.
#[derive(Default)]
struct TelemetryGaps {
    next_block: Option<u64>,
    blocks_lost: u64,
}

impl TelemetryGaps {
    fn drain<'py>(&mut self, py: Python<'py>, drain: impl FnOnce(&mut dyn FnMut(&layout::TelemetryBlock)) -> Result<(), String>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let mut states = Vec::new();
        let (mut next, mut lost) = (self.next_block, 0);
        drain(&mut |b| {
            if let Some(n) = next {
                lost += b.block_seq.saturating_sub(n);
            }
            next = Some(b.block_seq + 1);
            states.extend_from_slice(&b.states[..b.count as usize]);
        })
        .map_err(dpm_err)?;
        self.next_block = next;
        self.blocks_lost += lost;
        rows(py, states.into_iter())
    }
}

#[pymethods]
impl HostPort {
    #[new]
    #[pyo3(signature = (prefix, role="knee-host"))]
    fn new(prefix: &str, role: &str) -> PyResult<Self> {
        Ok(HostPort { inner: HostPorts::open(prefix, role).map_err(dpm_err)?, telemetry: TelemetryGaps::default() })
    }

    /// Waits up to `timeout_s` for the target's wake-up; True if it came. Ctrl-C still works,
    /// and the GIL is released while waiting (the live view's server thread runs then).
    fn wait(&self, py: Python<'_>, timeout_s: f64) -> PyResult<bool> {
        let ports = SameThread(&self.inner);
        wait_interruptible(py, timeout_s, |d| ports.get().wait_wakeup(d))
    }

    /// The newest state (a STATE_COLUMNS row) if one arrived since the last call, else None.
    fn latest_state<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
        Ok(self.inner.latest_state().map_err(dpm_err)?.map(|s| state_row(py, &s)))
    }

    /// Publishes a COMMAND_FIELDS vector.
    fn publish(&self, command: PyReadonlyArray1<f64>) -> PyResult<()> {
        self.inner.publish(&self::command(&command)?).map_err(dpm_err)
    }

    /// Every telemetry tick received since the last call, one row per tick.
    fn drain<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let inner = &self.inner;
        self.telemetry.drain(py, |f| inner.drain_telemetry(f))
    }

    /// Telemetry blocks dropped because the host read too late (each is TELEMETRY_BLOCK ticks).
    #[getter]
    fn blocks_lost(&self) -> u64 {
        self.telemetry.blocks_lost
    }

    /// The newest handpiece sample if one arrived since the last call: (seq, time_s, flags,
    /// spindle_speed_rpm, spindle_current_a, frames_received).
    fn latest_handpiece(&self) -> PyResult<Option<HandpieceTuple>> {
        Ok(self.inner.latest_handpiece().map_err(dpm_err)?.as_ref().map(handpiece_tuple))
    }

    /// Publishes what this cycle decided, for the readers (live view, recorder), with the
    /// answer to the last drawn constraint taken (`drawn_seq`, a DRAWN_RESULTS code).
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (zone, cmd_seq, state_tick, time_s, distance_m, compute_s, constraint_swaps, rearm, drawn_seq=0, drawn_result=0))]
    fn publish_cycle(
        &self, zone: u32, cmd_seq: u64, state_tick: u64, time_s: f64, distance_m: f64, compute_s: f64, constraint_swaps: u32, rearm: bool, drawn_seq: u64,
        drawn_result: u32,
    ) -> PyResult<()> {
        let c = HostCycle {
            layout_version: HOST_CYCLE_LAYOUT_VERSION,
            zone,
            cmd_seq,
            state_tick,
            time_s,
            distance_m,
            compute_s,
            constraint_swaps,
            rearm: rearm as u32,
            drawn_seq,
            drawn_result,
            reserved: 0,
        };
        self.inner.publish_cycle(&c).map_err(dpm_err)
    }

    /// The oldest drawn constraint not yet taken: (seq, points as an (n, 2) array, m), or None.
    /// A sample of another layout version or with a bad count raises DpmError.
    fn take_constraint<'py>(&self, py: Python<'py>) -> PyResult<Option<(u64, Bound<'py, PyArray2<f64>>)>> {
        let Some(c) = self.inner.take_constraint().map_err(dpm_err)? else { return Ok(None) };
        if c.layout_version != DRAWN_LAYOUT_VERSION || c.count as usize > DRAWN_MAX_POINTS {
            return Err(dpm_err(format!("constraint: layout_version {} with {} points refused", c.layout_version, c.count)));
        }
        let pts: Vec<Vec<f64>> = c.points_m[..c.count as usize].iter().map(|p| p.to_vec()).collect();
        Ok(Some((c.seq, PyArray2::from_vec2(py, &pts).map_err(|e| PyValueError::new_err(e.to_string()))?)))
    }
}

type HandpieceTuple = (u64, f64, u32, f64, f64, u64);

fn handpiece_tuple(h: &HandpieceSample) -> HandpieceTuple {
    (h.seq, h.time_s, h.flags, h.spindle_speed_rpm, h.spindle_current_a, h.frames_received)
}

/// The handpiece process's ends of run `prefix`: it publishes the CAN devices' state on the
/// `handpiece` service (the service allows this one publisher) and reads the target's state.
#[pyclass(unsendable, module = "knee_ctl._native")]
struct HandpiecePort {
    inner: HandpiecePorts,
    seq: u64,
}

#[pymethods]
impl HandpiecePort {
    #[new]
    #[pyo3(signature = (prefix, role="knee-handpiece"))]
    fn new(prefix: &str, role: &str) -> PyResult<Self> {
        Ok(HandpiecePort { inner: HandpiecePorts::open(prefix, role).map_err(dpm_err)?, seq: 0 })
    }

    /// Publishes one sample (HANDPIECE_FLAGS bits); returns its sequence number.
    fn publish(&mut self, time_s: f64, flags: u32, spindle_speed_rpm: f64, spindle_current_a: f64, frames_received: u64) -> PyResult<u64> {
        self.seq += 1;
        let h = HandpieceSample { spindle_speed_rpm, spindle_current_a, frames_received, ..HandpieceSample::new(self.seq, time_s, flags) };
        self.inner.publish(&h).map_err(dpm_err)?;
        Ok(self.seq)
    }

    /// The newest state (a STATE_COLUMNS row) if one arrived since the last call, else None.
    fn latest_state<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
        Ok(self.inner.latest_state().map_err(dpm_err)?.map(|s| state_row(py, &s)))
    }
}

/// A reader's ends of run `prefix` (live view, recorder, tools): the state, the host's
/// cycles and the handpiece; with `draws`, the right to send drawn constraints to the host.
#[pyclass(unsendable, module = "knee_ctl._native")]
struct ReaderPort {
    inner: ReaderPorts,
    telemetry: TelemetryGaps,
    seq: u64,
}

#[pymethods]
impl ReaderPort {
    #[new]
    #[pyo3(signature = (prefix, role="knee-reader", draws=false))]
    fn new(prefix: &str, role: &str, draws: bool) -> PyResult<Self> {
        Ok(ReaderPort { inner: ReaderPorts::open(prefix, role, draws).map_err(dpm_err)?, telemetry: TelemetryGaps::default(), seq: 0 })
    }

    /// As HostPort.wait: the target's wake-up, every host period.
    fn wait(&self, py: Python<'_>, timeout_s: f64) -> PyResult<bool> {
        let ports = SameThread(&self.inner);
        wait_interruptible(py, timeout_s, |d| ports.get().wait_wakeup(d))
    }

    /// Every telemetry tick received since the last call, one row per tick.
    fn drain<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let inner = &self.inner;
        self.telemetry.drain(py, |f| inner.drain_telemetry(f))
    }

    /// Telemetry blocks dropped because this reader read too late.
    #[getter]
    fn blocks_lost(&self) -> u64 {
        self.telemetry.blocks_lost
    }

    /// The newest state (a STATE_COLUMNS row) if one arrived since the last call, else None.
    fn latest_state<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
        Ok(self.inner.latest_state().map_err(dpm_err)?.map(|s| state_row(py, &s)))
    }

    /// The newest host cycle if one arrived since the last call: (zone, cmd_seq, state_tick,
    /// time_s, distance_m, compute_s, constraint_swaps, rearm, drawn_seq, drawn_result).
    #[allow(clippy::type_complexity)]
    fn latest_cycle(&self) -> PyResult<Option<(u32, u64, u64, f64, f64, f64, u32, bool, u64, u32)>> {
        Ok(self.inner.latest_cycle().map_err(dpm_err)?.map(|c| {
            (c.zone, c.cmd_seq, c.state_tick, c.time_s, c.distance_m, c.compute_s, c.constraint_swaps, c.rearm != 0, c.drawn_seq, c.drawn_result)
        }))
    }

    /// The newest handpiece sample if one arrived since the last call (as HostPort's).
    fn latest_handpiece(&self) -> PyResult<Option<HandpieceTuple>> {
        Ok(self.inner.latest_handpiece().map_err(dpm_err)?.as_ref().map(handpiece_tuple))
    }

    /// Sends a drawn closed curve ((n, 2) array, m) to the host; returns its sequence number.
    fn publish_constraint(&mut self, points_m: numpy::PyReadonlyArray2<f64>) -> PyResult<u64> {
        let a = points_m.as_array();
        if a.ncols() != 2 || a.nrows() == 0 || a.nrows() > DRAWN_MAX_POINTS {
            return Err(PyValueError::new_err(format!("points_m: need an (n, 2) array with 1 ≤ n ≤ {DRAWN_MAX_POINTS}, got {:?}", a.shape())));
        }
        self.seq += 1;
        let mut c = DrawnConstraint { layout_version: DRAWN_LAYOUT_VERSION, count: a.nrows() as u32, seq: self.seq, points_m: [[0.0; 2]; DRAWN_MAX_POINTS] };
        for (i, row) in a.rows().into_iter().enumerate() {
            c.points_m[i] = [row[0], row[1]];
        }
        self.inner.publish_constraint(&c).map_err(dpm_err)?;
        Ok(self.seq)
    }
}

/// A command publisher alone on run `prefix` (tools, benchmarks, fault tests).
#[pyclass(unsendable, module = "knee_ctl._native")]
struct CommandPort {
    inner: CommandWriter,
}

#[pymethods]
impl CommandPort {
    #[new]
    #[pyo3(signature = (prefix, role="knee-writer"))]
    fn new(prefix: &str, role: &str) -> PyResult<Self> {
        Ok(CommandPort { inner: CommandWriter::open(prefix, role).map_err(dpm_err)? })
    }

    /// Publishes a COMMAND_FIELDS vector.
    fn publish(&self, command: PyReadonlyArray1<f64>) -> PyResult<()> {
        self.inner.publish(&self::command(&command)?).map_err(dpm_err)
    }
}

/// The simulated operator's hand on run `prefix` (host → target, the `hand` service, latest
/// value): the live view's mouse, or a script. The target checks every sample.
#[pyclass(unsendable, module = "knee_ctl._native")]
struct HandPort {
    inner: HandWriter,
    seq: u64,
}

#[pymethods]
impl HandPort {
    #[new]
    #[pyo3(signature = (prefix, role="knee-hand"))]
    fn new(prefix: &str, role: &str) -> PyResult<Self> {
        Ok(HandPort { inner: HandWriter::open(prefix, role).map_err(dpm_err)?, seq: 0 })
    }

    /// Publishes X_E2 (m, base frame) and whether the hand holds the handle.
    fn publish(&mut self, anchor_m: [f64; 3], on_handle: bool) -> PyResult<()> {
        self.seq += 1;
        self.inner.publish(&HandInput::new(self.seq, anchor_m, on_handle)).map_err(dpm_err)
    }
}

/// The target process: the fixed-rate loop over the DPM with the simulated rig.
#[pyclass(unsendable, module = "knee_ctl._native")]
struct Target {
    core: TargetCore,
    rig: AnyRig,
    ports: TargetPorts,
}

#[pymethods]
impl Target {
    /// Opens the DPM of run `prefix` (after cleaning what dead processes of it left).
    #[new]
    fn new(target_json: &str, rig_toml: &str, hand_json: &str, cutting_json: &str, seed: u64, prefix: &str) -> PyResult<Self> {
        let cfg = TargetConfig::from_json(target_json).map_err(config_err)?;
        let rig = sim_rig(rig_toml, hand_json, cutting_json, seed, cfg.ts2_s)?;
        let core = target_core(cfg, &rig)?;
        ports::cleanup_dead_nodes(prefix).map_err(dpm_err)?;
        let ports = TargetPorts::open(prefix).map_err(dpm_err)?;
        Ok(Target { core, rig, ports })
    }

    /// Asks for real-time service (each refusal becomes a warning in the result), then runs
    /// until the host stops it, SIGINT/SIGTERM, or `max_ticks`. Returns a dict: `final_state`
    /// (a STATE_COLUMNS row), `timing` (µs distributions of lateness, period and compute),
    /// `overruns`, `hands_accepted` and `hands_rejected` (the simulated operator's hand
    /// samples over the `hand` service) and `realtime` (what was granted, with warnings).
    #[pyo3(signature = (spin_us=50.0, max_ticks=None, fifo_priority=None, cpu=None, lock_memory=false))]
    fn run<'py>(&mut self, py: Python<'py>, spin_us: f64, max_ticks: Option<u64>, fifo_priority: Option<i32>, cpu: Option<usize>, lock_memory: bool) -> PyResult<Bound<'py, PyDict>> {
        realtime::install_stop_signals();
        let granted = apply_realtime(&RealtimeSetup { fifo_priority, cpu, lock_memory });
        let opts = RealtimeOptions { spin_ns: (spin_us * 1e3) as i64, max_ticks };
        let report = realtime::run(&mut self.core, &mut self.rig, &self.ports, &opts).map_err(dpm_err)?;
        let d = PyDict::new(py);
        d.set_item("final_state", state_row(py, &report.final_state))?;
        d.set_item("timing", timing_dict(py, &report.timing)?)?;
        d.set_item("overruns", report.overruns)?;
        d.set_item("hands_accepted", report.hands_accepted)?;
        d.set_item("hands_rejected", report.hands_rejected)?;
        d.set_item("handpiece_accepted", report.handpiece_accepted)?;
        d.set_item("handpiece_rejected", report.handpiece_rejected)?;
        d.set_item("realtime", granted_dict(py, &granted)?)?;
        Ok(d)
    }
}

fn timing_dict<'py>(py: Python<'py>, t: &LoopTiming) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for ((name, dist), hist) in t.summary().into_iter().zip([&t.lateness, &t.period, &t.compute]) {
        let e = PyDict::new(py);
        // The histogram itself, for plots: (value µs, count) of every non-empty bucket.
        let buckets: Vec<(f64, u64)> = hist.iter_recorded().map(|v| (v.value_iterated_to() as f64 * 1e-3, v.count_at_value())).collect();
        e.set_item("buckets", buckets)?;
        e.set_item("count", dist.count)?;
        e.set_item("p50", dist.p50_us)?;
        e.set_item("p99", dist.p99_us)?;
        e.set_item("p999", dist.p999_us)?;
        e.set_item("max", dist.max_us)?;
        d.set_item(name, e)?;
    }
    Ok(d)
}

fn granted_dict<'py>(py: Python<'py>, g: &RealtimeGranted) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("fifo_priority", g.fifo_priority)?;
    d.set_item("cpu", g.cpu)?;
    d.set_item("memory_locked", g.memory_locked)?;
    d.set_item("warnings", g.warnings.clone())?;
    Ok(d)
}

/// The receiving end of the DPM latency benchmark: the target's command subscriber, polled
/// in a spin, records now − `state_tick` (the sender puts CLOCK_MONOTONIC ns there) for `n`
/// commands or until `timeout_s`. Returns the latencies in ns.
#[pyfunction]
fn bench_dpm_receive<'py>(py: Python<'py>, prefix: &str, n: usize, timeout_s: f64) -> PyResult<Bound<'py, PyArray1<f64>>> {
    use knee_dsp::drive::timing::now_ns;
    let ports = TargetPorts::open(prefix).map_err(dpm_err)?;
    println!("{{\"ready\": true}}");
    use std::io::Write;
    let _ = std::io::stdout().flush();
    let mut lat = Vec::with_capacity(n);
    let end = now_ns() + (timeout_s * 1e9) as i64;
    while lat.len() < n && now_ns() < end {
        ports
            .receive_commands(|c| {
                let now = now_ns();
                lat.push((now - c.state_tick as i64) as f64);
            })
            .map_err(dpm_err)?;
        core::hint::spin_loop();
    }
    Ok(PyArray1::from_vec(py, lat))
}

/// The jitter benchmark at the rate in `target_json`: `blocks` pairs of blocks of
/// `block_ticks` ticks, the floor loop then the target's loop, in this thread with the given
/// real-time setup (released afterwards). `command` arms the target and is re-offered every
/// host period. Returns µs distributions for both loops, their missed deadlines, the
/// per-part compute of a tick (plant, target core) and what the OS granted.
#[pyfunction]
#[pyo3(signature = (target_json, rig_toml, hand_json, cutting_json, seed, prefix, command, blocks, block_ticks, spin_us, fifo_priority=None, cpu=None, lock_memory=false))]
#[allow(clippy::too_many_arguments)]
fn bench_jitter<'py>(
    py: Python<'py>, target_json: &str, rig_toml: &str, hand_json: &str, cutting_json: &str, seed: u64, prefix: &str,
    command: PyReadonlyArray1<f64>, blocks: u32, block_ticks: u64, spin_us: f64, fifo_priority: Option<i32>, cpu: Option<usize>, lock_memory: bool,
) -> PyResult<Bound<'py, PyDict>> {
    use knee_hal::Rig;
    use knee_dsp::drive::bench::{floor_block, knee_block};
    let cfg = TargetConfig::from_json(target_json).map_err(config_err)?;
    let ts2_s = cfg.ts2_s;
    let mut rig = sim_rig(rig_toml, hand_json, cutting_json, seed, ts2_s)?;
    let mut core = target_core(cfg, &rig)?;
    let mut cmd = self::command(&command)?;
    let ports = TargetPorts::open(prefix).map_err(dpm_err)?;
    let granted = apply_realtime(&RealtimeSetup { fifo_priority, cpu, lock_memory });
    let period_ns = (ts2_s * 1e9).round() as i64;
    let (mut floor, mut knee) = (LoopTiming::default(), LoopTiming::default());
    let (mut floor_missed, mut knee_missed) = (0, 0);
    let mut outcome = Ok(());
    for b in 0..blocks {
        floor_missed += floor_block(period_ns, block_ticks, &mut floor);
        match knee_block(&mut core, &mut rig, &ports, &mut cmd, b as u64 * block_ticks * 4, b as u64 * block_ticks, block_ticks, (spin_us * 1e3) as i64, &mut knee) {
            Ok(m) => knee_missed += m,
            Err(e) => {
                outcome = Err(e);
                break;
            }
        }
    }
    // The parts of a tick, without the clock's help: the plant (one tick of rig time) and the
    // target core (emulation, validation, law, DAC).
    let (mut plant, mut law) = (LoopTiming::default(), LoopTiming::default());
    let t0 = rig.truth().time_s;
    for i in 1..=block_ticks.min(20_000) {
        let t = t0 + i as f64 * ts2_s;
        let a = knee_dsp::drive::timing::now_ns();
        let inputs = rig.read(t);
        let b = knee_dsp::drive::timing::now_ns();
        let (out, _) = core.tick(&inputs, i, t);
        let c = knee_dsp::drive::timing::now_ns();
        rig.write(t, &out);
        plant.record_compute(b - a);
        law.record_compute(c - b);
    }
    knee_dsp::drive::timing::release_realtime();
    outcome.map_err(dpm_err)?;
    let d = PyDict::new(py);
    d.set_item("floor", timing_dict(py, &floor)?)?;
    d.set_item("knee", timing_dict(py, &knee)?)?;
    d.set_item("floor_missed", floor_missed)?;
    d.set_item("knee_missed", knee_missed)?;
    d.set_item("plant", timing_dict(py, &plant)?.get_item("compute")?)?;
    d.set_item("core", timing_dict(py, &law)?.get_item("compute")?)?;
    d.set_item("realtime", granted_dict(py, &granted)?)?;
    Ok(d)
}

fn flags_dict<'py>(py: Python<'py>, items: &[(&str, u32)]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in items {
        d.set_item(*k, *v)?;
    }
    Ok(d)
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("LAYOUT_VERSION", layout::LAYOUT_VERSION)?;
    m.add("TELEMETRY_BLOCK", layout::TELEMETRY_BLOCK)?;
    m.add("COMMAND_FIELDS", COMMAND_FIELDS.to_vec())?;
    m.add("STATE_COLUMNS", STATE_COLUMNS.to_vec())?;
    m.add("SAFE_CAUSES", SafeCause::NAMES.to_vec())?;
    m.add("REJECTIONS", Rejection::NAMES.to_vec())?;
    m.add(
        "COMMAND_FLAGS",
        flags_dict(py, &[("SERVO_ENABLE", command_flags::SERVO_ENABLE), ("CUTTER", command_flags::CUTTER),
            ("REARM", command_flags::REARM), ("INTEGRAL_ENABLE", command_flags::INTEGRAL_ENABLE),
            ("STOP", command_flags::STOP), ("FAULT", command_flags::FAULT), ("DEADMAN", command_flags::DEADMAN),
            ("ESTOP", command_flags::ESTOP)])?,
    )?;
    m.add(
        "STATE_FLAGS",
        flags_dict(py, &[("SAFE", state_flags::SAFE), ("SERVO_ON", state_flags::SERVO_ON), ("BRAKE_ON", state_flags::BRAKE_ON),
            ("CUTTER_ON", state_flags::CUTTER_ON), ("FINAL", state_flags::FINAL)])?,
    )?;
    m.add(
        "HANDPIECE_FLAGS",
        flags_dict(py, &[("DEADMAN_HELD", handpiece_flags::DEADMAN_HELD), ("ESTOP_PRESSED", handpiece_flags::ESTOP_PRESSED),
            ("HANDLE_ALIVE", handpiece_flags::HANDLE_ALIVE), ("ESTOP_ALIVE", handpiece_flags::ESTOP_ALIVE),
            ("SPINDLE_ALIVE", handpiece_flags::SPINDLE_ALIVE), ("SPINDLE_RUNNING", handpiece_flags::SPINDLE_RUNNING),
            ("SPINDLE_FAULT", handpiece_flags::SPINDLE_FAULT)])?,
    )?;
    m.add("DRAWN_MAX_POINTS", DRAWN_MAX_POINTS)?;
    m.add(
        "DRAWN_RESULTS",
        flags_dict(py, &[("NONE", layout::drawn_result::NONE), ("IN_FORCE", layout::drawn_result::IN_FORCE),
            ("REFUSED_CURVE", layout::drawn_result::REFUSED_CURVE), ("REFUSED_CUTTER", layout::drawn_result::REFUSED_CUTTER)])?,
    )?;
    m.add("ConfigError", py.get_type::<ConfigError>())?;
    m.add("DpmError", py.get_type::<DpmError>())?;
    m.add_function(wrap_pyfunction!(default_rig_toml, m)?)?;
    m.add_function(wrap_pyfunction!(parse_rig, m)?)?;
    m.add_function(wrap_pyfunction!(parse_one_dof_rig, m)?)?;
    m.add_function(wrap_pyfunction!(one_dof_rig_toml, m)?)?;
    m.add_function(wrap_pyfunction!(check_target_config, m)?)?;
    m.add_function(wrap_pyfunction!(run_files, m)?)?;
    m.add_function(wrap_pyfunction!(dpm_layout, m)?)?;
    m.add_function(wrap_pyfunction!(bench_jitter, m)?)?;
    m.add_function(wrap_pyfunction!(stability_map, m)?)?;
    m.add_function(wrap_pyfunction!(bench_dpm_receive, m)?)?;
    m.add_function(wrap_pyfunction!(dpm_struct_sizes, m)?)?;
    m.add_function(wrap_pyfunction!(remove_run_files, m)?)?;
    m.add_function(wrap_pyfunction!(clean_stale_runs, m)?)?;
    m.add_class::<Lockstep>()?;
    m.add_class::<HostPort>()?;
    m.add_class::<CommandPort>()?;
    m.add_class::<HandPort>()?;
    m.add_class::<HandpiecePort>()?;
    m.add_class::<ReaderPort>()?;
    m.add_class::<Target>()?;
    Ok(())
}
