"""The run folder: the summary and the XY plot; the telemetry's and host cycles' tables.

Layout of DIR:
- ``summary.json``: the figures of the run (see ``summarize``);
- ``telemetry.npz``: every tick's state; ``columns`` names the columns of ``data`` (the
  target's ``STATE_COLUMNS``, units as in the DPM table of docs/dpm.md);
- ``host_cycles.npz``: one row per host cycle, columns named in ``columns``;
  in a recorded run both are derived from ``run.mcap`` (``knee_ctl.run_folder.derived``);
- ``scenario.json``: the resolved scenario (SI units) that produced the run;
- ``xy.png``: the cutter's trace over the zones.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from knee_ctl.arm.kinematics import Arm
from knee_ctl.config.resolved import Resolved
from knee_ctl.constraint import Constraint
from knee_ctl.wire.messages import COL, LAYOUT_VERSION, SAFE_CAUSES, STATE, STATE_COLUMNS

PARTIAL = "telemetry.partial"
#: What the end of a run is doing, for the progress display (``knee-ctl run`` and ``sim``).
#: The host's line before its STOP: the target's end is the host's asking from then on.
STAGE_STOP = "stopping the target"
#: The host's line once the target's final state is in: the launcher derives the tables then.
STAGE_CUT = "measuring the cut"
STAGE_MEASURE = "measuring every tick against the constraint"
STAGE_WRITE = "writing summary.json and xy.png"
STAGE_DERIVE = "deriving telemetry.npz, host_cycles.npz and can.asc from run.mcap"
TELEMETRY_TABLE = "telemetry.npz"
HOST_TABLE = "host_cycles.npz"


def write_atomically(path: Path, write: Callable[[Path], object]) -> Path:
    """Writes `path` through `write` on a temporary beside it: the file appears only once it
    is complete (a reader never sees half of it, a failed write leaves nothing behind)."""
    tmp = path.with_name(path.name + ".partial")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def load_telemetry(run_dir: Path) -> tuple[list[str], np.ndarray]:
    """A run's telemetry: the final telemetry.npz, else its recording (a killed run's run.mcap,
    up to its last whole chunk), else what telemetry.partial holds of a killed run from before
    the recorder (whole rows only)."""
    npz = run_dir / TELEMETRY_TABLE
    if npz.exists():
        with np.load(npz) as d:
            return [str(c) for c in d["columns"]], d["data"]
    if (run_dir / "run.mcap").is_file():
        from knee_ctl.recording import channels
        from knee_ctl.recording.mcap_reader import read_recording, telemetry_table

        rec = read_recording(run_dir / "run.mcap", topics={channels.STATE_TOPIC})
        return list(STATE_COLUMNS), telemetry_table(rec.messages(channels.STATE_TOPIC))
    raw = (run_dir / PARTIAL).read_bytes()
    header, _, body = raw.partition(b"\n")
    columns = json.loads(header)["columns"]
    width = len(columns) * 8
    rows = np.frombuffer(body[: len(body) // width * width], dtype="<f8").reshape(-1, len(columns))
    return columns, rows


HOST_COLUMNS = ["state_tick", "state_time_s", "seq", "compute_s", "zone", "distance_m", "rearm"]


class HostLog:
    """Host cycles, appended without allocation beyond a list of tuples."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, ...]] = []

    def add(self, state_tick: int, state_time_s: float, seq: int, compute_s: float, zone: int, distance_m: float, rearm: bool) -> None:
        self.rows.append((state_tick, state_time_s, seq, compute_s, zone, distance_m, float(rearm)))

    def array(self) -> np.ndarray:
        return np.array(self.rows, dtype=float).reshape(-1, len(HOST_COLUMNS))


def _percentiles_us(x: np.ndarray) -> dict[str, float]:
    if len(x) == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    p = np.percentile(x, [50, 99]) * 1e6
    return {"p50": round(float(p[0]), 2), "p99": round(float(p[1]), 2), "max": round(float(np.max(x) * 1e6), 2)}


def safe_state_entries(tel: np.ndarray) -> list[dict[str, Any]]:
    """Each entry into the safe state after start-up, with its cause, from the full-rate log."""
    if len(tel) == 0:
        return []
    entries = tel[:, COL["safe_entries"]]
    rises = np.nonzero(np.diff(entries) > 0)[0] + 1
    return [
        {
            "tick": int(tel[i, COL["tick"]]),
            "time_s": round(float(tel[i, COL["time_s"]]), 6),
            "cause": SAFE_CAUSES[int(tel[i, COL["safe_cause"]])],
        }
        for i in rises
    ]


#: "Along the boundary": servo on and within this distance inside the zone II/III boundary, or past it, m.
BOUNDARY_BAND_M = 1e-3
#: The step of the finite difference that gives the boundary's normal from the penetration, m.
_NORMAL_STEP_M = 1e-5


def _normals(constraint: Constraint, xyz: np.ndarray) -> np.ndarray:
    """The boundary's outward unit normal at (n, 3) points: the gradient of the signed
    distance past it, by central differences."""
    steps = np.vstack((np.eye(3), -np.eye(3))) * _NORMAL_STEP_M
    # One call for all six offsets: a mesh's exact distance builds its search tree per call.
    pen = constraint.penetration_many((xyz[None, :, :] + steps[:, None, :]).reshape(-1, 3)).reshape(6, len(xyz))
    grad = ((pen[:3] - pen[3:]) / (2 * _NORMAL_STEP_M)).T
    norm = np.linalg.norm(grad, axis=1, keepdims=True)
    unit: np.ndarray = np.divide(grad, norm, out=np.zeros_like(grad), where=norm > 0)
    return unit


def _along_boundary(pen: np.ndarray, near: np.ndarray, v: np.ndarray, force: np.ndarray, normals: np.ndarray, ts2_s: float) -> dict[str, Any]:
    """How the cutter slid along the boundary (the ticks `near` it): its speed along the
    boundary (the velocity's tangential part), the hand's force at the sensor (its size and
    its outward part), and the 99th percentile of the penetration there."""
    if not np.any(near):
        return {"boundary_time_s": 0.0, "boundary_speed_mm_s": None, "boundary_hand_force_n": None, "boundary_hand_force_outward_n": None, "p99_boundary_penetration_mm": None}
    v, f, n = v[near], force[near], normals[near]
    tangential = v - np.sum(v * n, axis=1, keepdims=True) * n
    return {
        "boundary_time_s": round(float(np.sum(near)) * ts2_s, 4),
        "boundary_speed_mm_s": round(float(np.mean(np.linalg.norm(tangential, axis=1))) * 1e3, 3),
        "boundary_hand_force_n": round(float(np.mean(np.linalg.norm(f, axis=1))), 3),
        "boundary_hand_force_outward_n": round(float(np.mean(np.sum(f * n, axis=1))), 3),
        "p99_boundary_penetration_mm": round(float(max(np.percentile(pen[near], 99), 0.0)) * 1e3, 4),
    }


@dataclass(frozen=True)
class Measured:
    """Every tick's cutter position (m), distance past the zone II/III boundary (m) and zone,
    each against the constraint in force at that tick: computed once for the summary and the
    XY plot (over a long run the look-ups are most of the run folder's writing)."""

    xyz_m: np.ndarray
    penetration_m: np.ndarray
    zones: np.ndarray
    #: The boundary's outward unit normal at the ticks within BOUNDARY_BAND_M of it or past it (zero elsewhere).
    normals: np.ndarray


def measure(tel: np.ndarray, constraint: Constraint, arm: Arm, swaps: Sequence[tuple[float, Constraint]] = ()) -> Measured:
    """`swaps`: constraints swapped in during the run (the live view), as (target time s, constraint)."""
    n = len(tel)
    xyz = arm.forward_many(tel[:, COL["q0"] : COL["q0"] + 3]) if n else np.zeros((0, 3))
    pen, zones, normals = np.zeros(n), np.zeros(n), np.zeros((n, 3))
    starts = [-np.inf] + [t for t, _ in swaps]
    for a, b, c in zip(starts, [*starts[1:], np.inf], [constraint] + [c for _, c in swaps], strict=True):
        m = (tel[:, COL["time_s"]] >= a) & (tel[:, COL["time_s"]] < b)
        if np.any(m):
            pen[m], zones[m] = c.penetration_many(xyz[m]), c.zones_many(xyz[m])
            near = m & (pen >= -BOUNDARY_BAND_M)
            normals[near] = _normals(c, xyz[near])
    return Measured(xyz, pen, zones, normals)


def summarize(
    mode: str,
    resolved: Resolved,
    tel: np.ndarray,
    host: np.ndarray,
    constraint: Constraint,
    arm: Arm,
    extra: dict[str, Any] | None = None,
    swaps: Sequence[tuple[float, Constraint]] = (),
    measured: Measured | None = None,
) -> dict[str, Any]:
    """The run's summary.json. `swaps`: constraints swapped in during the run (the live view),
    as (target time s, constraint); each tick is measured against the one in force then
    (`measured`, when given, is that measurement)."""
    rates = resolved.rates
    k = rates.ticks_per_host
    n = len(tel)
    q = tel[:, COL["q0"] : COL["q0"] + 3]
    dq = tel[:, COL["dq0"] : COL["dq0"] + 3]
    m = measured or measure(tel, constraint, arm, swaps)
    pen, zones = m.penetration_m, m.zones
    servo = (tel[:, COL["flags"]].astype(np.int64) & STATE["SERVO_ON"]) != 0 if n else np.zeros(0, bool)
    near = servo & (pen >= -BOUNDARY_BAND_M)
    velocity = arm.velocity_many(q, dq) if n else np.zeros((0, 3))
    speed = np.linalg.norm(velocity, axis=1)
    force = tel[:, COL["force_n0"] : COL["force_n0"] + 3]
    free = (zones == 1) & servo
    ticks = tel[:, COL["tick"]] if n else np.zeros(0)
    overruns = tel[:, COL["overruns"]] if n else np.zeros(0)
    gaps = 0
    if n:
        span = int(ticks[-1] - ticks[0]) + 1
        gaps = span - n - int(overruns[-1] - overruns[0])
    missed = 0
    if len(host) > 1:
        steps = np.diff(host[:, 0])
        missed = int(np.sum(np.maximum(np.round(steps / k) - 1, 0)))
    seqs = tel[:, COL["cmd_seq"]] if n else np.zeros(0)
    summary = {
        "mode": mode,
        "strategy": resolved.strategy.name,
        "duration_s": round(float(ticks[-1] - ticks[0]) * rates.ts2_s, 6) if n else 0.0,
        "ts1_s": rates.ts1_s,
        "ts2_s": rates.ts2_s,
        "seed": resolved.seed,
        "ticks": n,
        "host_cycles": len(host),
        "max_penetration_mm": round(float(max(np.max(pen), 0.0)) * 1e3, 4) if n else 0.0,
        "mean_free_zone_speed_mm_s": round(float(np.mean(speed[free])) * 1e3, 3) if np.any(free) else 0.0,
        **_along_boundary(pen, near, velocity, force, m.normals, rates.ts2_s),
        "overruns": int(overruns[-1]) if n else 0,
        "missed_host_cycles": missed,
        "safe_state_entries": safe_state_entries(tel),
        "telemetry_gaps": int(gaps),
        "layout_version": LAYOUT_VERSION,
        "commands_accepted": int(tel[-1, COL["commands_accepted"]]) if n else 0,
        "commands_rejected": int(tel[-1, COL["commands_rejected"]]) if n else 0,
        "commands_in_force": len(np.unique(seqs[seqs > 0])),
        "time_in_zone_s": {f"zone{z}": round(float(np.sum(zones == z)) * rates.ts2_s, 4) for z in (1, 2, 3)},
        # Measured only in real time: lockstep has no host clock to time a cycle by.
        "host_compute_us": (_percentiles_us(host[:, 3]) if len(host) else _percentiles_us(np.zeros(0))) if mode == "run" else None,
    }
    if mode == "run" and n:
        summary["tick_lateness_us"] = _percentiles_us(tel[:, COL["lateness_s"]])
        summary["tick_compute_us"] = _percentiles_us(tel[1:, COL["compute_s"]])
        age_ticks = tel[:, COL["tick"]] - tel[:, COL["cmd_state_tick"]]
        ok = seqs > 0
        summary["command_age_ms"] = {
            "p50": round(float(np.percentile(age_ticks[ok], 50)) * rates.ts2_s * 1e3, 3) if np.any(ok) else None,
            "p99": round(float(np.percentile(age_ticks[ok], 99)) * rates.ts2_s * 1e3, 3) if np.any(ok) else None,
        }
    summary.update(extra or {})
    return summary


def write_run(out: Path, summary: dict[str, Any], resolved: Resolved, tel: np.ndarray, constraint: Constraint, arm: Arm, measured: Measured | None = None) -> None:
    """scenario.json and xy.png (drawn with `summary`'s figures); summary.json is the caller's to
    write, last, once it holds the whole command's time (the tables of a recorded run are
    derived from its run.mcap)."""
    from knee_ctl.config.load import write_resolved

    out.mkdir(parents=True, exist_ok=True)
    write_resolved(out / "scenario.json", resolved)
    try:
        from knee_ctl.run_folder.trace_plot import plot_xy
    except ModuleNotFoundError as e:  # a headless install: the run is whole without its picture
        from knee_ctl.extras import missing

        logging.getLogger(__name__).warning("%s", missing(e, "xy.png"))
    else:
        # Each file whole or not at all: a full disk leaves no empty xy.png behind.
        write_atomically(out / "xy.png", lambda tmp: plot_xy(tmp, tel, constraint, arm, summary, None if measured is None else measured.penetration_m))


def write_summary(out: Path, summary: dict[str, Any]) -> None:
    """summary.json, whole or not at all."""
    write_atomically(out / "summary.json", lambda tmp: tmp.write_text(json.dumps(summary, indent=2) + "\n"))
