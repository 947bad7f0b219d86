//! `knee_ctl._native`: the pyo3 layer over the target (`knee-dsp`), the rigs it knows by name
//! (the simulated ones of `firmware-sim`, and `knee-fault-rig`) and the stability analysis
//! (`knee-stability`). A pass-through: each function converts its arguments, calls one of
//! theirs and maps the errors ([`errors`]).

mod errors;
mod json_encode;

use core::time::Duration;
use knee_dsp::drive::bench::{self, JitterOptions};
use knee_dsp::drive::driver::Driver;
use knee_dsp::drive::lockstep::Lockstep as CoreLockstep;
use knee_dsp::drive::realtime::{self, RealtimeOptions};
use knee_dsp::drive::timing::RealtimeSetup;
use knee_dsp::tick::hand_input::HandNumbering;
use knee_dsp::tick::limits;
use knee_dsp::wire::host::{state_row, state_rows, wait_in_slices, TelemetryReader};
use knee_dsp::wire::layout::{
    self, can_frame_flags, command_flags, drawn_result, handpiece_flags, state_flags, CanFrame, Command, DrawnConstraint, HandpieceSample, HostCycle,
    Rejection, SafeCause, COMMAND_FIELDS, DRAWN_MAX_POINTS, HOST_CYCLE_LAYOUT_VERSION, STATE_COLUMNS,
};
use knee_dsp::wire::ports::{Allowed, CommandWriter, HandWriter, HandpiecePorts, HostPorts, HostWriters, ReaderPorts, TargetPorts, TargetWriters};
use knee_dsp::wire::run_files as dpm_files;
use knee_dsp::{TargetConfig, TargetCore};
use knee_hal::registry::{BoxedRig, RigRegistry, RigRequest, SimWorld};
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

/// JSON from the Rust side as Python objects (dicts, lists, numbers).
fn from_json<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (v.to_string(),))
}

fn row<'py>(py: Python<'py>, s: &layout::State) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_vec(py, state_row(s))
}

fn rows<'py>(py: Python<'py>, states: &[layout::State]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray1::from_vec(py, state_rows(states)).reshape([states.len(), STATE_COLUMNS.len()])
}

fn command(v: &PyReadonlyArray1<f64>) -> PyResult<Command> {
    Command::from_slice(v.as_slice()?).map_err(errors::value)
}

/// One JSON object per row of `rows` (a 2-D float table), its fields as `fields` describes
/// them ([`json_encode::FieldSpec`]): the recording's messages of a block, encoded at once.
#[pyfunction]
fn json_rows<'py>(py: Python<'py>, rows: PyReadonlyArray2<'py, f64>, fields: Vec<json_encode::FieldSpec>) -> PyResult<Vec<Bound<'py, PyBytes>>> {
    let ncols = rows.shape()[1];
    let fields = json_encode::fields(fields, ncols).map_err(errors::value)?;
    let table = rows.as_slice()?; // C-contiguous (the caller's np.ascontiguousarray)
    let mut out = Vec::with_capacity(1024);
    let nrows = rows.shape()[0];
    let mut messages = Vec::with_capacity(nrows);
    for r in 0..nrows {
        out.clear();
        json_encode::encode(&mut out, &table[r * ncols..(r + 1) * ncols], &fields);
        messages.push(PyBytes::new(py, &out));
    }
    Ok(messages)
}

/// The rigs this extension's target knows, by the name a rig file gives in `driver`. A rig
/// crate joins here with one line (docs/real_rig.md); nothing in the target changes.
fn rigs() -> RigRegistry {
    let mut registry = firmware_sim::registry();
    knee_fault_rig::register(&mut registry).expect("rig names are distinct");
    registry
}

/// The parts of the world a target runs in, as the one payload names them
/// (`knee_ctl.config.resolved.NativeWorld`, the only schema of it on the Python side).
const WORLD_FIELDS: [&str; 5] = ["target", "rig_toml", "hand", "cutting", "seed"];

/// The target and its rig (the one the rig file names) from one payload: the target's
/// configuration, the rig file's text, the simulated operator's hand, the cutting model and the
/// seed. A part missing, unknown or of the wrong kind is a ConfigError naming it
/// (`world.<part>`); each part is then read by its own parser, the target's and the rig's, as
/// a file of its own.
fn target_and_rig(world_json: &str) -> PyResult<(TargetCore, BoxedRig)> {
    use knee_hal::Rig;
    let world: serde_json::Value = serde_json::from_str(world_json).map_err(|e| errors::config(format!("world: not JSON ({e})")))?;
    let serde_json::Value::Object(mut world) = world else {
        return Err(errors::config(format!("world: give an object of {}", WORLD_FIELDS.join(", "))));
    };
    if let Some(extra) = world.keys().find(|k| !WORLD_FIELDS.contains(&k.as_str())) {
        return Err(errors::config(format!("world.{extra}: unknown part; the world has {}", WORLD_FIELDS.join(", "))));
    }
    let mut part = |name: &str| world.remove(name).ok_or_else(|| errors::config(format!("world.{name}: missing")));
    let (target, rig_toml, hand, cutting, seed) = (part("target")?, part("rig_toml")?, part("hand")?, part("cutting")?, part("seed")?);
    let rig_toml = rig_toml.as_str().ok_or_else(|| errors::config("world.rig_toml: give the rig file's text"))?;
    let seed = seed.as_u64().ok_or_else(|| errors::config("world.seed: give a whole number from 0 to 2^64 - 1"))?;
    let (target_json, hand_json, cutting_json) = (target.to_string(), hand.to_string(), cutting.to_string());
    let cfg = TargetConfig::from_json(&target_json).map_err(|e| errors::config(format!("world.target: {e}")))?;
    let request = RigRequest { rig_toml, tick_s: cfg.ts2_s, seed, world: SimWorld { hand_json: &hand_json, cutting_json: &cutting_json } };
    let rig = rigs().build(&request).map_err(errors::config)?;
    Ok((TargetCore::new(cfg.for_rig(rig.io()).map_err(errors::config)?), rig))
}

/// What the material model's workpiece grid would take, from the cutting JSON, without making
/// it: {lo_m, hi_m, voxel_m, dims, bytes, budget_bytes, finest_voxel_m} (ConfigError names a
/// bad field; eq. 6.18's JSON has no grid).
#[pyfunction]
fn workpiece_grid<'py>(py: Python<'py>, cutting_json: &str) -> PyResult<Bound<'py, PyAny>> {
    let cutting: firmware_sim::CuttingConfig = serde_json::from_str(cutting_json).map_err(|e| errors::config(format!("cutting: {e}")))?;
    let firmware_sim::CuttingConfig::Material(m) = cutting else {
        return Err(errors::config("cutting: eq. 6.18's model has no workpiece grid"));
    };
    let plan = m.grid_plan().map_err(errors::config)?;
    from_json(py, &serde_json::to_value(plan).map_err(errors::config)?)
}

/// Checks a cutting JSON as the simulated rig will (every field, the grid's memory); ConfigError
/// names a bad field.
#[pyfunction]
fn check_cutting(cutting_json: &str) -> PyResult<()> {
    let cutting: firmware_sim::CuttingConfig = serde_json::from_str(cutting_json).map_err(|e| errors::config(format!("cutting: {e}")))?;
    cutting.validate().map_err(errors::config)
}

/// A rig's workpiece as a dict (None without one): `materials` (an (nx, ny, nz) uint8 array of
/// material codes, 0 empty), `origin_m`, `voxel_m`, `removed_m3` and the cutting force's
/// `peak_force_n`, `mean_force_n` and `cutting_time_s`; `true_position_m` and
/// `true_rotation_rad` where the rig knows where the workpiece truly is. For scoring the cut
/// and the registration, never for control.
fn workpiece_dict<'py>(py: Python<'py>, rig: &BoxedRig) -> PyResult<Option<Bound<'py, PyAny>>> {
    use knee_hal::Rig;
    let Some(w) = rig.workpiece_view() else {
        return Ok(None);
    };
    let d = PyDict::new(py);
    d.set_item("materials", PyArray1::from_slice(py, w.materials).reshape(w.dims)?)?;
    d.set_item("origin_m", w.origin_m.to_vec())?;
    d.set_item("voxel_m", w.voxel_m)?;
    d.set_item("removed_m3", w.removed_m3)?;
    d.set_item("peak_force_n", w.cutting.peak_force_n)?;
    d.set_item("mean_force_n", w.cutting.mean_force_n)?;
    d.set_item("cutting_time_s", w.cutting.cutting_time_s)?;
    if let Some(p) = w.pose {
        d.set_item("true_position_m", p.position_m.to_vec())?;
        d.set_item("true_rotation_rad", p.rotation_rad.to_vec())?;
    }
    Ok(Some(d.into_any()))
}

fn workpiece_sample<'py>(py: Python<'py>, w: &layout::WorkpieceBlocks) -> PyResult<Bound<'py, PyDict>> {
    if w.layout_version != layout::WORKPIECE_LAYOUT_VERSION || w.count as usize > layout::WORKPIECE_MAX_BLOCKS {
        return Err(errors::dpm(format!("workpiece: layout_version {} with {} blocks refused", w.layout_version, w.count)));
    }
    let n = w.count as usize;
    let d = PyDict::new(py);
    d.set_item("seq", w.seq)?;
    d.set_item("time_s", w.time_s)?;
    d.set_item("removed_m3", w.removed_m3)?;
    d.set_item("origin_m", w.origin_m.to_vec())?;
    d.set_item("voxel_m", w.voxel_m)?;
    d.set_item("dims", w.dims.to_vec())?;
    d.set_item("more", w.more != 0)?;
    d.set_item("blocks", PyArray1::from_vec(py, w.blocks[..n].iter().flatten().map(|&x| x as i64).collect()).reshape([n, 3])?)?;
    d.set_item("voxels", PyArray1::from_slice(py, w.voxels[..n].as_flattened()).reshape([n, 8, 8, 8])?)?;
    Ok(d)
}

/// The material model's workpiece as a run starts, made from the cutting JSON as the
/// simulated rig makes it (a reader's starting grid, which the `workpiece` service's changes
/// then update): the dict of `Target.workpiece` without the tally. ConfigError names a bad field.
#[pyfunction]
fn workpiece_initial<'py>(py: Python<'py>, cutting_json: &str) -> PyResult<Bound<'py, PyAny>> {
    let cutting: firmware_sim::CuttingConfig = serde_json::from_str(cutting_json).map_err(|e| errors::config(format!("cutting: {e}")))?;
    let firmware_sim::CuttingConfig::Material(m) = cutting else {
        return Err(errors::config("cutting: eq. 6.18's model has no workpiece grid"));
    };
    let w = firmware_sim::workpiece::Workpiece::new(&m, 0.0).map_err(errors::config)?;
    let spec = w.grid().spec();
    let d = PyDict::new(py);
    d.set_item("materials", PyArray1::from_slice(py, w.grid().bytes()).reshape(spec.dims)?)?;
    d.set_item("origin_m", spec.origin_m.to_vec())?;
    d.set_item("voxel_m", spec.voxel_m)?;
    Ok(d.into_any())
}

/// The rig drivers the target knows: (name, summary) pairs.
#[pyfunction]
fn rig_drivers() -> Vec<(&'static str, &'static str)> {
    rigs().entries().iter().map(|e| (e.name, e.summary)).collect()
}

/// The shipped thesis rig file (`firmware_sim/rigs/thesis_3dof.toml`).
#[pyfunction]
fn default_rig_toml() -> &'static str {
    firmware_sim::DEFAULT_RIG_TOML
}

/// Parses and validates a rig file through the driver it names; returns the host's model of
/// the robot as JSON (ConfigError names a bad field).
#[pyfunction]
fn parse_rig(toml_text: &str) -> PyResult<String> {
    rigs().describe(toml_text).map_err(errors::config)
}

/// Parses and validates a one-link rig file (chapter 4); returns it as JSON, with `io` the
/// scales in effect (ideal ones when `ideal_io` is set).
#[pyfunction]
fn parse_one_dof_rig(toml_text: &str) -> PyResult<String> {
    firmware_sim::one_dof_rig_json(toml_text).map_err(errors::config)
}

/// The shipped one-link rig file of chapter 4 (`firmware_sim/rigs/thesis_1dof.toml`).
#[pyfunction]
fn one_dof_rig_toml() -> &'static str {
    firmware_sim::THESIS_1DOF_TOML
}

/// Validates a target configuration (JSON); ConfigError names a bad field.
#[pyfunction]
fn check_target_config(target_json: &str) -> PyResult<()> {
    TargetConfig::from_json(target_json).map(|_| ()).map_err(errors::config)
}

/// The shared-memory files of a run, by its prefix.
#[pyfunction]
fn run_files(prefix: &str) -> PyResult<Vec<String>> {
    Ok(dpm_files::run_files(prefix).map_err(errors::dpm)?.into_iter().map(|p| p.display().to_string()).collect())
}

/// Removes a finished run's shared-memory files; fails while a process of it is alive.
#[pyfunction]
fn remove_run_files(prefix: &str) -> PyResult<usize> {
    dpm_files::remove_run_files(prefix).map_err(errors::dpm)
}

/// Removes the shared memory of crashed runs (no process of theirs alive); returns their prefixes.
#[pyfunction]
fn clean_stale_runs() -> PyResult<Vec<String>> {
    dpm_files::clean_stale_runs().map_err(errors::dpm)
}

/// Spectral radius of the sampled PD inner loop (knee_stability) over a grid: float64 array
/// (len(ts2), len(kp), len(kd)); < 1 is stable. SI units; `delay_samples` the computation
/// delay in samples, whole or not (0.3: the torque reaches the DAC 0.3 Ts2 after its sample).
/// ConfigError names a bad point.
#[pyfunction]
#[pyo3(signature = (inertia, viscous, ts2_values, kp_values, kd_values, delay_samples=1.0, velocity_filter_hz=None))]
#[allow(clippy::too_many_arguments)]
fn stability_map<'py>(
    py: Python<'py>,
    inertia: f64,
    viscous: f64,
    ts2_values: PyReadonlyArray1<'py, f64>,
    kp_values: PyReadonlyArray1<'py, f64>,
    kd_values: PyReadonlyArray1<'py, f64>,
    delay_samples: f64,
    velocity_filter_hz: Option<f64>,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let base = knee_stability::LoopParams::new(inertia, viscous, 0.0, 0.0, 1.0).with_delay_ticks(delay_samples).with_velocity_filter(velocity_filter_hz);
    let (ts2, kp, kd) = (ts2_values.to_vec()?, kp_values.to_vec()?, kd_values.to_vec()?);
    let flat = py.detach(|| knee_stability::map_flat(&base, &ts2, &kp, &kd)).map_err(errors::config)?;
    PyArray1::from_vec(py, flat).reshape([ts2.len(), kp.len(), kd.len()])
}

/// Spectral radius of the coupled arm's sampled loop (knee_stability::coupled) at each of k
/// configurations: `masses`, `kp`, `kd` of shape (k, n, n) (M(q), and the gain matrices as the
/// joints feel them), `viscous` the n axes' B; the sampling as [`stability_map`]'s. float64
/// array (k,); ConfigError names the configuration and the bad field.
#[pyfunction]
#[pyo3(signature = (masses, viscous, kp, kd, ts2, delay_samples=1.0, velocity_filter_hz=None, velocity_window_samples=1))]
#[allow(clippy::too_many_arguments)]
fn coupled_spectral_radii<'py>(
    py: Python<'py>,
    masses: PyReadonlyArray3<'py, f64>,
    viscous: PyReadonlyArray1<'py, f64>,
    kp: PyReadonlyArray3<'py, f64>,
    kd: PyReadonlyArray3<'py, f64>,
    ts2: f64,
    delay_samples: f64,
    velocity_filter_hz: Option<f64>,
    velocity_window_samples: usize,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    use knee_stability::coupled::{try_spectral_radius, CoupledLoop};
    if kp.shape() != masses.shape() || kd.shape() != masses.shape() {
        return Err(errors::config(format!("kp, kd: shapes {:?} and {:?} must be the masses' {:?}", kp.shape(), kd.shape(), masses.shape())));
    }
    let nested =
        |a: &PyReadonlyArray3<'py, f64>| -> Vec<Vec<Vec<f64>>> { a.as_array().outer_iter().map(|m| m.outer_iter().map(|r| r.to_vec()).collect()).collect() };
    let (m, p, d, b) = (nested(&masses), nested(&kp), nested(&kd), viscous.to_vec()?);
    let sampling = knee_stability::LoopParams::new(1.0, 0.0, 0.0, 0.0, ts2)
        .with_delay_ticks(delay_samples)
        .with_velocity_filter(velocity_filter_hz)
        .with_velocity_window(velocity_window_samples);
    let radii = py
        .detach(|| {
            (0..m.len())
                .map(|k| {
                    let l = CoupledLoop { mass: m[k].clone(), viscous: b.clone(), kp: p[k].clone(), kd: d[k].clone(), sampling };
                    try_spectral_radius(&l).map_err(|e| format!("configuration {k}: {e}"))
                })
                .collect::<Result<Vec<f64>, String>>()
        })
        .map_err(errors::config)?;
    Ok(PyArray1::from_vec(py, radii))
}

/// The wall's loop along its normal (knee_stability::wall) from the binding's tuples:
/// axis = (m_n kg, b_n N·s/m, k_s N/m, b_s N·s/m), sampling = (Ts2 s, delay ticks, filter Hz
/// or None, velocity window samples).
fn wall_loop(axis: (f64, f64, f64, f64), sampling: (f64, f64, Option<f64>, usize)) -> knee_stability::wall::WallLoop {
    use knee_stability::wall::{NormalAxis, Sampling, WallLoop};
    WallLoop {
        axis: NormalAxis { mass_kg: axis.0, viscous_n_s_per_m: axis.1, strategy_stiffness_n_per_m: axis.2, strategy_damping_n_s_per_m: axis.3 },
        sampling: Sampling { ts2_s: sampling.0, delay_ticks: sampling.1, velocity_filter_hz: sampling.2, velocity_window_samples: sampling.3 },
    }
}

/// Spectral radius of the wall's sampled loop over (stiffness, damping): float64 array
/// (len(stiffness), len(damping)); < 1 is stable. ConfigError names a bad point.
#[pyfunction]
fn wall_stability_map<'py>(
    py: Python<'py>,
    axis: (f64, f64, f64, f64),
    sampling: (f64, f64, Option<f64>, usize),
    stiffness_values: PyReadonlyArray1<'py, f64>,
    damping_values: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (k, b) = (stiffness_values.to_vec()?, damping_values.to_vec()?);
    let wall = wall_loop(axis, sampling);
    let flat = py.detach(|| wall.map_flat(&k, &b)).map_err(errors::config)?;
    PyArray1::from_vec(py, flat).reshape([k.len(), b.len()])
}

/// Spectral radius of the wall's sampled loop at one (stiffness N/m, damping N·s/m).
#[pyfunction]
fn wall_spectral_radius(axis: (f64, f64, f64, f64), sampling: (f64, f64, Option<f64>, usize), stiffness_n_per_m: f64, damping_n_s_per_m: f64) -> PyResult<f64> {
    wall_loop(axis, sampling).spectral_radius(stiffness_n_per_m, damping_n_s_per_m).map_err(errors::config)
}

/// The largest stable wall stiffness at one damping, scanning [0, stiffness_max] in `steps`
/// and bisecting: ("below", k N/m), ("throughout", None) or ("nowhere", None).
#[pyfunction]
#[pyo3(signature = (axis, sampling, damping_n_s_per_m, stiffness_max_n_per_m, steps=200))]
fn wall_max_stable_stiffness(
    axis: (f64, f64, f64, f64),
    sampling: (f64, f64, Option<f64>, usize),
    damping_n_s_per_m: f64,
    stiffness_max_n_per_m: f64,
    steps: usize,
) -> PyResult<(&'static str, Option<f64>)> {
    use knee_stability::wall::StiffnessLimit;
    Ok(match wall_loop(axis, sampling).max_stable_stiffness(damping_n_s_per_m, stiffness_max_n_per_m, steps).map_err(errors::config)? {
        StiffnessLimit::Below(k) => ("below", Some(k)),
        StiffnessLimit::Throughout => ("throughout", None),
        StiffnessLimit::Nowhere => ("nowhere", None),
    })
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
#[pyclass(module = "knee_ctl._native")]
struct Lockstep {
    inner: CoreLockstep<BoxedRig>,
    hands: HandNumbering,
}

#[pymethods]
impl Lockstep {
    #[new]
    fn new(world_json: &str, host_delay_ticks: u32) -> PyResult<Self> {
        let (core, rig) = target_and_rig(world_json)?;
        Ok(Lockstep { inner: CoreLockstep::new(core, rig, host_delay_ticks).map_err(errors::config)?, hands: HandNumbering::default() })
    }

    /// The latest state as a row of STATE_COLUMNS.
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        row(py, self.inner.state())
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
        self.inner.set_hand(&self.hands.next(anchor_m, on_handle)).map_err(|e| errors::value(e.message()))
    }

    /// The simulated probing hand's next touch (`touch_json`: aim, direction, speeds, push;
    /// docs/registration.md) from the next tick on; ValueError names a bad field.
    fn set_probe(&mut self, touch_json: &str) -> PyResult<()> {
        use knee_hal::Rig;
        self.inner.rig_mut().set_probe(touch_json).map_err(errors::value)
    }

    /// The simulated milling hand's path moved by a registration's placement
    /// (`placement_json`: rotation row by row, translation_m), its pass started over; ValueError
    /// names a bad field, or a hand that is not the milling hand.
    fn place_hand(&mut self, placement_json: &str) -> PyResult<()> {
        use knee_hal::Rig;
        self.inner.rig_mut().place_hand(placement_json).map_err(errors::value)
    }

    /// The probing hand's touch: None before the first, else (done, met).
    fn probe_state(&self) -> Option<(bool, bool)> {
        use knee_hal::Rig;
        self.inner.rig().probe_state()
    }

    /// The handpiece's sample (the `handpiece` service's fields) from the next tick on,
    /// through the target's checks (ValueError names what is wrong; nothing changes then).
    fn set_handpiece(&mut self, seq: u64, time_s: f64, flags: u32, spindle_speed_rpm: f64, spindle_current_a: f64, frames_received: u64) -> PyResult<()> {
        let h = HandpieceSample { spindle_speed_rpm, spindle_current_a, frames_received, ..HandpieceSample::new(seq, time_s, flags) };
        self.inner.set_handpiece(&h).map_err(|e| errors::value(e.message()))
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
        rows(py, &self.inner.drain())
    }

    /// The simulation's ground truth (no real rig has it: None): time, q, dq, cutter position, hand force.
    fn truth<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        use knee_hal::Rig;
        self.inner.rig().ground_truth().map(|t| from_json(py, &firmware_sim::truth_json(&t))).transpose()
    }

    /// The simulated workpiece as cut so far (None without one): see `Target.workpiece`.
    fn workpiece<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        workpiece_dict(py, self.inner.rig())
    }

    /// The cutting part of the ground truth as one row (None without truth): time (s), the
    /// cutting force (N, base frame, x y z), the removal rate (m³/s) and the volume removed
    /// (m³). What the lockstep's cutting table takes every host period, without the dict.
    fn cutting_row(&self) -> Option<(f64, f64, f64, f64, f64, f64)> {
        use knee_hal::Rig;
        self.inner
            .rig()
            .ground_truth()
            .map(|t| (t.time_s, t.cutting_force_n[0], t.cutting_force_n[1], t.cutting_force_n[2], t.removal_rate_m3_per_s, t.removed_m3))
    }
}

/// A reference carried into `py.detach`, which runs its closure on this same thread: the
/// iceoryx2 ports (single-threaded) never reach another thread.
struct SameThread<'a, T>(&'a T);
// SAFETY: `Python::detach` calls the closure on the calling thread and returns before the
// reference's owner can be touched again; nothing is sent to another thread.
unsafe impl<T> Send for SameThread<'_, T> {}
// SAFETY: as for Send: the reference is only ever used on the thread that made it.
unsafe impl<T> Sync for SameThread<'_, T> {}
impl<T> SameThread<'_, T> {
    fn get(&self) -> &T {
        self.0
    }
}

/// The longest the host's wait holds the GIL off and Ctrl-C unseen.
const WAIT_SLICE: Duration = Duration::from_millis(50);

/// The host's ends of the DPM of run `prefix`.
#[pyclass(unsendable, module = "knee_ctl._native")]
struct HostPort {
    inner: HostPorts,
    telemetry: TelemetryReader,
}

#[pymethods]
impl HostPort {
    /// `handpiece` and `constraint` name the one writer taken on each service: a publisher id
    /// (hex, from that process's ready line), "first" or "none" (every sample refused).
    #[new]
    #[pyo3(signature = (prefix, role="knee-host", handpiece="none", constraint="none"))]
    fn new(prefix: &str, role: &str, handpiece: &str, constraint: &str) -> PyResult<Self> {
        let writers = HostWriters { handpiece: allowed("handpiece", handpiece)?, constraint: allowed("constraint", constraint)? };
        Ok(HostPort { inner: HostPorts::open(prefix, role, writers).map_err(errors::dpm)?, telemetry: TelemetryReader::default() })
    }

    /// The command publisher's id (hex), for the target's `command` writer.
    #[getter]
    fn publisher_id(&self) -> String {
        format!("{:x}", self.inner.command_publisher_id())
    }

    /// Samples refused on each service read, as {service: count}: not from the run's writer.
    fn foreign_counts(&self) -> std::collections::BTreeMap<&'static str, u64> {
        let [state, telemetry, handpiece, constraint] = self.inner.foreign_counts();
        [("state", state), ("telemetry", telemetry), ("handpiece", handpiece), ("constraint", constraint)].into_iter().collect()
    }

    /// Waits up to `timeout_s` for the target's wake-up; True if it came. Ctrl-C still works,
    /// and the GIL is released while waiting (the live view's server thread runs then).
    fn wait(&self, py: Python<'_>, timeout_s: f64) -> PyResult<bool> {
        let ports = SameThread(&self.inner);
        wait_in_slices(timeout_s, WAIT_SLICE, |d| py.detach(|| ports.get().wait_wakeup(d)).map_err(errors::dpm), || py.check_signals())
    }

    /// The newest state (a STATE_COLUMNS row) if one arrived since the last call, else None.
    fn latest_state<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
        Ok(self.inner.latest_state().map_err(errors::dpm)?.map(|s| row(py, &s)))
    }

    /// Publishes a COMMAND_FIELDS vector.
    fn publish(&self, command: PyReadonlyArray1<f64>) -> PyResult<()> {
        self.inner.publish(&self::command(&command)?).map_err(errors::dpm)
    }

    /// Every telemetry tick received since the last call, one row per tick.
    fn drain<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        rows(py, &self.telemetry.drain(&self.inner).map_err(errors::dpm)?)
    }

    /// Telemetry blocks dropped because the host read too late (each is TELEMETRY_BLOCK ticks).
    #[getter]
    fn blocks_lost(&self) -> u64 {
        self.telemetry.blocks_lost
    }

    /// The newest handpiece sample if one arrived since the last call: (seq, time_s, flags,
    /// spindle_speed_rpm, spindle_current_a, frames_received).
    fn latest_handpiece(&self) -> PyResult<Option<HandpieceTuple>> {
        Ok(self.inner.latest_handpiece().map_err(errors::dpm)?.as_ref().map(handpiece_tuple))
    }

    /// Publishes what this cycle decided, for the readers (live view, recorder), with the
    /// answer to the last drawn constraint taken (`drawn_seq`, a DRAWN_RESULTS code).
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (zone, cmd_seq, state_tick, time_s, distance_m, compute_s, constraint_swaps, rearm, drawn_seq=0, drawn_result=0))]
    fn publish_cycle(
        &self,
        zone: u32,
        cmd_seq: u64,
        state_tick: u64,
        time_s: f64,
        distance_m: f64,
        compute_s: f64,
        constraint_swaps: u32,
        rearm: bool,
        drawn_seq: u64,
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
        self.inner.publish_cycle(&c).map_err(errors::dpm)
    }

    /// The oldest drawn constraint not yet taken: (seq, points as an (n, 2) array, m), or None.
    /// A sample of another layout version or with a bad count raises DpmError.
    fn take_constraint<'py>(&self, py: Python<'py>) -> PyResult<Option<(u64, Bound<'py, PyArray2<f64>>)>> {
        let Some(c) = self.inner.take_constraint().map_err(errors::dpm)? else {
            return Ok(None);
        };
        let points = c.points().map_err(errors::dpm)?;
        let n = points.len();
        Ok(Some((c.seq, PyArray1::from_vec(py, points.iter().flatten().copied().collect()).reshape([n, 2])?)))
    }
}

/// (zone, cmd_seq, state_tick, time_s, distance_m, compute_s, constraint_swaps, rearm, drawn_seq, drawn_result).
type CycleTuple = (u32, u64, u64, f64, f64, f64, u32, bool, u64, u32);

fn cycle_tuple(c: &HostCycle) -> CycleTuple {
    (c.zone, c.cmd_seq, c.state_tick, c.time_s, c.distance_m, c.compute_s, c.constraint_swaps, c.rearm != 0, c.drawn_seq, c.drawn_result)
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
    can_seq: u64,
}

#[pymethods]
impl HandpiecePort {
    #[new]
    #[pyo3(signature = (prefix, role="knee-handpiece"))]
    fn new(prefix: &str, role: &str) -> PyResult<Self> {
        Ok(HandpiecePort { inner: HandpiecePorts::open(prefix, role).map_err(errors::dpm)?, seq: 0, can_seq: 0 })
    }

    /// The handpiece publisher's id (hex), for the target's and the host's `handpiece` writer.
    #[getter]
    fn publisher_id(&self) -> String {
        format!("{:x}", self.inner.publisher_id())
    }

    /// Publishes one sample (HANDPIECE_FLAGS bits); returns its sequence number.
    fn publish(&mut self, time_s: f64, flags: u32, spindle_speed_rpm: f64, spindle_current_a: f64, frames_received: u64) -> PyResult<u64> {
        self.seq += 1;
        let h = HandpieceSample { spindle_speed_rpm, spindle_current_a, frames_received, ..HandpieceSample::new(self.seq, time_s, flags) };
        self.inner.publish(&h).map_err(errors::dpm)?;
        Ok(self.seq)
    }

    /// The newest state (a STATE_COLUMNS row) if one arrived since the last call, else None.
    fn latest_state<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
        Ok(self.inner.latest_state().map_err(errors::dpm)?.map(|s| row(py, &s)))
    }

    /// Publishes one frame seen on the bus (CAN_FRAME_FLAGS bits) on the `can` service for
    /// the readers' log; returns its sequence number.
    fn publish_can(&mut self, time_s: f64, arbitration_id: u32, flags: u32, data: &[u8]) -> PyResult<u64> {
        let f = CanFrame::new(self.can_seq + 1, time_s, arbitration_id, flags, data).map_err(errors::value)?;
        self.inner.publish_can(&f).map_err(errors::dpm)?;
        self.can_seq += 1;
        Ok(self.can_seq)
    }
}

type CanTuple<'py> = (u64, f64, u32, u32, Bound<'py, pyo3::types::PyBytes>);

/// A reader's ends of run `prefix` (live view, recorder, tools): the state, the telemetry,
/// the host's cycles and the handpiece; with `draws`, the right to send drawn constraints.
#[pyclass(unsendable, module = "knee_ctl._native")]
struct ReaderPort {
    inner: ReaderPorts,
    telemetry: TelemetryReader,
    seq: u64,
}

#[pymethods]
impl ReaderPort {
    #[new]
    #[pyo3(signature = (prefix, role="knee-reader", draws=false, drawings=false))]
    fn new(prefix: &str, role: &str, draws: bool, drawings: bool) -> PyResult<Self> {
        let mut inner = ReaderPorts::open(prefix, role, draws).map_err(errors::dpm)?;
        if drawings {
            inner.watch_drawings().map_err(errors::dpm)?;
        }
        Ok(ReaderPort { inner, telemetry: TelemetryReader::default(), seq: 0 })
    }

    /// Opened with `drawings`: the oldest drawing sent to the host not yet taken, as
    /// HostPort.take_constraint's (seq, (n, 2) points, m), or None.
    fn take_drawing<'py>(&self, py: Python<'py>) -> PyResult<Option<(u64, Bound<'py, PyArray2<f64>>)>> {
        let Some(c) = self.inner.take_drawing().map_err(errors::dpm)? else {
            return Ok(None);
        };
        let points = c.points().map_err(errors::dpm)?;
        let n = points.len();
        Ok(Some((c.seq, PyArray1::from_vec(py, points.iter().flatten().copied().collect()).reshape([n, 2])?)))
    }

    /// The constraint publisher's id (hex) when opened with `draws`, for the host's `constraint` writer.
    #[getter]
    fn publisher_id(&self) -> Option<String> {
        self.inner.constraint_publisher_id().map(|id| format!("{id:x}"))
    }

    /// As HostPort.wait: the target's wake-up, every host period.
    fn wait(&self, py: Python<'_>, timeout_s: f64) -> PyResult<bool> {
        let ports = SameThread(&self.inner);
        wait_in_slices(timeout_s, WAIT_SLICE, |d| py.detach(|| ports.get().wait_wakeup(d)).map_err(errors::dpm), || py.check_signals())
    }

    /// Every telemetry tick received since the last call, one row per tick.
    fn drain<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        rows(py, &self.telemetry.drain(&self.inner).map_err(errors::dpm)?)
    }

    /// Telemetry blocks dropped because this reader read too late.
    #[getter]
    fn blocks_lost(&self) -> u64 {
        self.telemetry.blocks_lost
    }

    /// The newest state (a STATE_COLUMNS row) if one arrived since the last call, else None.
    fn latest_state<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
        Ok(self.inner.latest_state().map_err(errors::dpm)?.map(|s| row(py, &s)))
    }

    /// The newest host cycle if one arrived since the last call: (zone, cmd_seq, state_tick,
    /// time_s, distance_m, compute_s, constraint_swaps, rearm, drawn_seq, drawn_result).
    fn latest_cycle(&self) -> PyResult<Option<CycleTuple>> {
        Ok(self.inner.latest_cycle().map_err(errors::dpm)?.as_ref().map(cycle_tuple))
    }

    /// The newest handpiece sample if one arrived since the last call (as HostPort's).
    fn latest_handpiece(&self) -> PyResult<Option<HandpieceTuple>> {
        Ok(self.inner.latest_handpiece().map_err(errors::dpm)?.as_ref().map(handpiece_tuple))
    }

    /// Every host cycle received since the last call, oldest first (tuples as latest_cycle's).
    fn drain_cycles(&self) -> PyResult<Vec<CycleTuple>> {
        let mut out = Vec::new();
        self.inner.drain_cycles(|c| out.push(cycle_tuple(c))).map_err(errors::dpm)?;
        Ok(out)
    }

    /// Every command sent since the last call, oldest first, one COMMAND_FIELDS row each (as
    /// sent: the target validates each before it applies one).
    fn drain_commands<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let mut data = Vec::new();
        let mut n = 0;
        self.inner
            .drain_commands(|c| {
                data.extend(c.to_vec());
                n += 1;
            })
            .map_err(errors::dpm)?;
        PyArray1::from_vec(py, data).reshape([n, COMMAND_FIELDS.len()])
    }

    /// Every CAN frame received since the last call, oldest first: (seq, time_s,
    /// arbitration_id, CAN_FRAME_FLAGS bits, data).
    fn drain_can<'py>(&self, py: Python<'py>) -> PyResult<Vec<CanTuple<'py>>> {
        let mut out = Vec::new();
        self.inner
            .drain_can(|f| {
                let n = (f.dlc as usize).min(8);
                out.push((f.seq, f.time_s, f.arbitration_id, f.flags, pyo3::types::PyBytes::new(py, &f.data[..n])));
            })
            .map_err(errors::dpm)?;
        Ok(out)
    }

    /// Every workpiece sample received since the last call, oldest first, as dicts: `seq`,
    /// `time_s`, `removed_m3`, `origin_m`, `voxel_m`, `dims`, `more` (blocks taken before
    /// `time_s` follow in the next samples), `blocks` ((n, 3) block indices) and `voxels`
    /// ((n, 8, 8, 8) uint8 codes, voxel (i, j, k) of block b at 8b + (i, j, k); past the grid 0).
    fn drain_workpiece<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let mut out = Vec::new();
        let mut failed = None;
        self.inner
            .drain_workpiece(|w| {
                if failed.is_some() {
                    return;
                }
                if let Err(e) = workpiece_sample(py, w).map(|d| out.push(d)) {
                    failed = Some(e);
                }
            })
            .map_err(errors::dpm)?;
        match failed {
            Some(e) => Err(e),
            None => Ok(out),
        }
    }

    /// Sends a drawn closed curve ((n, 2) array, m) to the host; returns its sequence number.
    fn publish_constraint(&mut self, points_m: numpy::PyReadonlyArray2<f64>) -> PyResult<u64> {
        let a = points_m.as_array();
        if a.ncols() != 2 {
            return Err(errors::value(format!("points_m: need an (n, 2) array, got {:?}", a.shape())));
        }
        let points: Vec<[f64; 2]> = a.rows().into_iter().map(|r| [r[0], r[1]]).collect();
        self.seq += 1;
        let c = DrawnConstraint::new(self.seq, &points).map_err(errors::value)?;
        self.inner.publish_constraint(&c).map_err(errors::dpm)?;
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
        Ok(CommandPort { inner: CommandWriter::open(prefix, role).map_err(errors::dpm)? })
    }

    /// The publisher's id (hex), for the target's `command` writer.
    #[getter]
    fn publisher_id(&self) -> String {
        format!("{:x}", self.inner.publisher_id())
    }

    /// Publishes a COMMAND_FIELDS vector.
    fn publish(&self, command: PyReadonlyArray1<f64>) -> PyResult<()> {
        self.inner.publish(&self::command(&command)?).map_err(errors::dpm)
    }
}

/// The simulated operator's hand on run `prefix` (host → target, the `hand` service, latest
/// value): the live view's mouse, or a script. The target checks every sample.
#[pyclass(unsendable, module = "knee_ctl._native")]
struct HandPort {
    inner: HandWriter,
    hands: HandNumbering,
}

#[pymethods]
impl HandPort {
    #[new]
    #[pyo3(signature = (prefix, role="knee-hand"))]
    fn new(prefix: &str, role: &str) -> PyResult<Self> {
        Ok(HandPort { inner: HandWriter::open(prefix, role).map_err(errors::dpm)?, hands: HandNumbering::default() })
    }

    /// The publisher's id (hex), for the target's `hand` writer.
    #[getter]
    fn publisher_id(&self) -> String {
        format!("{:x}", self.inner.publisher_id())
    }

    /// Publishes X_E2 (m, base frame) and whether the hand holds the handle.
    fn publish(&mut self, anchor_m: [f64; 3], on_handle: bool) -> PyResult<()> {
        self.inner.publish(&self.hands.next(anchor_m, on_handle)).map_err(errors::dpm)
    }
}

fn allowed(service: &str, text: &str) -> PyResult<Allowed> {
    Allowed::parse(text).map_err(|e| errors::value(format!("{service}: {e}")))
}

/// The target process: the fixed-rate loop over the DPM with the simulated rig.
#[pyclass(unsendable, module = "knee_ctl._native")]
struct Target {
    driver: Driver<BoxedRig>,
    ports: TargetPorts,
}

#[pymethods]
impl Target {
    /// Opens the DPM of run `prefix` (after cleaning what dead processes of it left), taking
    /// commands, hand and handpiece samples from one writer each: a publisher id (hex, from
    /// that process's ready line), "first" or "none" (every sample refused and counted).
    #[new]
    #[pyo3(signature = (world_json, prefix, command, hand="none", handpiece="none"))]
    fn new(world_json: &str, prefix: &str, command: &str, hand: &str, handpiece: &str) -> PyResult<Self> {
        let writers = TargetWriters { command: allowed("command", command)?, hand: allowed("hand", hand)?, handpiece: allowed("handpiece", handpiece)? };
        let (core, rig) = target_and_rig(world_json)?;
        dpm_files::cleanup_dead_nodes(prefix).map_err(errors::dpm)?;
        let driver = Driver::new(core, rig).map_err(errors::config)?;
        Ok(Target { driver, ports: TargetPorts::open(prefix, writers).map_err(errors::dpm)? })
    }

    /// Asks for real-time service (each refusal becomes a warning in the result), then runs
    /// until the host stops it, SIGINT/SIGTERM, or `max_ticks`. Returns a dict: `final_state`
    /// (a STATE_COLUMNS row), `timing` (µs distributions of lateness, period and compute),
    /// `overruns`, `hands_accepted` and `hands_rejected` (the simulated operator's hand
    /// samples over the `hand` service), `realtime` (what was granted, with warnings) and
    /// `stop_signal` (SIGINT or SIGTERM when a signal stopped the loop, else None).
    #[pyo3(signature = (spin_us=50.0, max_ticks=None, fifo_priority=None, cpu=None, lock_memory=false))]
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        spin_us: f64,
        max_ticks: Option<u64>,
        fifo_priority: Option<i32>,
        cpu: Option<usize>,
        lock_memory: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        realtime::install_stop_signals();
        let opts = RealtimeOptions { spin_ns: (spin_us * 1e3) as i64, max_ticks, setup: RealtimeSetup { fifo_priority, cpu, lock_memory } };
        let report = realtime::run(&mut self.driver, &self.ports, &opts).map_err(errors::dpm)?;
        let d = from_json(py, &report.to_json())?;
        d.set_item("final_state", row(py, &report.final_state))?;
        d.set_item("stop_signal", realtime::stop_signal())?;
        Ok(d)
    }

    /// The simulated workpiece (None without one), as a dict: `materials` (an (nx, ny, nz)
    /// uint8 array of material codes, 0 empty), `origin_m`, `voxel_m`, `removed_m3`, and the
    /// cutting force's `peak_force_n`, `mean_force_n` (over the time spent cutting) and
    /// `cutting_time_s`. For scoring the cut before or after `run`, never during it.
    fn workpiece<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        workpiece_dict(py, self.driver.rig())
    }
}

/// The receiving end of the DPM latency benchmark: the target's command subscriber, polled
/// in a spin, records now − `state_tick` (the sender puts CLOCK_MONOTONIC ns there) for `n`
/// commands or until `timeout_s`. Returns the latencies in ns.
#[pyfunction]
fn bench_dpm_receive<'py>(py: Python<'py>, prefix: &str, n: usize, timeout_s: f64) -> PyResult<Bound<'py, PyArray1<f64>>> {
    Ok(PyArray1::from_vec(py, bench::dpm_receive(prefix, n, timeout_s).map_err(errors::dpm)?))
}

/// What cutting costs the simulated rig's tick (`knee-ctl bench cut`): `ticks` ticks of the 5 mm
/// end mill milling a foam block `depth_m` deep at `voxel_m` on a raster at `speed_m_per_s`,
/// against the same rig without a workpiece, stepped in turn. Returns each rig's tick times
/// (µs, in tick order), the grid's bytes and the volume removed (m³).
#[pyfunction]
fn bench_cutting_tick(voxel_m: f64, depth_m: f64, speed_m_per_s: f64, ticks: usize) -> PyResult<(Vec<f64>, Vec<f64>, usize, f64)> {
    let r = firmware_sim::bench_cutting::race(voxel_m, depth_m, speed_m_per_s, ticks).map_err(errors::config)?;
    Ok((r.bare_us, r.cutting_us, r.grid_bytes, r.removed_m3))
}

/// The jitter benchmark at the rate of `world_json`'s target: `blocks` pairs of blocks of
/// `block_ticks` ticks, the floor loop then the target's loop (the shipped driver, a
/// synthetic host re-offering `command` every host period), in this thread with the given
/// real-time setup (released afterwards). Returns µs distributions for both loops, their
/// missed deadlines, the compute of each part of a tick (`plant` and `core` among `parts`)
/// and what the OS granted.
#[pyfunction]
#[pyo3(signature = (world_json, prefix, command, blocks, block_ticks, spin_us, fifo_priority=None, cpu=None, lock_memory=false))]
#[allow(clippy::too_many_arguments)]
fn bench_jitter<'py>(
    py: Python<'py>,
    world_json: &str,
    prefix: &str,
    command: PyReadonlyArray1<f64>,
    blocks: u32,
    block_ticks: u64,
    spin_us: f64,
    fifo_priority: Option<i32>,
    cpu: Option<usize>,
    lock_memory: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let (core, rig) = target_and_rig(world_json)?;
    let cmd = self::command(&command)?;
    // The synthetic host is in this process: no writer on the DPM is taken.
    let nobody = TargetWriters { command: Allowed::Nobody, hand: Allowed::Nobody, handpiece: Allowed::Nobody };
    let ports = TargetPorts::open(prefix, nobody).map_err(errors::dpm)?;
    let opts = JitterOptions { blocks, block_ticks, spin_ns: (spin_us * 1e3) as i64, setup: RealtimeSetup { fifo_priority, cpu, lock_memory } };
    let mut driver = Driver::new(core, rig).map_err(errors::config)?;
    let report = bench::jitter(&mut driver, &ports, cmd, &opts).map_err(errors::dpm)?;
    from_json(py, &report.to_json())
}

fn flags<'py>(py: Python<'py>, named: &[(&str, u32)]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in named {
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
    m.add("COMMAND_FLAGS", flags(py, &command_flags::NAMED)?)?;
    m.add("STATE_FLAGS", flags(py, &state_flags::NAMED)?)?;
    m.add("LIMITS", from_json(py, &limits::table())?)?;
    m.add("HANDPIECE_FLAGS", flags(py, &handpiece_flags::NAMED)?)?;
    m.add("DRAWN_RESULTS", flags(py, &drawn_result::NAMED)?)?;
    m.add("DRAWN_MAX_POINTS", DRAWN_MAX_POINTS)?;
    m.add("WORKPIECE_MAX_BLOCKS", layout::WORKPIECE_MAX_BLOCKS)?;
    m.add("CAN_FRAME_FLAGS", flags(py, &can_frame_flags::NAMED)?)?;
    m.add("CUTTING_LIMITS", from_json(py, &firmware_sim::workpiece::limits_json())?)?;
    m.add("ConfigError", py.get_type::<errors::ConfigError>())?;
    m.add("DpmError", py.get_type::<errors::DpmError>())?;
    m.add_function(wrap_pyfunction!(json_rows, m)?)?;
    m.add_function(wrap_pyfunction!(default_rig_toml, m)?)?;
    m.add_function(wrap_pyfunction!(parse_rig, m)?)?;
    m.add_function(wrap_pyfunction!(rig_drivers, m)?)?;
    m.add_function(wrap_pyfunction!(parse_one_dof_rig, m)?)?;
    m.add_function(wrap_pyfunction!(one_dof_rig_toml, m)?)?;
    m.add_function(wrap_pyfunction!(check_target_config, m)?)?;
    m.add_function(wrap_pyfunction!(check_cutting, m)?)?;
    m.add_function(wrap_pyfunction!(workpiece_grid, m)?)?;
    m.add_function(wrap_pyfunction!(workpiece_initial, m)?)?;
    m.add_function(wrap_pyfunction!(run_files, m)?)?;
    m.add_function(wrap_pyfunction!(dpm_layout, m)?)?;
    m.add_function(wrap_pyfunction!(bench_jitter, m)?)?;
    m.add_function(wrap_pyfunction!(bench_cutting_tick, m)?)?;
    m.add_function(wrap_pyfunction!(stability_map, m)?)?;
    m.add_function(wrap_pyfunction!(coupled_spectral_radii, m)?)?;
    m.add_function(wrap_pyfunction!(wall_stability_map, m)?)?;
    m.add_function(wrap_pyfunction!(wall_spectral_radius, m)?)?;
    m.add_function(wrap_pyfunction!(wall_max_stable_stiffness, m)?)?;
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
