"""``knee-ctl bench host``: the host cycle's compute (``knee_ctl.control.host_cycle.run_cycle``,
the one the real-time host and the lockstep run, its command vector sent nowhere), per
strategy and constraint type, against the host period; and the look-up-table query alone."""

from __future__ import annotations

import gc
import math
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import contour_scenario, default_resolved, dist_us
from knee_ctl import _native, strategies
from knee_ctl.config import scenario
from knee_ctl.config.scenario import Resolved, with_strategy
from knee_ctl.control.build import build_interpreter
from knee_ctl.control.host_cycle import run_cycle
from knee_ctl.wire.messages import COL, STATE_COLUMNS, StateView

#: States timed per strategy and constraint; warm-up cycles before timing.
N, N_QUICK = 4000, 1000
WARM_UP, WARM_UP_QUICK = 200, 50
#: Cycles timed each after a sleep of Ts1, as the real-time host runs them.
N_AFTER_SLEEP, N_AFTER_SLEEP_QUICK = 1000, 200
#: The host's goal: the cycle's p99 compute within this share of Ts1, for the wall strategy
#: and for a points constraint of POINTS_GOAL control points.
GOAL_FRACTION_OF_TS1 = 0.02
POINTS_GOAL = 1000
#: The real-time run beside the benchmark, s.
REAL_RUN_S, REAL_RUN_S_QUICK = 10.0, 3.0


def _states(interp, n: int, rng: np.random.Generator) -> list[StateView]:
    """States along spokes through all three zones, moving in random directions."""
    c = interp.constraint
    cx, cy = c.monitor_region()["centre_m"]
    # A polar table's boundary radius on the x axis; a mesh's: its bounding cylinder, scaled
    # toward the pocket's nearer walls.
    r_out = c.radii(0.0, 0.0)[1] if hasattr(c, "radii") else 0.7 * c.monitor_region()["radius_m"]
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


def _time(fn, args, sleep_s: float = 0.0) -> np.ndarray:
    """Each call's time, µs. With `sleep_s`, each call after that long a sleep: the real-time
    host's rhythm, where the caches and the CPU have gone cold between two cycles."""
    out = np.empty(len(args))
    gc.disable()
    try:
        for i, a in enumerate(args):
            if sleep_s:
                time.sleep(sleep_s)
            t = time.perf_counter_ns()
            fn(a)
            out[i] = time.perf_counter_ns() - t
    finally:
        gc.enable()
    return out / 1e3


_M, _V = np.eye(3), np.ones(3)


def _fixed_work(_state: StateView) -> None:
    """The baseline: ten 3×3 matrix-vector products, a fixed few µs of numpy, nothing of knee-ctl."""
    for _ in range(10):
        _M @ _V


def _after_sleep(interp, states: list[StateView], ts1_s: float) -> dict[str, Any]:
    """The cycle after a sleep of Ts1 against a fixed workload after the same sleep, both hot
    too: what the machine adds to any code woken every Ts1, measured in the same run."""
    cycle = lambda s: run_cycle(interp, s, 0.0, _nowhere)  # noqa: E731
    dists = {
        "cycle_hot": dist_us(_time(cycle, states)),
        "cycle_after_sleep": dist_us(_time(cycle, states, ts1_s)),
        "baseline_hot": dist_us(_time(_fixed_work, states)),
        "baseline_after_sleep": dist_us(_time(_fixed_work, states, ts1_s)),
    }
    res: dict[str, Any] = dict(dists)
    for k in ("p50", "p99"):
        for what in ("cycle", "baseline"):
            res[f"{k}_ratio_{what}_after_sleep_to_hot"] = round(dists[f"{what}_after_sleep"][k] / dists[f"{what}_hot"][k], 2)
    return res


def _shipped(name: str) -> Resolved:
    """A shipped example scenario, without its hand."""
    from importlib import resources

    with resources.as_file(resources.files("knee_ctl").joinpath(f"scenarios/{name}.toml")) as path:
        return scenario.load(path, {"hand": {"model": "none"}})


def _nowhere(command: np.ndarray) -> None:
    """The command's way out in the benchmark (the DPM's send is timed by ``bench dpm``)."""


def _cycle(interp, states: list[StateView], warm_up: int, ts1_us: float) -> dict[str, Any]:
    """The host cycle's compute over `states` after `warm_up` of them, with its p99 against Ts1."""
    for s in states[:warm_up]:
        run_cycle(interp, s, 0.0, _nowhere)
    d: dict[str, Any] = dist_us(_time(lambda s: run_cycle(interp, s, 0.0, _nowhere), states))
    d["p99_fraction_of_ts1"] = round(d["p99"] / ts1_us, 4)
    return d


def _query(interp, states: list[StateView]) -> dict[str, float]:
    """The constraint look-up alone at the states' cutter positions."""
    xs = [tuple(float(v) for v in interp.arm.forward(s.q)) for s in states]
    return dist_us(_time(lambda x: interp.constraint.query(*x), xs))


def run(out: Path, quick: bool = False) -> dict[str, Any]:
    n, warm_up = (N_QUICK, WARM_UP_QUICK) if quick else (N, WARM_UP)
    base = default_resolved()
    ts1_us = base.rates.ts1_s * 1e6
    rng = np.random.default_rng(7)
    res: dict[str, Any] = {"ts1_us": ts1_us, "strategies": {}, "constraints": {}}
    interp = build_interpreter(base)
    states = _states(interp, n, rng)
    for name in strategies.NAMES:
        # Through the schema: the other strategy's own fields (kpc_free, kf_free, …) come with it.
        res["strategies"][name] = _cycle(build_interpreter(with_strategy(name)), states, warm_up, ts1_us)
    res["constraints"]["circle"] = res["strategies"][strategies.NAMES[0]]
    # The shipped 12-point tibial-plateau-like curve (Fig. 7.14).
    poly = build_interpreter(_shipped("plateau"))
    res["constraints"]["points"] = _cycle(poly, _states(poly, n, rng), warm_up, ts1_us)
    # A traced contour of 1,000 control points (the default scenario's strategy).
    with tempfile.TemporaryDirectory() as tmp:
        traced = scenario.load(contour_scenario(Path(tmp) / "contour.toml", POINTS_GOAL), {"hand": {"model": "none"}})
    dense = build_interpreter(traced)
    res["constraints"][f"points_{POINTS_GOAL}"] = _cycle(dense, _states(dense, n, rng), warm_up, ts1_us)
    res["after_sleep"] = _after_sleep(interp, states[: N_AFTER_SLEEP_QUICK if quick else N_AFTER_SLEEP], base.rates.ts1_s)
    res["lut_query"] = _query(interp, states)
    # The pocket example's mesh (a signed-distance table): the whole cycle, and its query alone.
    mesh = build_interpreter(_shipped("pocket"))
    mstates = _states(mesh, n, rng)
    res["constraints"]["mesh"] = _cycle(mesh, mstates, warm_up, ts1_us)
    res["mesh_query"] = _query(mesh, mstates)
    res["real_run"] = _real_run(out, REAL_RUN_S_QUICK if quick else REAL_RUN_S, base.rates.ts1_s)
    res["goal"] = _goal(res)
    return res


def _real_run(out: Path, duration_s: float, ts1_s: float) -> dict[str, Any]:
    """A real-time run with the wall strategy (its processes, the DPM, the host sleeping Ts1
    between cycles), its host cycle's compute from its summary, against the fixed workload timed
    after a sleep of Ts1 in this process all through the same run: the machine's cost of waking
    any code every Ts1 beside the host's whole cycle, the VM's share separated from ours."""
    from knee_ctl.processes.launcher import run as launch

    stop = threading.Event()
    times: list[float] = []

    def baseline() -> None:
        while not stop.is_set():
            time.sleep(ts1_s)
            t = time.perf_counter_ns()
            _fixed_work(None)  # type: ignore[arg-type]  # the workload reads no state
            times.append((time.perf_counter_ns() - t) / 1e3)

    thread = threading.Thread(target=baseline, daemon=True)
    thread.start()
    try:
        summary = launch(with_strategy("wall"), duration_s, out / "host_real_run", record=False)
    finally:
        stop.set()
        thread.join()
    host, base = summary["host_compute_us"], dist_us(np.array(times))
    return {
        "duration_s": duration_s,
        "host_cycles": summary["host_cycles"],
        "host_compute_us": host,
        "baseline_after_sleep": base,
        "ratio_p50_host_to_baseline": round(host["p50"] / base["p50"], 2),
        "ratio_p99_host_to_baseline": round(host["p99"] / base["p99"], 2),
        "host_p99_fraction_of_ts1": round(host["p99"] / (ts1_s * 1e6), 4),
    }


def _goal(res: dict[str, Any]) -> dict[str, Any]:
    """The goal's figures: the p99 compute as a share of Ts1 for the wall strategy and the
    1,000-point constraint, against the goal's share, with the machine's own p99 after a sleep
    of Ts1 (the fixed workload's) beside them: on a loaded machine that is the floor."""
    shares = {"wall": res["strategies"]["wall"]["p99_fraction_of_ts1"], f"points_{POINTS_GOAL}": res["constraints"][f"points_{POINTS_GOAL}"]["p99_fraction_of_ts1"]}
    return {
        "limit_fraction_of_ts1": GOAL_FRACTION_OF_TS1,
        "p99_fraction_of_ts1": shares,
        "p50_us": {"wall": res["strategies"]["wall"]["p50"], f"points_{POINTS_GOAL}": res["constraints"][f"points_{POINTS_GOAL}"]["p50"]},
        "met": {k: bool(v <= GOAL_FRACTION_OF_TS1) for k, v in shares.items()},
        "baseline_after_sleep_p99_fraction_of_ts1": round(res["after_sleep"]["baseline_after_sleep"]["p99"] / res["ts1_us"], 4),
    }
