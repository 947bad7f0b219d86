"""The live view of one run, in threads of the live view's own process
(knee_ctl.processes.live), bound to 127.0.0.1 only: the HTTP server (knee_ctl.live.http), the
frame builder (knee_ctl.live.frames) and the hand relay (knee_ctl.live.hand_relay). No page,
however many, shares a process with the host's cycle. LiveServer holds them and answers what
the handler asks: the run's fixed facts, the constraint in force, the mouse's hand and a drawn
constraint (checked by the host's own rule before it is offered to the host)."""

from __future__ import annotations

import math
import threading
import time
from importlib import resources
from typing import Any

import msgspec
import numpy as np

from knee_ctl import _native
from knee_ctl.arm.kinematics import Arm
from knee_ctl.config.resolved import Resolved
from knee_ctl.control.drawn import DrawError, build_drawn, monitor_margin_m, parse_points
from knee_ctl.live.feed import LiveFeed, SwapRequest
from knee_ctl.live.frames import FRAME_HZ, Frames, removed_region
from knee_ctl.live.hand_relay import HandRelay
from knee_ctl.live.http import CappedServer, handler_for
from knee_ctl.wire.messages import COL, StateView

#: How long a drawn constraint waits for the host's answer, s.
SWAP_WAIT_S = 2.0
#: The hand's anchor must lie within this distance of the robot's base (the target's own box).
HAND_BOX_M = 0.5
STATIC = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/live.js": ("live.js", "text/javascript; charset=utf-8"),
    "/live.css": ("live.css", "text/css; charset=utf-8"),
}


class LiveServer:
    """The live view of one run. `start()` returns the URL (with the token)."""

    def __init__(self, feed: LiveFeed, resolved: Resolved, prefix: str, token: str, port: int, arm: Arm) -> None:
        if not token:
            raise ValueError("live view: the token must not be empty")
        self.feed, self.resolved, self.token, self.arm = feed, resolved, token, arm
        self.region = msgspec.to_builtins(resolved.target.monitor.region)
        #: A drawn boundary stays this far inside the monitor's region (as the scenario's does).
        self.margin_m = monitor_margin_m(resolved, feed.initial)
        self.hand = HandRelay(prefix)
        self.frames = Frames(feed, arm, self.hand, removed_region(resolved))
        self.static = {p: (resources.files("knee_ctl.live").joinpath("static", f).read_bytes(), t) for p, (f, t) in STATIC.items()}
        self.draw_lock = threading.Lock()
        self.stopping = False
        self.httpd = CappedServer(("127.0.0.1", port), handler_for(self), token=token)
        self.port = self.httpd.server_address[1]
        self.threads: list[threading.Thread] = []

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/?token={self.token}"

    def start(self) -> str:
        for name, fn in (("live-http", self.httpd.serve_forever), ("live-frames", self._frame_loop), ("live-hand", self.hand.run)):
            t = threading.Thread(target=fn, name=name, daemon=True)
            t.start()
            self.threads.append(t)
        return self.url

    def hand_publisher_id(self, timeout_s: float = 10.0) -> str:
        """The hand publisher's id once its thread has opened it (the launcher hands it to the
        target, which takes the mouse's hand from this publisher only)."""
        if not self.hand.opened.wait(timeout_s) or self.hand.publisher_id is None:
            raise _native.DpmError(f"hand publisher: {self.hand.error or 'not open within the start-up time'}")
        return self.hand.publisher_id

    def stop(self) -> None:
        self.stopping = True
        self.hand.stopping = True
        self.hand.wake.set()
        self.httpd.shutdown()
        self.httpd.server_close()
        for t in self.threads:
            t.join(timeout=2.0)

    def _frame_loop(self) -> None:
        period = 1.0 / FRAME_HZ
        next_t = time.monotonic()
        while not self.stopping:
            self.frames.build()
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))

    # What the handlers answer.

    def config(self) -> dict[str, Any]:
        c = self.feed.constraint
        extent = c.monitor_region()
        hand = msgspec.to_builtins(self.resolved.hand)
        return {
            "monitor_region": self.region,
            "draw_radius_m": self.region["radius_m"] - self.margin_m,
            "z_range_m": [extent["z_min_m"], extent["z_max_m"]],
            "zone2_width_m": c.zone2_width_m,
            "hand": hand,
            "ts1_s": self.resolved.rates.ts1_s,
            "ts2_s": self.resolved.rates.ts2_s,
            "frame_hz": FRAME_HZ,
            "reach_m": [abs(self.arm.l1_m - self.arm.l2_m), self.arm.l1_m + self.arm.l2_m],
            # The cut region's kind: the cutter's path ("path", points [x, y, z]) or the
            # material removed ("removed", cells of cut_cell_m: [x, y, depth reached]).
            "cut_kind": "path" if self.frames.removed is None else "removed",
            "cut_cell_m": None if self.frames.removed is None else self.frames.removed.cell_m,
        }

    def constraint(self) -> dict[str, Any]:
        c = self.feed.constraint
        extent = c.monitor_region()
        z_range = [extent["z_min_m"], extent["z_max_m"]]
        cyc = self.feed.cycle
        z = float(cyc[0][COL["q2"]]) if cyc is not None else 0.5 * (z_range[0] + z_range[1])
        return {
            "version": self.feed.constraint_version,
            "z_m": z,
            "centre_m": list(extent["centre_m"]),
            "z_range_m": z_range,
            "outlines": [{"label": label, "points_m": np.round(np.asarray(p), 7).tolist()} for label, p in c.outline(z)],
        }

    def cutter_m(self) -> list[float] | None:
        cyc = self.feed.cycle
        return None if cyc is None else [float(v) for v in self.arm.forward(StateView(cyc[0]).q)]

    def set_hand(self, body: dict[str, Any]) -> tuple[int, dict[str, Any]]:
        on = body.get("on_handle")
        if not isinstance(on, bool):
            return 400, {"error": "on_handle: give true (the hand holds the handle) or false"}
        x = self.cutter_m()
        anchor = []
        for key in ("x_m", "y_m", "z_m"):
            v = body.get(key)
            if v is None and key == "z_m":
                if x is None:
                    return 409, {"error": "z_m: no state from the target yet; give it"}
                v = x[2]  # the hand stays at the cutter's depth
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                return 400, {"error": f"{key}: give a finite number of metres"}
            if abs(v) > HAND_BOX_M:
                return 400, {"error": f"{key} = {v}: the hand must be within {HAND_BOX_M} m of the robot's base"}
            anchor.append(float(v))
        if self.hand.error:
            return 503, {"error": f"hand service: {self.hand.error}"}
        self.hand.request(anchor, on)
        return 200, {"ok": True}

    def set_constraint(self, body: dict[str, Any]) -> tuple[int, dict[str, Any]]:
        try:
            points = parse_points(body.get("points_m"))
        except DrawError as e:
            return 400, {"error": str(e)}
        x = self.cutter_m()
        if x is None:
            return 409, {"error": "no state from the target yet; try again in a moment"}
        if not self.draw_lock.acquire(blocking=False):
            return 409, {"error": "another constraint is being applied; try again"}
        try:
            try:
                volume = build_drawn(points, self.feed.constraint, self.region, self.arm, x, margin_m=self.margin_m)
            except DrawError as e:
                return 422, {"error": str(e)}
            req = SwapRequest(volume, points.tolist())
            self.feed.offer(req)
            if not req.done.wait(SWAP_WAIT_S):
                if self.feed.withdraw(req):
                    return 503, {"error": f"the host did not take the constraint within {SWAP_WAIT_S:g} s (is the run still going?); it was not applied"}
                # The loop took it just now: it answers within its cycle.
                if not req.done.wait(SWAP_WAIT_S):
                    return 503, {"error": "the constraint went to the host but it has not said whether it is in force (is the run still going?); reload the page to see the constraint in force"}
            return (200, {"ok": True, "message": req.message, "version": self.feed.constraint_version}) if req.ok else (422, {"error": req.message})
        finally:
            self.draw_lock.release()
