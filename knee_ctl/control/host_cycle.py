"""One host cycle, the same in the real-time host, the lockstep simulation and the live view's
tests: the handpiece's devices, a live-view constraint swap between two cycles, the
interpreter, the command out, then the handpiece's heartbeat and spindle."""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from knee_ctl.wire.messages import Command, StateView


def run_cycle(interp, state: StateView, host_time_s: float, publish: Callable[[np.ndarray], object], handpiece=None, feed=None) -> tuple[Command, float]:
    """Runs one cycle on `state`; `publish` sends the command vector. Returns the command and
    the host's compute time for it (s: from reading the devices to the command out)."""
    if handpiece:
        handpiece.step_devices(state.time_s)
    t0 = time.perf_counter()
    if feed is not None and feed.pending is not None:
        feed.swap_pending(interp, state)  # between two cycles (live view)
    hp = handpiece.poll(state.time_s) if handpiece else None
    cmd = interp.update(state, host_time_s, hp)
    publish(cmd.to_vector())
    compute = time.perf_counter() - t0
    if handpiece:
        handpiece.after_command(state, cmd)
    if feed is not None:
        feed.after_cycle(state.row, interp.last.zone, interp.last.distance_m, compute)
    return cmd, compute
