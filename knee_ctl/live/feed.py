"""What the host loop shares with the live view's server, without locks.

The loop writes one reference per cycle (`after_cycle`: the state row it used, the zone and
the compute time; a Python assignment is atomic) and, between two cycles, takes a checked
constraint the server has left for it (`swap_pending`). The server only reads, and waits on
an Event for the swap's outcome. Nothing here is held across I/O.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from knee_ctl.live.drawn import DrawError, check_cutter

#: Host compute times kept for the page's p99 (2.5 s at Ts1 = 5 ms).
COMPUTE_RING = 512


@dataclass
class SwapRequest:
    volume: object
    points_m: list
    done: threading.Event = field(default_factory=threading.Event)
    ok: bool = False
    message: str = ""


class LiveFeed:
    def __init__(self, constraint):
        #: (state row, zone, distance_m, compute_s, cycle number), the newest cycle's.
        self.cycle = None
        self.compute_s = np.zeros(COMPUTE_RING)
        self.cycles = 0
        self.initial = constraint
        self.constraint = constraint
        self.constraint_version = 0
        #: Constraints swapped in: (target time s, control points m, the volume).
        self.history: list[tuple[float, list, object]] = []
        self.pending: SwapRequest | None = None

    # The host loop's side.

    def after_cycle(self, row, zone: int, distance_m: float, compute_s: float) -> None:
        self.compute_s[self.cycles % COMPUTE_RING] = compute_s
        self.cycles += 1
        self.cycle = (row, zone, distance_m, compute_s, self.cycles)

    def swap_pending(self, interp, state) -> None:
        """Between two cycles: swap in the waiting constraint, unless the cutter has moved
        into its zone III since the server checked it (in zones I–II θ_d is the measured θ,
        so the swap cannot make the robot jump)."""
        req = self.pending
        if req is None:
            return
        self.pending = None
        try:
            check_cutter(req.volume, interp.arm.forward(state.q))
        except DrawError as e:
            req.ok, req.message = False, str(e)
        else:
            interp.constraint = req.volume
            self.constraint = req.volume
            self.constraint_version += 1
            self.history.append((state.time_s, req.points_m, req.volume))
            req.ok, req.message = True, f"new constraint in force from t = {state.time_s:.3f} s"
        req.done.set()


def max_penetration_m(tel: np.ndarray, arm, feed: LiveFeed) -> float:
    """The deepest penetration of a run whose constraint changed: each tick against the
    constraint in force at its time (the summary's own figure uses the last one alone)."""
    from knee_ctl.command import COL

    t = tel[:, COL["time_s"]]
    xyz = arm.forward_many(tel[:, COL["q0"] : COL["q0"] + 3])
    starts = [-np.inf] + [h[0] for h in feed.history]
    ends = starts[1:] + [np.inf]
    volumes = [feed.initial] + [h[2] for h in feed.history]
    worst = 0.0
    for a, b, v in zip(starts, ends, volumes):
        m = (t >= a) & (t < b)
        if np.any(m):
            worst = max(worst, float(np.max(v.penetration_many(xyz[m]))))
    return worst
