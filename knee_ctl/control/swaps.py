"""Drawn constraints as the host takes them: from the ``constraint`` service into the
interpreter, between two cycles (5.1.1; the thesis's screen, Fig. 7.34).

The live view draws a closed curve and checks it, but it is a reader of the run, not part of
its control: the host trusts nothing it sends. After a cycle's command is out, ``take``
builds the curve's look-up table itself and checks it as the live view did (a curve the
table cannot describe, one too close to the edge of the position monitor's region, one that
would leave the cutter in zone III); at the start of the next cycle, ``swap_pending`` checks
the cutter once more and swaps the constraint in, so in zones I–II, where θ_d is the measured
θ, the swap cannot make the robot jump. Every drawing gets one answer, published in the
host's next ``cycle`` sample (``answer``); nothing here can raise into the loop.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import msgspec
import numpy as np

from knee_ctl import _native
from knee_ctl.arm.kinematics import Arm
from knee_ctl.config.resolved import Resolved
from knee_ctl.constraint import ClosedVolume, Constraint
from knee_ctl.control.drawn import build_drawn, check_cutter, monitor_margin_m

RESULT = _native.DRAWN_RESULTS


@dataclass
class ConstraintSwaps:
    """The host's end of the ``constraint`` service."""

    initial: Constraint
    region: dict[str, Any]
    margin_m: float
    #: Constraints swapped in: (target time s, the curve's points m). Not the constraints
    #: themselves (each a table): the run's end rebuilds them from the points.
    history: list[tuple[float, list[list[float]]]] = field(default_factory=list)
    #: A checked drawing waiting for the next cycle: (seq, points, constraint).
    pending: tuple[int, list[list[float]], ClosedVolume] | None = None
    #: The last answer: (seq of the drawing, a DRAWN_RESULTS code).
    answer: tuple[int, int] = (0, RESULT["NONE"])

    @classmethod
    def for_run(cls, resolved: Resolved, constraint: Constraint) -> ConstraintSwaps:
        return cls(constraint, msgspec.to_builtins(resolved.target.monitor.region), monitor_margin_m(resolved, constraint))

    @property
    def swaps(self) -> int:
        return len(self.history)

    def take(self, seq: int, points_m: np.ndarray, current: Constraint, arm: Arm, cutter_m: Sequence[float] | np.ndarray) -> None:
        """A drawing from the service, after the cycle's command is out: build and check it."""
        points = np.asarray(points_m, dtype=float)
        try:
            volume = build_drawn(points, current, self.region, arm, cutter_m, margin_m=self.margin_m)
        except Exception:  # noqa: BLE001 (a DrawError, or whatever else a drawing holds: untrusted input must not end the run)
            self.answer = (seq, RESULT["REFUSED_CURVE"])
            return
        self.pending = (seq, points.tolist(), volume)

    def swap_pending(self, interp: Any, state: Any) -> None:
        """Between two cycles: swap in the waiting constraint, unless the cutter has moved into
        its zone III since it was checked. Never raises: whatever goes wrong refuses the swap
        (the constraint in force stays)."""
        req, self.pending = self.pending, None
        if req is None:
            return
        seq, points, volume = req
        try:
            check_cutter(volume, interp.arm.forward(state.q))
        except Exception:  # noqa: BLE001 (as above: a drawn constraint is refused, never fatal)
            self.answer = (seq, RESULT["REFUSED_CUTTER"])
            return
        interp.constraint = volume
        self.history.append((state.time_s, points))
        self.answer = (seq, RESULT["IN_FORCE"])
