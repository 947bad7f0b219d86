"""The run folder's workpiece (``workpiece.npz``) and the summary's ``cut`` object.

The simulated rig's workpiece is part of the simulated world: nothing reads it for control.
At the end of a run with the material model, the process that owns the rig (the lockstep's, or
the target process after its loop has ended) writes the grid as it was at the start and as
the run left it; the summary measures the cut from them (:mod:`knee_ctl.run_folder.cut`).

``workpiece.npz`` (compressed): ``initial`` and ``final``, the (nx, ny, nz) uint8 material
codes (0 empty, 1 foam, 2 cortical, 3 cancellous bone; voxel (i, j, k) is the cube from
``origin_m`` + (i, j, k) ``voxel_m``); ``origin_m`` (3,), ``voxel_m``, ``shape`` (3,); and the
cutting force over the run: ``peak_force_n``, ``mean_force_n`` (over the time spent cutting),
``cutting_time_s``, with ``removed_m3`` as the rig counted it.

``cutting.npz`` (the lockstep's): ``columns`` and ``data``, the simulation's truth at every host
period's state: the cutting force on the cutter (N, base frame, its ripple sampled at that
instant) and its magnitude, the removal rate (m³/s) and the volume removed so far (m³). The
real-time run has none: its truth never leaves the target process during the loop.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from knee_ctl.config.resolved import MaterialCuttingConfig, Resolved
from knee_ctl.constraint import Constraint
from knee_ctl.run_folder.cut import Compensation, Grid, lattice_for, measure_cut

FILE_NAME = "workpiece.npz"
#: The lockstep's cutting table: the simulation's truth at every host period's state.
CUTTING_TABLE = "cutting.npz"
CUTTING_COLUMNS = ("time_s", "cutting_force_n0", "cutting_force_n1", "cutting_force_n2", "cutting_force_n", "removal_rate_m3_per_s", "removed_m3")
#: How long the host waits, after the target's final state, for the target to write the file.
WAIT_S = 60.0
_STATS = ("peak_force_n", "mean_force_n", "cutting_time_s", "removed_m3")


def write_workpiece(path: Path, initial: dict[str, Any], final: dict[str, Any]) -> Path:
    """`initial` and `final` (the binding's workpiece dicts) to `path`, atomically: the file
    appears only once it is whole."""
    from knee_ctl.run_folder.write import write_atomically

    a, b = np.asarray(initial["materials"], dtype=np.uint8), np.asarray(final["materials"], dtype=np.uint8)
    if a.shape != b.shape:
        raise ValueError(f"the workpiece's grid changed shape during the run: {a.shape} then {b.shape}")

    arrays: dict[str, Any] = {
        "initial": a,
        "final": b,
        "origin_m": np.asarray(final["origin_m"], dtype=float),
        "voxel_m": np.float64(final["voxel_m"]),
        "shape": np.array(b.shape, dtype=np.int64),
        **{k: np.float64(final[k]) for k in _STATS},
    }

    def write(tmp: Path) -> None:
        with tmp.open("wb") as f:
            np.savez_compressed(f, **arrays)

    return write_atomically(path, write)


def cut_row(row: tuple[float, float, float, float, float, float] | None) -> tuple[float, ...]:
    """One row of the cutting table (CUTTING_COLUMNS) from the binding's ``cutting_row()``
    (time, force x y z, removal rate, removed): the force's magnitude added."""
    if row is None:
        raise ValueError("the rig has no truth: a cutting table needs a simulated rig")
    t, fx, fy, fz, rate, removed = row
    return (t, fx, fy, fz, math.sqrt(fx * fx + fy * fy + fz * fz), rate, removed)


def write_cutting(path: Path, rows: list[tuple[float, ...]]) -> Path:
    """The cutting table: ``columns`` (CUTTING_COLUMNS) and ``data``, one row per host period
    (SI units: N, m³/s, m³)."""
    from knee_ctl.run_folder.write import write_atomically

    data = np.array(rows, dtype=float).reshape(-1, len(CUTTING_COLUMNS))

    def write(tmp: Path) -> None:
        with tmp.open("wb") as f:
            np.savez_compressed(f, columns=np.array(CUTTING_COLUMNS), data=data)

    return write_atomically(path, write)


def read_workpiece(path: Path) -> tuple[Grid, Grid, dict[str, float]]:
    """The grids at the start and the end of the run, and the cutting force's figures."""
    with np.load(path) as d:
        origin, voxel = d["origin_m"], float(d["voxel_m"])
        initial, final = Grid(d["initial"], origin, voxel), Grid(d["final"], origin, voxel)
        stats = {k: float(d[k]) for k in _STATS}
        shape = tuple(int(x) for x in d["shape"])
    if shape != initial.materials.shape or shape != final.materials.shape:
        raise ValueError(f"{path}: its shape {shape} does not match its voxels")
    return initial, final, stats


def wait_for(path: Path, timeout_s: float = WAIT_S) -> bool:
    """Waits for the target process to write `path` (it does after its loop has ended)."""
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def plan_measure(resolved: Resolved, constraint: Constraint) -> tuple[Constraint, Compensation, float]:
    """What the cut is measured against: with plan = "centre", the constraint the centre obeyed,
    `constraint`, and the cutter's compensation; with "surface", the stated surface itself
    (the centre obeyed its offset) and none. With the lattice's spacing for it."""
    cutting = resolved.cutting
    assert isinstance(cutting, MaterialCuttingConfig)
    plan = resolved.plan
    if plan is not None and plan.stated == "surface" and plan.constraint is not None:
        from knee_ctl.constraint.spec import build_from_spec

        return build_from_spec(plan.constraint), Compensation("none"), lattice_for(plan.constraint)
    return constraint, Compensation.for_cutter(cutting.cutter), lattice_for(resolved.constraint)


def cut_summary(resolved: Resolved, constraint: Constraint, path: Path, note: str | None = None, faces_out: dict[str, Any] | None = None) -> dict[str, Any]:
    """The summary's ``cut`` object from the run folder's workpiece.npz: the cut against the
    plan (with plan = "centre", the constraint the centre obeyed, `constraint`, grown by the
    cutter; with "surface", the stated surface) and the cutting force over the run. With
    `faces_out`, the cut surface's faces and their distance past the plan go into it
    (``measure_cut``'s), and the final grid under ``final``."""
    cutting = resolved.cutting
    assert isinstance(cutting, MaterialCuttingConfig)
    initial, final, stats = read_workpiece(path)
    t0 = time.perf_counter()
    plan = resolved.plan
    cut = measure_cut(initial, final, *plan_measure(resolved, constraint), faces_out=faces_out)
    if faces_out is not None:
        faces_out["final"] = final
    cut["measure"]["plan"] = "surface" if plan is not None and plan.stated == "surface" else "centre"
    cut["measure"]["seconds"] = round(time.perf_counter() - t0, 3)
    out = {
        **{k: v for k, v in cut.items() if k != "measure"},
        "peak_cutting_force_n": round(stats["peak_force_n"], 4),
        "mean_cutting_force_n": round(stats["mean_force_n"], 4),
        "cutting_time_s": round(stats["cutting_time_s"], 4),
        "file": FILE_NAME,
        "measure": cut["measure"],
    }
    if note:
        out["note"] = note
    return out


def settle_cut(cut: dict[str, Any] | None, final_line: dict[str, Any], resolved: Resolved) -> dict[str, Any] | None:
    """The real-time run's ``cut`` once the target's final line is in: the host's measure if it
    made one; else the cut measured from the workpiece.npz the target says it wrote (it may
    have come after the host stopped waiting); else why there is none, in the target's words
    (``workpiece_error``) rather than the host's timeout."""
    if cut is not None and "error" not in cut:
        return cut
    if final_line.get("workpiece_error"):
        return {"error": f"the target could not write {FILE_NAME}: {final_line['workpiece_error']}"}
    path = final_line.get("workpiece")
    if isinstance(path, str) and Path(path).is_file():
        from knee_ctl.config.scenario import build_constraint

        try:
            return cut_summary(resolved, build_constraint(resolved), Path(path))
        except (OSError, ValueError, KeyError) as e:
            return {"error": f"{FILE_NAME}: {type(e).__name__}: {e}"}
    return cut
