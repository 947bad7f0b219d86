"""``knee-ctl bench host``: the interpreter's compute per cycle, per strategy and constraint
type, against the host period; and the look-up-table query alone."""

from __future__ import annotations

import gc
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import default_resolved, dist_us
from knee_ctl import _native, strategies
from knee_ctl.wire.messages import COL, STATE_COLUMNS, StateView
from knee_ctl.config.scenario import Resolved, build_interpreter, with_strategy

N = 4000


def _states(interp, n: int, rng: np.random.Generator) -> list[StateView]:
    """States along spokes through all three zones, moving in random directions."""
    cx, cy = interp.constraint.centre
    r_out = interp.constraint.radii(0.0, 0.0)[1]
    states = []
    for _ in range(n):
        a = rng.uniform(0, 2 * math.pi)
        r = rng.uniform(0.0, 1.15) * r_out
        q = interp.arm.inverse((cx + r * math.cos(a), cy + r * math.sin(a), 0.0), elbow=1.0)
        row = np.zeros(len(STATE_COLUMNS))
        row[COL["q0"] : COL["q0"] + 3] = q
        row[COL["dq0"] : COL["dq0"] + 3] = rng.normal(0, 0.2, 3)
        row[COL["layout_version"]] = _native.LAYOUT_VERSION
        states.append(StateView(row))
    return states


def _time(fn, args) -> np.ndarray:
    out = np.empty(len(args))
    gc.disable()
    try:
        for i, a in enumerate(args):
            t = time.perf_counter_ns()
            fn(a)
            out[i] = time.perf_counter_ns() - t
    finally:
        gc.enable()
    return out / 1e3


def _polygon_resolved() -> Resolved:
    """The shipped 12-point tibial-plateau-like example (Fig. 7.14), without its hand."""
    from importlib import resources

    from knee_ctl.config import scenario

    return scenario.load(resources.files("knee_ctl").joinpath("scenarios/plateau.toml"), {"hand": {"model": "none"}})


def run(out: Path) -> dict[str, Any]:
    base = default_resolved()
    ts1_us = base.rates.ts1_s * 1e6
    rng = np.random.default_rng(7)
    res: dict[str, Any] = {"ts1_us": ts1_us, "strategies": {}, "constraints": {}}
    interp = build_interpreter(base)
    states = _states(interp, N, rng)
    for name in strategies.NAMES:
        # Through the schema: the other strategy's own fields (kpc_free, kf_free, …) come with it.
        it = build_interpreter(with_strategy(name))
        for s in states[:200]:
            it.update(s, 0.0).to_vector()  # warm-up
        d = dist_us(_time(lambda s: it.update(s, 0.0).to_vector(), states))
        d["p99_fraction_of_ts1"] = round(d["p99"] / ts1_us, 4)
        res["strategies"][name] = d
    res["constraints"]["circle"] = res["strategies"][strategies.NAMES[0]]
    poly = build_interpreter(_polygon_resolved())
    pstates = _states(poly, N, rng)
    for s in pstates[:200]:
        poly.update(s, 0.0)
    d = dist_us(_time(lambda s: poly.update(s, 0.0).to_vector(), pstates))
    d["p99_fraction_of_ts1"] = round(d["p99"] / ts1_us, 4)
    res["constraints"]["points"] = d
    xs = [interp.arm.forward(s.q) for s in states]
    res["lut_query"] = dist_us(_time(lambda x: interp.constraint.query(*x), xs))
    return res
