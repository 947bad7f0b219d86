"""What the live view's DPM pump shares with its server, in the live view's process.

The pump (knee_ctl.live.pump) writes one reference per host cycle (`after_cycle`: the newest
state row, the zone and the host's compute time; a Python assignment is atomic, a deque's
append too), takes a checked constraint the server has left for it (`take_pending`) to send
it to the host, and gives the host's answer back (`answer`). The server reads, and waits on
an Event for the answer. The one lock (`_swap_lock`) guards only the hand-over of a pending
request: the pump holds it for two assignments, the server to leave or withdraw a request;
nothing is held across I/O or a computation.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from knee_ctl.constraint import Constraint

#: Host compute times kept for the page's p99 (2.5 s at Ts1 = 5 ms).
COMPUTE_RING = 512
#: Host-cycle state rows kept for the frame builder's cut region (10 s at Ts1 = 5 ms).
ROW_QUEUE = 2048
#: Workpiece samples kept for the frame builder (a few seconds at 5 Hz; each is whole blocks).
WORKPIECE_QUEUE = 256


@dataclass
class SwapRequest:
    volume: Constraint
    points_m: list[list[float]]
    done: threading.Event = field(default_factory=threading.Event)
    ok: bool = False
    message: str = ""


class LiveFeed:
    def __init__(self, constraint: Constraint):
        #: (state row, zone, distance_m, compute_s, cycle number), the newest cycle's.
        self.cycle: tuple[np.ndarray, int, float, float, int] | None = None
        #: Every cycle's state row, for the frame builder to trace the cut region from.
        self.rows: collections.deque[np.ndarray] = collections.deque(maxlen=ROW_QUEUE)
        #: The target's workpiece samples (``ReaderPort.drain_workpiece``), for the cut region.
        self.workpiece: collections.deque[dict[str, Any]] = collections.deque(maxlen=WORKPIECE_QUEUE)
        self.compute_s = np.zeros(COMPUTE_RING)
        self.cycles = 0
        self.initial = constraint
        self.constraint = constraint
        self.constraint_version = 0
        #: Constraints swapped in: (target time s, control points m, the volume).
        self.history: list[tuple[float, list[list[float]], Constraint]] = []
        self.pending: SwapRequest | None = None
        self._swap_lock = threading.Lock()

    # The host loop's side.

    def after_cycle(self, row: np.ndarray, zone: int, distance_m: float, compute_s: float) -> None:
        self.compute_s[self.cycles % COMPUTE_RING] = compute_s
        self.cycles += 1
        self.rows.append(row)
        self.cycle = (row, zone, distance_m, compute_s, self.cycles)

    def take_pending(self) -> SwapRequest | None:
        """The pump takes the waiting request to send it to the host (then it must answer it)."""
        with self._swap_lock:
            req, self.pending = self.pending, None
        return req

    def answer(self, req: SwapRequest, in_force_from_s: float | None, refusal: str = "") -> None:
        """The host's answer to `req`: in force from that target time, or refused (why)."""
        if in_force_from_s is not None:
            self.constraint = req.volume
            self.constraint_version += 1
            self.history.append((in_force_from_s, req.points_m, req.volume))
            req.ok, req.message = True, f"new constraint in force from t = {in_force_from_s:.3f} s"
        else:
            req.ok, req.message = False, refusal
        req.done.set()

    # The server's side.

    def offer(self, req: SwapRequest) -> None:
        """Leaves `req` for the host loop's next cycle."""
        with self._swap_lock:
            self.pending = req

    def withdraw(self, req: SwapRequest) -> bool:
        """Takes `req` back if the host loop has not taken it yet; False if it has (then it
        sets `req.done` within its cycle, and `req.ok` says what became of it)."""
        with self._swap_lock:
            if self.pending is req:
                self.pending = None
                return True
            return False
