"""7.5.1's cuts in foam (Figs. 7.24–7.30) milled by the milling hand, in lockstep: the shipped
scenarios (knee_ctl/scenarios/cut_*.toml), each under modified damping or implicit force
control, at the thesis's size or a smaller one of the same shape (for tests), and the cut each
leaves measured against its plan (summary.json's `cut`)."""

from __future__ import annotations

import copy
import tempfile
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from knee_ctl.config.load import resolve

#: The foam shapes of 7.5.1 after the groove (Figs. 7.25–7.30), by scenario file.
FOAM_SHAPES = ("rectangle", "circle", "tibial", "cone", "dome")
STRATEGIES = ("damping", "implicit-joint")

#: Implicit force control with the independent joint design of 7.3.1 (the gains of
#: knee_ctl/scenarios/pocket.toml: 10000 and 80–100 controller units at the boundary).
IMPLICIT_JOINT: dict[str, Any] = {
    "name": "implicit-joint",
    "units": "si",
    "kp_free": [0.0, 0.0, 0.0],
    "kd_free": [2.7, 2.7, 300.0],
    "kp_boundary": [1350.0, 1350.0, 40000.0],
    "kd_boundary": [13.5, 10.8, 500.0],
    "inward_factor": 0.4,
}


def scenario_path(shape: str) -> Path:
    return Path(str(resources.files("knee_ctl").joinpath(f"scenarios/cut_{shape}.toml")))


def _scaled(points: list[list[float]], k: float) -> list[list[float]]:
    return [[x * k, y * k] for x, y in points]


def _small(shape: str, d: dict[str, Any]) -> dict[str, Any]:
    """The same shape at about a third of its size, one or two layers: a lockstep run of a few
    seconds of wall time. The hand's region, margin and step-over are the full scenario's."""
    c, h, w = d["constraint"], d["hand"], d["cutting"]["workpiece"]
    if shape == "circle":
        c["radius_mm"] = 6.0
        h["half_size_mm"] = [6.0, 6.0]
        w["size_mm"] = [20.0, 20.0, 8.0]
        d["duration_s"] = 14.0
    elif shape == "rectangle":
        c["points_mm"] = _scaled(c["points_mm"], 0.3)
        h["half_size_mm"] = [6.0, 6.0]
        w["size_mm"] = [20.0, 20.0, 8.0]
        d["duration_s"] = 16.0
    elif shape == "tibial":
        c["points_mm"] = _scaled(c["points_mm"], 0.4)
        c["zone2_width_mm"] = 2.0
        h["centre_mm"] = [130.0, 156.2]
        h["half_size_mm"] = [11.2, 6.4]
        w["size_mm"] = [30.0, 20.0, 8.0]
        w["position_mm"] = [130.0, 156.2, -0.5]
        d["duration_s"] = 20.0
    elif shape == "cone":
        c["radius_top_mm"] = 8.0
        c["z_range_mm"] = [-4.0, 2.0]
        h["half_size_mm"] = [4.67, 4.67]
        h["bottom_half_size_mm"] = [2.0, 2.0]
        h["depth_mm"] = 4.0
        w["size_mm"] = [24.0, 24.0, 10.0]
        d["duration_s"] = 10.0
    elif shape == "dome":
        c["centre_mm"] = [136.5, 157.0]
        c["radius_mm"] = 8.0
        c["dome_radius_mm"] = 5.0
        c["z_range_mm"] = [-3.0, 20.0]
        h["half_size_mm"] = [8.0, 8.0]
        h["depth_mm"] = 3.0
        h["layer_mm"] = 1.5
        w["size_mm"] = [24.0, 24.0, 8.0]
        w["position_mm"] = [136.5, 157.0, -0.5]
        d["duration_s"] = 22.0
    else:
        raise ValueError(f"shape {shape!r}: one of {', '.join(FOAM_SHAPES)}")
    return d


def scenario_data(shape: str, strategy: str = "damping", small: bool = False) -> dict[str, Any]:
    """The shape's scenario file as a table, with its strategy (the file's modified damping or
    implicit force control) and at its size or the small one."""
    d = tomllib.loads(scenario_path(shape).read_text())
    d = copy.deepcopy(d)
    if strategy == "implicit-joint":
        d["strategy"] = dict(IMPLICIT_JOINT)
    elif strategy != "damping":
        raise ValueError(f"strategy {strategy!r}: one of {', '.join(STRATEGIES)}")
    return _small(shape, d) if small else d


def run_cut(data: dict[str, Any], out: Path | None = None) -> dict[str, Any]:
    """A lockstep run of the scenario table; its summary (with `cut`)."""
    from knee_ctl.processes.lockstep import run_sim

    res = resolve(data, scenario_path("circle").parent)
    if out is not None:
        return run_sim(res, res.duration_s, out)
    with tempfile.TemporaryDirectory(prefix="knee-cut-") as tmp:
        return run_sim(res, res.duration_s, Path(tmp))


#: Beyond the thesis: the wall strategy (the free zone's gains, the boundary held by the wall
#: at the inner rate) with the hand pulling 7 mm past the boundary, its spring limited to 20 N:
#: 7.6's "external force equal to 20N" on every line's end.
WALL_STRATEGY: dict[str, Any] = {**IMPLICIT_JOINT, "name": "wall"}
WALL: dict[str, Any] = {"enabled": True, "stiffness_n_per_m": 200000.0, "damping_n_s_per_m": 200.0, "hand_force_share": 1.0}


def with_wall(d: dict[str, Any], push_n: float = 20.0) -> dict[str, Any]:
    """The scenario table under the wall strategy, the hand pushing `push_n` at the boundary."""
    d = copy.deepcopy(d)
    d["strategy"] = {k: v for k, v in WALL_STRATEGY.items() if k != "inward_factor"}
    d["wall"] = dict(WALL)
    margin_mm = push_n / d["hand"]["stiffness_n_per_m"] * 1e3 + 0.3  # the spring's pull reaches its limit
    d["hand"].update({"margin_mm": margin_mm, "lag_mm": margin_mm + 1.0, "force_limit_n": push_n})
    d["duration_s"] *= 3.0  # the lines reach that far past the region: a longer path
    return d
