"""What the host loop shares with the live view's server.

The loop writes one reference per cycle (`after_cycle`: the state row it used, the zone and
the compute time; a Python assignment is atomic, a deque's append too) and, between two
cycles, takes a checked constraint the server has left for it (`swap_pending`). The server
reads, and waits on an Event for the swap's outcome. The one lock (`_swap_lock`) guards only
the hand-over of a pending swap: the loop holds it for two assignments, the server to leave
or withdraw a request; nothing is held across I/O or a computation.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import dataclass, field

import numpy as np

from knee_ctl.live.drawn import DrawError, check_cutter

#: Host compute times kept for the page's p99 (2.5 s at Ts1 = 5 ms).
COMPUTE_RING = 512
#: Host-cycle state rows kept for the frame builder's cut region (10 s at Ts1 = 5 ms).
ROW_QUEUE = 2048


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
        #: Every cycle's state row, for the frame builder to trace the cut region from.
        self.rows: collections.deque = collections.deque(maxlen=ROW_QUEUE)
        self.compute_s = np.zeros(COMPUTE_RING)
        self.cycles = 0
        self.initial = constraint
        self.constraint = constraint
        self.constraint_version = 0
        #: Constraints swapped in: (target time s, control points m, the volume).
        self.history: list[tuple[float, list, object]] = []
        self.pending: SwapRequest | None = None
        self._swap_lock = threading.Lock()

    # The host loop's side.

    def after_cycle(self, row, zone: int, distance_m: float, compute_s: float) -> None:
        self.compute_s[self.cycles % COMPUTE_RING] = compute_s
        self.cycles += 1
        self.rows.append(row)
        self.cycle = (row, zone, distance_m, compute_s, self.cycles)

    def swap_pending(self, interp, state) -> None:
        """Between two cycles: swap in the waiting constraint, unless the cutter has moved
        into its zone III since the server checked it (in zones I–II θ_d is the measured θ,
        so the swap cannot make the robot jump). Never raises: whatever goes wrong refuses
        the swap (the constraint in force stays) and the server is always answered."""
        with self._swap_lock:
            req = self.pending
            self.pending = None
        if req is None:
            return
        try:
            check_cutter(req.volume, interp.arm.forward(state.q))
        except DrawError as e:
            req.ok, req.message = False, str(e)
        except Exception as e:  # noqa: BLE001 — the real-time loop must not die of a drawn constraint
            req.ok, req.message = False, f"drawn constraint: the check at the cutter failed ({type(e).__name__}: {e}); the constraint in force is kept"
        else:
            interp.constraint = req.volume
            self.constraint = req.volume
            self.constraint_version += 1
            self.history.append((state.time_s, req.points_m, req.volume))
            req.ok, req.message = True, f"new constraint in force from t = {state.time_s:.3f} s"
        finally:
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
