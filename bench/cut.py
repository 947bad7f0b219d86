"""``knee-ctl bench cut``: the cost of measuring a cut against its plan at the end of a run
(knee_ctl.run_folder.cut), on an 80 × 80 × 60 mm foam block at 0.2 mm (48 MB of voxels), and of
writing and reading the run folder's workpiece.npz. The cuts are made voxel by voxel from
the plan's exact geometry (the measure's own tests check its figures; here only its time):

- ``groove``: the cut_groove scenario's 40 mm straight trajectory with the 5 mm end mill, 2 mm
  deep;
- ``pocket``: a 20 mm column 10 mm deep (a solid), cut 0.3 mm past its plan;
- ``circle``: the same pocket under the thesis's circle of Fig. 7.12 (a closed volume, whose
  exact distance costs the most per point of the shipped constraints).

And in the same run, what cutting costs while it happens:

- ``tick``: the simulated rig's tick (its read and write: ten plant sub-steps, the
  workpiece's removal and reading) with the 5 mm end mill milling foam 2 mm deep on a raster at
  12 mm/s, against the same rig without a workpiece stepped in turn (``_native.bench_cutting_tick``),
  at 0.2 and 0.1 mm voxels: p50 and p99, and what cutting adds to each (the goal: 20 µs or less
  added to the p99, a thirtieth of Ts2 at 1.6 kHz);
- ``grid``: the memory of the 80 × 80 × 60 mm grid at 0.2 mm, as the rig would allocate it
  (``_native.workpiece_grid``: a byte per voxel and a change bit per 8³ block);
- ``lockstep``: the real-time factor of the lockstep on ``cut_groove.toml`` with its workpiece
  and the same scenario with eq. 6.18's resistance at 0 (no workpiece), bare and recorded (as
  ``knee-ctl sim`` steps it, with workpiece.npz and cutting.npz written).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

import knee_ctl
from knee_ctl import _native
from knee_ctl.config.resolved import Eq618CuttingConfig, MaterialCuttingConfig, Resolved
from knee_ctl.constraint.spec import build_from_spec
from knee_ctl.run_folder.cut import Compensation, Grid, lattice_for, measure_cut
from knee_ctl.run_folder.workpiece import read_workpiece, write_workpiece

X0, Y0 = 0.13, 0.157
END_MILL = Compensation("end-mill", 2.5e-3, 13e-3)
#: The cutting tick's race: the feed and the depth of cut.
FEED_M_PER_S, DEPTH_M = 0.012, 0.002
#: The added p99 the tick may take (at 1.6 kHz, Ts2 = 625 µs).
TICK_GOAL_US = 20.0
GROOVE = Path(knee_ctl.__file__).parent / "scenarios" / "cut_groove.toml"


def _block(size_mm: tuple[float, float, float], h: float) -> Grid:
    """A foam block centred on the cutter's start in x and y, its top at z = 2 mm."""
    n = tuple(round(s * 1e-3 / h) for s in size_mm)
    origin = np.array([X0 - size_mm[0] * 0.5e-3, Y0 - size_mm[1] * 0.5e-3, 2e-3 - size_mm[2] * 1e-3])
    return Grid(np.ones(n, dtype=np.uint8), origin, h)


def _coords(g: Grid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x, y, z = (g.origin_m[a] + (np.arange(n) + 0.5) * g.voxel_m for a, n in enumerate(g.materials.shape))
    return x[:, None, None], y[None, :, None], z[None, None, :]


def _groove(g: Grid) -> tuple[Any, dict[str, Any], Grid]:
    spec = {
        "type": "trajectory",
        "shape": "trajectory",
        "centre_m": [X0, Y0],
        "path_m": [[0.0, 0.0, 0.0], [0.04, 0.0, 0.0]],
        "width_m": 0.4e-3,
        "length_limit_m": 0.04,
        "smooth": False,
        "zone2_width_m": 0.15e-3,
        "delta_r_m": 1e-4,
        "frame": {"origin_m": [X0, Y0, 0.0], "rotation_deg": [0.0, 0.0, 0.0]},
    }
    x, y, z = _coords(g)
    along = np.clip(x - X0, 0.0, 0.04)
    cut = (np.hypot(x - X0 - along, y - Y0) <= 2.5e-3) & (z >= 0.0)
    m = g.materials.copy()
    m[np.broadcast_to(cut, m.shape)] = 0
    return build_from_spec(spec), spec, Grid(m, g.origin_m, g.voxel_m)


def _pocket(g: Grid, kind: str) -> tuple[Any, dict[str, Any], Grid]:
    if kind == "circle":
        from knee_ctl.config.scenario import build_constraint, load

        resolved = load(None)
        spec = dict(resolved.constraint)
        con = build_constraint(resolved)
        floor = spec["z_range_m"][0]
    else:
        floor = -8e-3
        spec = {
            "type": "solid",
            "op": "union",
            "parts": [{"kind": "column", "offset_m": [0.0, 0.0, 0.0], "radius_m": 0.02, "z_range_m": [floor, 0.025]}],
            "zone2_width_m": 0.01,
            "frame": {"origin_m": [X0, Y0, 0.0], "rotation_deg": [0.0, 0.0, 0.0]},
        }
        con = build_from_spec(spec)
    x, y, z = _coords(g)
    # The plan for the end mill: the column grown by its radius, its floor the column's; 0.3 mm past both.
    depth = max(floor, -8e-3)
    cut = (np.hypot(x - X0, y - Y0) <= 0.02 + 2.5e-3 + 0.3e-3) & (z >= depth - 0.3e-3)
    m = g.materials.copy()
    m[np.broadcast_to(cut, m.shape)] = 0
    return con, spec, Grid(m, g.origin_m, g.voxel_m)


def _tick(voxel_m: float, ticks: int) -> dict[str, Any]:
    """The cutting tick against the bare one, in one race."""
    bare, cutting, grid_bytes, removed_m3 = _native.bench_cutting_tick(voxel_m, DEPTH_M, FEED_M_PER_S, ticks)
    b50, b99, c50, c99 = (float(np.percentile(x, q)) for x in (bare, cutting) for q in (50, 99))
    return {
        "ticks": ticks,
        "bare_p50_us": round(b50, 2),
        "bare_p99_us": round(b99, 2),
        "p50_us": round(c50, 2),
        "p99_us": round(c99, 2),
        "added_p50_us": round(c50 - b50, 2),
        "added_p99_us": round(c99 - b99, 2),
        "max_us": round(float(np.max(cutting)), 1),
        "grid_mb": round(grid_bytes / 1e6, 1),
        "removed_mm3": round(removed_m3 * 1e9, 1),
    }


def _lockstep_wall(resolved: Resolved, seconds: float, recorded: bool) -> float:
    """Wall seconds of `seconds` of the lockstep, bare or as ``knee-ctl sim`` steps it
    (recorded, and with a workpiece its tables written: what its real_time_factor times)."""
    from knee_ctl.processes.lockstep import simulate
    from knee_ctl.recording.mcap_writer import Recording

    material = isinstance(resolved.cutting, MaterialCuttingConfig)
    with tempfile.TemporaryDirectory() as tmp:
        rec = Recording(Path(tmp) / "run.mcap", resolved, "sim") if recorded else None
        if rec is not None:
            rec.anchor(0, 0)
        try:
            t0 = time.perf_counter()
            simulate(resolved, seconds, recording=rec, cut_dir=Path(tmp) if material else None)
            wall = time.perf_counter() - t0
        finally:
            if rec is not None:
                rec.close()
    return wall


def lockstep(seconds: float) -> dict[str, Any]:
    """The groove's lockstep with its workpiece and without one, bare and recorded."""
    from knee_ctl.config.scenario import load
    from knee_ctl.processes.lockstep import simulate

    cutting = load(GROOVE)
    without = msgspec.structs.replace(cutting, cutting=Eq618CuttingConfig(b_n_s_per_m=0.0))
    simulate(cutting, 0.2)  # warm-up: imports and first calls
    out: dict[str, Any] = {"scenario": GROOVE.name, "simulated_s": seconds}
    for recorded in (False, True):
        walls = {name: _lockstep_wall(r, seconds, recorded) for name, r in (("cutting", cutting), ("without_cutting", without))}
        tag = "_recorded" if recorded else ""
        for name, wall in walls.items():
            out[f"rtf_{name}{tag}"] = round(seconds / wall, 2)
        out[f"cutting_cost{tag}"] = round(walls["cutting"] / walls["without_cutting"], 3)
    return out


def grid_memory() -> dict[str, Any]:
    """The 80 × 80 × 60 mm grid at 0.2 mm as the rig would allocate it (computed, not made)."""
    spec = {"model": "material", "voxel_m": 0.2e-3, "workpiece": {"shape": "block", "size_m": [0.08, 0.08, 0.06], "position_m": [X0, Y0, 0.0]}}
    g = _native.workpiece_grid(json.dumps(spec))
    return {"size_mm": [80.0, 80.0, 60.0], "voxel_mm": 0.2, "dims": g["dims"], "mb": round(float(g["bytes"]) / 1e6, 1), "budget_mb": round(float(g["budget_bytes"]) / 1e6, 1)}  # type: ignore[arg-type]


def run(out: Path, quick: bool = False) -> dict[str, Any]:
    h = 0.2e-3
    size = (40.0, 40.0, 30.0) if quick else (80.0, 80.0, 60.0)
    g = _block(size, h)
    result: dict[str, Any] = {"grid": {"size_mm": list(size), "voxel_mm": h * 1e3, "voxels": int(g.materials.size), "mb": round(g.materials.nbytes / 1e6, 1)}, "cases": {}}
    cases = ("groove", "pocket") if quick else ("groove", "pocket", "circle")
    for name in cases:
        con, spec, final = _groove(g) if name == "groove" else _pocket(g, name)
        t0 = time.perf_counter()
        cut = measure_cut(g, final, con, END_MILL, lattice_for(spec))
        seconds = time.perf_counter() - t0
        result["cases"][name] = {
            "seconds": round(seconds, 3),
            "distance_evaluations": cut["measure"]["distance_evaluations"],
            "lattice_mm": cut["measure"]["lattice_mm"],
            "removed_mm3": cut["removed_mm3"],
            "overcut_max_mm": cut["overcut_max_mm"],
            "coverage": cut["coverage"],
        }
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "workpiece.npz"
        stats = {"origin_m": g.origin_m.tolist(), "voxel_m": h, "peak_force_n": 0.0, "mean_force_n": 0.0, "cutting_time_s": 0.0, "removed_m3": 0.0}
        _, _, final = _groove(g)
        t0 = time.perf_counter()
        write_workpiece(path, {**stats, "materials": g.materials}, {**stats, "materials": final.materials})
        write_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        read_workpiece(path)
        result["workpiece_npz"] = {"write_s": round(write_s, 3), "read_s": round(time.perf_counter() - t0, 3), "mb": round(path.stat().st_size / 1e6, 3)}
    del g, final
    # 19 s of cutting (4,000 ticks quick) at each voxel size.
    ticks = 4_000 if quick else 30_666
    result["tick"] = {
        "feed_mm_s": FEED_M_PER_S * 1e3,
        "depth_mm": DEPTH_M * 1e3,
        "cutter_mm": 5.0,
        "goal_added_p99_us": TICK_GOAL_US,
        "voxels": {f"{h * 1e3:.1f}": _tick(h, ticks) for h in (0.2e-3, 0.1e-3)},
    }
    result["grid_memory"] = grid_memory()
    result["lockstep"] = lockstep(2.0 if quick else 9.0)
    return result
