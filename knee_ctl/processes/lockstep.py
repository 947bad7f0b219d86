"""Lockstep simulation (``knee-ctl sim``): the host's interpreter and the target's ticks
stepped in one process on simulated time, bit-reproducible for a seed (DESIGN 3)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from knee_ctl import _native
from knee_ctl.wire.messages import StateView
from knee_ctl.peripherals.handpiece import open_handpiece
from knee_ctl.control.host_cycle import run_cycle
from knee_ctl.run_folder.write import HostLog, summarize, write_run
from knee_ctl.config.scenario import Resolved, build_interpreter, native_args


def simulate(resolved: Resolved, duration_s: float, progress: Callable[[float, StateView], None] | None = None, run_dir: Path | None = None):
    """Runs the scenario for `duration_s` simulated seconds; returns (telemetry, host log,
    interpreter). With `run_dir`, the CAN log is written there."""
    target_json, rig_toml, hand_json, cutting_json, seed = native_args(resolved)
    sim = _native.Lockstep(target_json, rig_toml, hand_json, cutting_json, seed, resolved.rates.host_delay_ticks)
    interp = build_interpreter(resolved)
    handpiece = open_handpiece(resolved.peripherals, run_dir)
    log = HostLog()
    cycles = int(round(duration_s / resolved.rates.ts1_s))
    chunks = []
    try:
        for i in range(cycles):
            state = StateView(sim.state())
            # The host's compute takes no simulated time (the log's 0.0 keeps runs bit-identical).
            cmd, _ = run_cycle(interp, state, state.time_s, sim.step, handpiece)
            rec = interp.last
            log.add(state.tick, state.time_s, cmd.seq, 0.0, rec.zone, rec.distance_m, rec.rearm)
            if progress is not None and i % 50 == 0:
                progress(state.time_s, state)
            if i % 2000 == 1999:
                chunks.append(sim.drain())
    finally:
        if handpiece:
            handpiece.close()
    sim.finish()
    chunks.append(sim.drain())
    return np.vstack(chunks), log.array(), interp


def run_sim(resolved: Resolved, duration_s: float, out: Path, progress=None) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    tel, host, interp = simulate(resolved, duration_s, progress, run_dir=out)
    wall = time.perf_counter() - t0
    summary = summarize("sim", resolved, tel, host, interp.constraint, interp.arm, {"wall_s": round(wall, 3), "real_time_factor": round(duration_s / wall, 2)})
    write_run(out, summary, resolved, tel, host, interp.constraint, interp.arm)
    return summary
