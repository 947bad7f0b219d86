"""One host cycle, the same in the real-time host, the lockstep simulation, the thesis's
reproductions and the host benchmark: a drawn constraint swapped in between two cycles, the
interpreter, the command out.

The handpiece is not the host's to drive: its own process (or, in lockstep, its own step)
reads the CAN devices and publishes a ``handpiece`` sample, which the cycle takes as input.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import numpy as np

from knee_ctl.wire.messages import Command, HandpieceView, StateView

if TYPE_CHECKING:  # the swaps import the configuration; only the type is needed
    from knee_ctl.control.swaps import ConstraintSwaps


class Decides(Protocol):
    """What a host cycle runs: the interpreter (knee_ctl.control.interpreter), or chapter 4's
    one-DOF rule (knee_ctl.thesis.one_dof)."""

    def update(self, state: StateView, host_time_s: float, handpiece: HandpieceView | None = None) -> Command: ...


def run_cycle(
    interp: Decides,
    state: StateView,
    host_time_s: float,
    publish: Callable[[np.ndarray], object],
    handpiece: HandpieceView | None = None,
    swaps: ConstraintSwaps | None = None,
) -> tuple[Command, float]:
    """Runs one cycle on `state` with the newest handpiece sample (None for a run without a
    handpiece); `publish` sends the command vector. Returns the command and the host's
    compute time for it (s: from the swap check to the command out)."""
    t0 = time.perf_counter()
    if swaps is not None and swaps.pending is not None:
        swaps.swap_pending(interp, state)  # a drawn constraint, between two cycles
    cmd = interp.update(state, host_time_s, handpiece)
    publish(cmd.to_vector())
    compute = time.perf_counter() - t0
    return cmd, compute
