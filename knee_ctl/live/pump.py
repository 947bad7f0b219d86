"""The live view's end of the DPM: a reader of the run, in the live view's own process.

Each turn it waits for the target's wake-up (every host period), takes the newest state and
the host's newest ``cycle`` sample into the feed, sends a drawn constraint the server left
to the host over the ``constraint`` service, and hands the host's answer (carried by a later
``cycle`` sample) back to the waiting request. It owns the iceoryx2 ports, so it runs in one
thread (the process's main thread); the HTTP threads never touch the DPM.
"""

from __future__ import annotations

import numpy as np

from knee_ctl import _native
from knee_ctl.live.feed import LiveFeed, SwapRequest
from knee_ctl.wire.messages import StateView

RESULT = _native.DRAWN_RESULTS
REFUSALS = {
    RESULT["REFUSED_CURVE"]: "the host refused the drawn curve (its look-up table or the monitor region's margin); the constraint in force is kept",
    RESULT["REFUSED_CUTTER"]: "the cutter moved into the new constraint's zone III before the host could swap it in; the constraint in force is kept",
}


class DpmPump:
    def __init__(self, port: _native.ReaderPort, feed: LiveFeed):
        self.port, self.feed = port, feed
        self.row: np.ndarray | None = None
        self.final = False
        self.sent: dict[int, SwapRequest] = {}

    def turn(self, timeout_s: float) -> None:
        """One turn: wait for the wake-up (at most `timeout_s`), then read, send, answer."""
        self.port.wait(timeout_s)
        row = self.port.latest_state()
        if row is not None:
            self.row = row
            self.final = StateView(row).final
        self.feed.workpiece.extend(self.port.drain_workpiece())
        cycle = self.port.latest_cycle()
        if cycle is not None and self.row is not None:
            zone, _seq, _tick, time_s, distance_m, compute_s, _swaps, _rearm, drawn_seq, drawn_result = cycle
            self.feed.after_cycle(self.row, zone, distance_m, compute_s)
            req = self.sent.pop(drawn_seq, None)
            if req is not None:
                if drawn_result == RESULT["IN_FORCE"]:
                    self.feed.answer(req, time_s)
                else:
                    self.feed.answer(req, None, REFUSALS.get(drawn_result, f"the host answered {drawn_result}; the constraint in force is kept"))
        req = self.feed.take_pending()
        if req is not None:
            try:
                seq = self.port.publish_constraint(np.asarray(req.points_m, dtype=float))
            except (ValueError, _native.DpmError) as e:
                self.feed.answer(req, None, f"constraint service: {e}")
            else:
                self.sent[seq] = req

    def close(self) -> None:
        """The run is over: every request still waiting is answered."""
        for req in self.sent.values():
            self.feed.answer(req, None, "the run ended before the host answered; the constraint was not applied")
        self.sent.clear()
