//! What cutting costs the simulated rig's tick, the one race `knee-ctl bench cut` (through the
//! binding) and `tests/bench_cutting.rs` both run: the 5 mm end mill milling a foam block on a
//! raster (28 mm lines 3 mm apart, a step-over under its diameter), the hand's spring anchor
//! dragged along it at a given feed, against the same rig without a workpiece, the two stepped
//! in turn in one run so that they share the machine's load. Timings are returned, never judged.

use crate::{CuttingConfig, HandConfig, RigParams, SimRig};
use knee_hal::{HandAnchor, Rig, RigOutputs};
use std::time::Instant;

/// The race's tick, s.
pub const TS2_S: f64 = 625e-6;
/// The cutter's start in the base frame (x, y), m.
pub const START: [f64; 2] = [0.13, 0.157];

/// The raster's point `s` metres along it from the cutter's start: to its corner, then the lines.
pub fn raster(s: f64) -> [f64; 2] {
    let corner = [0.116, 0.148];
    let lead = ((corner[0] - START[0]).powi(2) + (corner[1] - START[1]).powi(2)).sqrt();
    if s < lead {
        let f = s / lead;
        return [START[0] + f * (corner[0] - START[0]), START[1] + f * (corner[1] - START[1])];
    }
    let (line, over) = (0.028, 0.003);
    let s = s - lead;
    let n = (s / (line + over)).floor();
    let r = s - n * (line + over);
    let y = corner[1] + n * over + (r - line).max(0.0);
    let along = r.min(line);
    let x = if n as i64 % 2 == 0 { corner[0] + along } else { corner[0] + line - along };
    [x, y]
}

/// The foam block the raster mills: 40 × 40 × 20 mm, its top `depth_m` above the cutter's
/// point, its voxels `voxel_m`, checked.
pub fn block(voxel_m: f64, depth_m: f64) -> Result<CuttingConfig, String> {
    let json = format!(
        r#"{{"model": "material", "voxel_m": {voxel_m}, "workpiece": {{"shape": "block", "size_m": [0.04, 0.04, 0.02], "position_m": [{}, {}, {depth_m}]}}}}"#,
        START[0], START[1]
    );
    let cutting: CuttingConfig = serde_json::from_str(&json).map_err(|e| format!("cutting: {e}"))?;
    cutting.validate()?;
    Ok(cutting)
}

/// The rig the race steps: the shipped parameters, the hand a stiff spring to its anchor.
pub fn rig(cutting: CuttingConfig) -> SimRig {
    let hand = HandConfig::Spring { stiffness_n_per_m: 4000.0, damping_n_s_per_m: 20.0, force_limit_n: 60.0 };
    SimRig::new(RigParams::default(), hand, cutting, 1, TS2_S)
}

/// The race's outcome: each rig's tick times (µs, in tick order), the grid's bytes and the
/// volume the cutter removed (m³).
pub struct Race {
    pub bare_us: Vec<f64>,
    pub cutting_us: Vec<f64>,
    pub grid_bytes: usize,
    pub removed_m3: f64,
}

/// `ticks` ticks of Ts2 of both rigs (the block's as [`block`] makes it), the anchor's feed
/// `speed_m_per_s`, the spindle running.
pub fn race(voxel_m: f64, depth_m: f64, speed_m_per_s: f64, ticks: usize) -> Result<Race, String> {
    let mut rigs = [rig(CuttingConfig::eq618(0.0)), rig(block(voxel_m, depth_m)?)];
    let mut times = [Vec::with_capacity(ticks), Vec::with_capacity(ticks)];
    for k in 0..ticks {
        let t = k as f64 * TS2_S;
        let [x, y] = raster(t * speed_m_per_s);
        for (r, times) in rigs.iter_mut().zip(&mut times) {
            let z = r.truth().x_m[2];
            r.set_operator_hand(&HandAnchor { x_m: [x, y, z], on_handle: true });
            let start = Instant::now();
            r.read(t).map_err(|e| format!("{e:?}"))?;
            r.write(t, &RigOutputs { dac_codes: [0; 3], brake_on: false, cutter_on: true }).map_err(|e| format!("{e:?}"))?;
            times.push(start.elapsed().as_secs_f64() * 1e6);
        }
    }
    let w = rigs[1].workpiece().ok_or("the rig built no workpiece")?;
    let (grid_bytes, removed_m3) = (w.grid().spec().bytes() as usize, w.removed_total_m3());
    let [bare_us, cutting_us] = times;
    Ok(Race { bare_us, cutting_us, grid_bytes, removed_m3 })
}
