"""The live view's HTTP server: the standard library's ThreadingHTTPServer in threads of the
live view's own process (knee_ctl.processes.live), bound to 127.0.0.1 only.

Threads: the server (one more per connection), the frame builder (reads the newest host
cycle the DPM pump left in the feed at FRAME_HZ, builds one JSON frame for every page) and the
hand relay (owns the `hand` publisher: iceoryx2 ports belong to one thread). No page, however
many, shares a process with the host's cycle.

GET  /                 the page (index.html, live.js, live.css)
GET  /api/config       fixed facts of the run (monitor region, z-range, hand model)
GET  /api/constraint   the constraint in force: zone boundaries at the cutter's height
GET  /api/cut[?from=N]  the cut region from its N-th entry on (all without from): the cutter's path, or with a workpiece the material removed (config.cut_kind)
GET  /api/stream       Server-Sent Events, one frame per 1/FRAME_HZ s
POST /api/hand         {"x_m", "y_m", ["z_m"], "on_handle"}: the mouse's hand (eq. 5.49's X_E2)
POST /api/constraint   {"points_m": [[x, y], ...]}: a new closed constraint
Every /api/ request needs the run's token, in the X-Knee-Token header or (for the stream,
which a browser's EventSource opens without headers) as ?token= (else 403); a request with
an Origin other than the page's own is refused (403). The server holds at most
LIVE_MAX_CONNECTIONS connections (more get 503) and closes one idle for LIVE_IDLE_TIMEOUT_S;
beyond them, a connection whose first request carries the run's token (the page's own: in
X-Knee-Token, ?token= or, for its style sheet and script, the Referer's ?token=) takes one of
TOKEN_SLOTS more, so connections that hold the cap without the token never lock the page out;
a body is at most LIVE_BODY_MAX_BYTES and LIVE_JSON_MAX_DEPTH deep (bounds:
knee_ctl.config.input_bounds), else 400 with a one-line reason.
"""

from __future__ import annotations

import contextlib
import hmac
import json
import math
import socket
import threading
import time
import urllib.parse
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources

import msgspec
import numpy as np

from knee_ctl import _native
from knee_ctl.config import input_bounds as inputs
from knee_ctl.config.resolved import Resolved
from knee_ctl.config.scenario import native_args
from knee_ctl.control.drawn import DrawError, build_drawn, monitor_margin_m, parse_points
from knee_ctl.live.feed import LiveFeed, SwapRequest
from knee_ctl.wire.messages import COL, STATE, StateView

FRAME_HZ = 50.0
#: A held hand that hears nothing from its page for this long lets go (a closed tab).
HAND_TIMEOUT_S = 1.0
#: The cut region keeps a point every this far along the cutter's path with the spindle on, m
#: (the path: the host cycles' states joined by straight segments).
CUT_STEP_M = 0.25e-3
CUT_MAX_POINTS = 50_000
#: The cut region's points are kept JSON-encoded, joined in blocks of this many as they fill.
CUT_BLOCK = 1024
#: The material removed is shown in cells of about this edge (a whole number of voxels), m.
CUT_CELL_M = 0.5e-3
#: Edge of the workpiece's change blocks, voxels (the target's `workpiece` samples).
BLOCK = 8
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
MAX_BODY = inputs.LIVE_BODY_MAX_BYTES
#: Connections waiting to be accepted (the standard library's default is 5).
LISTEN_BACKLOG = 128
#: Beyond LIVE_MAX_CONNECTIONS: connections kept for requests that carry the run's token, and
#: how many over-cap connections may be looked at (their first request head, up to
#: PEEK_BYTES, for PEEK_S at most) for it at once.
TOKEN_SLOTS = 8
PEEK_SLOTS = 64
PEEK_S = 0.5
PEEK_BYTES = 8192


def _head_tokens(head: bytes) -> list[str]:
    """The tokens a request head offers: X-Knee-Token, ?token= in its target or its Referer."""
    lines = head.split(b"\r\n\r\n", 1)[0].decode("latin-1").split("\r\n")
    found = []
    parts = lines[0].split(" ")
    urls = [parts[1]] if len(parts) >= 2 else []
    for line in lines[1:]:
        name, _, value = line.partition(":")
        if name.strip().lower() == "x-knee-token":
            found.append(value.strip())
        elif name.strip().lower() == "referer":
            urls.append(value.strip())
    for url in urls:
        query = urllib.parse.parse_qs(urllib.parse.urlsplit(url).query)
        found += query.get("token", [])
    return found


class _Server(ThreadingHTTPServer):
    """Threads per connection, at most LIVE_MAX_CONNECTIONS at a time: one more is answered
    503 and closed at once, so a flood of connections cannot hold the process's threads."""

    request_queue_size = LISTEN_BACKLOG
    daemon_threads = True

    def __init__(self, *args, token: str = "", **kwargs):
        self.slots = threading.BoundedSemaphore(inputs.LIVE_MAX_CONNECTIONS)
        self.token_slots = threading.BoundedSemaphore(TOKEN_SLOTS)
        self.peek_slots = threading.BoundedSemaphore(PEEK_SLOTS)
        self.token = token
        self.refused_connections = 0
        super().__init__(*args, **kwargs)

    def _refuse_over_cap(self, request) -> None:
        self.refused_connections += 1
        body = json.dumps({"error": f"the live view serves at most {inputs.LIVE_MAX_CONNECTIONS} connections at a time; close a page"}).encode()
        head = f"HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\nContent-Length: {len(body)}\r\nConnection: close\r\n\r\n"
        with contextlib.suppress(OSError):
            request.settimeout(1.0)
            request.sendall(head.encode() + body)
        self.shutdown_request(request)

    def _carries_token(self, request) -> bool:
        """The connection's first request head (peeked: left in the socket for the handler)
        offers the run's token."""
        head = b""
        end = time.monotonic() + PEEK_S
        with contextlib.suppress(OSError):
            while b"\r\n\r\n" not in head and len(head) < PEEK_BYTES and (left := end - time.monotonic()) > 0:
                request.settimeout(left)
                more = request.recv(PEEK_BYTES, socket.MSG_PEEK)
                if len(more) <= len(head):  # closed, or nothing new yet: wait a moment
                    if not more:
                        return False
                    time.sleep(0.01)
                head = more
        return bool(self.token) and any(hmac.compare_digest(t.encode(), self.token.encode()) for t in _head_tokens(head))

    def _over_cap(self, request, client_address) -> None:
        """A connection beyond the cap: served in a token slot if it carries the token."""
        try:
            if self._carries_token(request) and self.token_slots.acquire(blocking=False):
                try:
                    request.settimeout(None)
                    self.finish_request(request, client_address)
                except Exception:  # noqa: BLE001 (as the standard library's handle_error: the connection ends)
                    pass
                finally:
                    self.token_slots.release()
                    self.shutdown_request(request)
                return
            self._refuse_over_cap(request)
        finally:
            self.peek_slots.release()

    def process_request(self, request, client_address):
        if not self.slots.acquire(blocking=False):
            if not self.peek_slots.acquire(blocking=False):
                self._refuse_over_cap(request)
                return
            threading.Thread(target=self._over_cap, args=(request, client_address), name="live-over-cap", daemon=True).start()
            return
        try:
            super().process_request(request, client_address)
        except BaseException:
            self.slots.release()
            raise

    def process_request_thread(self, request, client_address):
        try:
            super().process_request_thread(request, client_address)
        finally:
            self.slots.release()


class _CutRegion:
    """The region already cut: a point every CUT_STEP_M along the cutter's path while the
    spindle runs, the path being the host cycles' states joined by straight segments (so the
    spacing holds at any speed). Only the frame builder adds; each point is JSON-encoded once,
    as it is added, and every CUT_BLOCK of them joined once, so that serving the region is a
    few slices and short joins whatever its size (no long hold of the GIL per request)."""

    def __init__(self):
        self.points: list[list[float]] = []
        self.encoded: list[bytes] = []
        self.blocks: list[bytes] = []  # blocks[k]: b",".join(encoded[k*CUT_BLOCK:(k+1)*CUT_BLOCK])
        self._prev: tuple[float, float, float] | None = None  # the last sample, while the spindle runs
        self._carry = 0.0  # path travelled since the last point kept, m

    def __len__(self) -> int:
        return len(self.encoded)

    def _add(self, p) -> None:
        pt = [round(float(v), 6) for v in p]
        self.points.append(pt)
        self.encoded.append(json.dumps(pt, separators=(",", ":")).encode())
        n = len(self.encoded)
        if n % CUT_BLOCK == 0:
            self.blocks.append(b",".join(self.encoded[n - CUT_BLOCK : n]))

    def add_cells(self, cells) -> None:
        """Cells of the material removed, [x, y, depth] (m); a cell comes again as it deepens."""
        for c in cells:
            if len(self.encoded) >= CUT_MAX_POINTS:
                return
            self._add(c)

    def add_samples(self, xyz, on) -> None:
        """The cutter's positions (m) at successive host cycles, and whether the spindle ran."""
        for p, o in zip(xyz, on, strict=True):
            p = (float(p[0]), float(p[1]), float(p[2]))
            if not o or len(self.encoded) >= CUT_MAX_POINTS:
                self._prev = None
                continue
            if self._prev is None:  # the spindle starts: a new stroke
                gap = math.dist(self.points[-1], p) if self.points else math.inf
                if gap >= CUT_STEP_M:
                    self._add(p)
                    self._carry = 0.0
                else:
                    self._carry = gap
                self._prev = p
                continue
            a = self._prev
            length = math.dist(a, p)
            d = CUT_STEP_M - self._carry  # along this segment, where the next point falls
            while d <= length + 1e-9 and len(self.encoded) < CUT_MAX_POINTS:  # 1 nm: rounding
                f = d / length
                self._add((a[0] + f * (p[0] - a[0]), a[1] + f * (p[1] - a[1]), a[2] + f * (p[2] - a[2])))
                d += CUT_STEP_M
            self._carry = length - (d - CUT_STEP_M)
            self._prev = p

    def body(self, start: int) -> list[bytes]:
        """The JSON reply {"from", "count", "cut"} for the points from `start` on, in pieces
        to write one after another. ValueError: `start` beyond the points kept."""
        n = len(self.encoded)
        nb = min(len(self.blocks), n // CUT_BLOCK)  # the builder may be between a point and its block
        if not 0 <= start <= n:
            raise ValueError(start)
        k0 = -(-start // CUT_BLOCK)  # the first whole block from `start` on
        parts: list[bytes] = []
        if k0 > nb:
            parts.append(b",".join(self.encoded[start:n]))
        else:
            parts.append(b",".join(self.encoded[start : k0 * CUT_BLOCK]))
            parts.extend(self.blocks[k0:nb])
            parts.append(b",".join(self.encoded[nb * CUT_BLOCK : n]))
        out = [b'{"from":%d,"count":%d,"cut":[' % (start, n - start)]
        for part in parts:
            if part:
                if len(out) > 1:
                    out.append(b",")
                out.append(part)
        out.append(b"]}")
        return out


class _RemovedRegion:
    """The cut region as Fig. 7.34 draws it, from the material really removed: the target's
    ``workpiece`` samples (whole 8³ blocks) against the grid as the run started, and per cell of
    about CUT_CELL_M in the XY plane (a whole number of voxels) the depth reached below the
    workpiece's top there at the start: the bottom of the lowest removed voxel."""

    def __init__(self, materials: np.ndarray, origin_m, voxel_m: float):
        self.initial = np.asarray(materials, dtype=np.uint8)
        self.origin_m = np.asarray(origin_m, dtype=float).reshape(3)
        self.h = float(voxel_m)
        self.per_cell = max(1, round(CUT_CELL_M / self.h))
        self.cell_m = self.per_cell * self.h
        nx, ny, nz = self.initial.shape
        solid = self.initial != 0
        k_top = nz - 1 - np.argmax(solid[:, :, ::-1], axis=2)
        self.top_z = np.where(solid.any(axis=2), self.origin_m[2] + (k_top + 1) * self.h, np.nan)
        self.depth = np.zeros((-(-nx // self.per_cell), -(-ny // self.per_cell)))

    def apply(self, sample: dict) -> list[list[float]]:
        """One sample's blocks; returns [x, y, depth] (m) for each cell whose depth grew."""
        n = np.array(self.initial.shape)
        cells_i, cells_j, depths = [], [], []
        for b, vox in zip(np.asarray(sample["blocks"]).tolist(), np.asarray(sample["voxels"]), strict=True):
            lo = np.array(b) * BLOCK
            e = np.minimum(BLOCK, n - lo)
            was = self.initial[lo[0] : lo[0] + e[0], lo[1] : lo[1] + e[1], lo[2] : lo[2] + e[2]]
            gone = (was != 0) & (vox[: e[0], : e[1], : e[2]] == 0)
            if not gone.any():
                continue
            di, dj, dk = np.nonzero(gone)
            i, j = lo[0] + di, lo[1] + dj
            cells_i.append(i // self.per_cell)
            cells_j.append(j // self.per_cell)
            depths.append(self.top_z[i, j] - (self.origin_m[2] + (lo[2] + dk) * self.h))
        if not depths:
            return []
        ci, cj, d = np.concatenate(cells_i), np.concatenate(cells_j), np.concatenate(depths)
        before = self.depth.copy()
        np.maximum.at(self.depth, (ci, cj), d)
        grew = np.argwhere(self.depth > before + 1e-12)
        centre = self.origin_m[:2] + (grew + 0.5) * self.cell_m
        return [[round(float(x), 6), round(float(y), 6), round(float(self.depth[a, b]), 6)] for (x, y), (a, b) in zip(centre, grew, strict=True)]


class _Frames:
    """The frame builder: the newest cycle → one JSON frame, and the cut region."""

    def __init__(self, feed: LiveFeed, arm, hand, removed: _RemovedRegion | None = None):
        self.feed, self.arm, self.hand = feed, arm, hand
        self.cut = _CutRegion()
        #: With the material model's workpiece, the cut region is the material removed.
        self.removed = removed
        self.frame: bytes | None = None
        self.seq = 0
        self.ready = threading.Condition()
        self._last_cycle = -1
        self._prev_frame_cut = 0
        #: Pages reading the stream; with none, no frame is built (the GIL stays with the DPM pump).
        self.viewers = 0
        self._viewers_lock = threading.Lock()

    def viewer(self, delta: int) -> None:
        with self._viewers_lock:
            self.viewers += delta

    def _trace_cut(self) -> None:
        if self.removed is not None:
            self.feed.rows.clear()
            while self.feed.workpiece:
                self.cut.add_cells(self.removed.apply(self.feed.workpiece.popleft()))
            return
        rows = []
        queue = self.feed.rows
        while queue:
            try:
                rows.append(queue.popleft())
            except IndexError:
                break
        if rows:
            a = np.vstack(rows)
            xyz = self.arm.forward_many(a[:, COL["q0"] : COL["q0"] + 3])
            on = (a[:, COL["flags"]].astype(np.int64) & STATE["CUTTER_ON"]) != 0
            self.cut.add_samples(xyz.tolist(), on.tolist())

    def build(self) -> None:
        c = self.feed.cycle
        if c is None or c[4] == self._last_cycle:
            return
        row, zone, distance_m, compute_s, n = c
        self._last_cycle = n
        self._trace_cut()
        if self.viewers == 0:
            self._prev_frame_cut = len(self.cut)  # a page that opens later fetches these from /api/cut
            return
        s = StateView(row)
        x = [float(v) for v in self.arm.forward(s.q)]
        ring = self.feed.compute_s[: min(self.feed.cycles, len(self.feed.compute_s))]
        anchor, on = self.hand.shown()
        frame = {
            "t": round(s.time_s, 4),
            "x_m": x,
            "zone": zone,
            "distance_m": distance_m,
            "force_n": [round(float(v), 3) for v in s.force_n],
            "safe": s.safe,
            "safe_cause": s.safe_cause,
            "cutter_on": bool(s.flags & STATE["CUTTER_ON"]),
            "hand": {"anchor_m": anchor, "on_handle": on},
            "timing_us": {
                "host_compute": round(compute_s * 1e6, 1),
                "host_compute_p99": round(float(np.percentile(ring, 99)) * 1e6, 1) if len(ring) else None,
                "tick_period": round(float(row[COL["period_s"]]) * 1e6, 1),
                "tick_lateness": round(float(row[COL["lateness_s"]]) * 1e6, 1),
                "tick_compute": round(float(row[COL["compute_s"]]) * 1e6, 1),
                "overruns": int(row[COL["overruns"]]),
            },
            "constraint_version": self.feed.constraint_version,
            "cut_start": self._prev_frame_cut,
            "cut": self.cut.points[self._prev_frame_cut :],
        }
        self._prev_frame_cut = len(self.cut)
        data = json.dumps(frame, separators=(",", ":")).encode()
        with self.ready:
            self.frame, self.seq = data, self.seq + 1
            self.ready.notify_all()

    def wait_next(self, seen: int, timeout_s: float) -> tuple[int, bytes | None]:
        with self.ready:
            self.ready.wait_for(lambda: self.seq != seen, timeout=timeout_s)
            return self.seq, self.frame


class _HandRelay:
    """Owns the `hand` publisher; the HTTP threads leave the newest hand here."""

    def __init__(self, prefix: str):
        self.prefix = prefix
        self.wanted: tuple[list[float], bool, float] | None = None
        self.sent: tuple[list[float], bool] = ([math.nan] * 3, False)
        self.wake = threading.Event()
        self.stopping = False
        self.error: str | None = None
        #: Set once the publisher is open (or failed): its id goes to the target's gate.
        self.opened = threading.Event()
        self.publisher_id: str | None = None

    def request(self, anchor: list[float], on: bool) -> None:
        self.wanted = (anchor, on, time.monotonic())
        self.wake.set()

    def shown(self) -> tuple[list[float] | None, bool]:
        a, on = self.sent
        return (None if math.isnan(a[0]) else a), on

    def run(self) -> None:
        try:
            port = _native.HandPort(self.prefix, "knee-live-hand")
        except _native.DpmError as e:
            self.error = str(e)
            self.opened.set()
            return
        self.publisher_id = port.publisher_id
        self.opened.set()
        last = None
        while not self.stopping:
            self.wake.wait(0.1)
            self.wake.clear()
            w = self.wanted
            if w is None:
                continue
            anchor, on, when = w
            if on and time.monotonic() - when > HAND_TIMEOUT_S:
                on = False  # the page went quiet mid-drag: the hand lets go
            if (anchor, on) != last:
                try:
                    port.publish(anchor, on)
                except _native.DpmError as e:
                    self.error = str(e)  # the page is told on its next hand request
                    return
                last = (anchor, on)
                self.sent = (anchor, on)
        if last and last[1]:
            with contextlib.suppress(_native.DpmError):  # the run is ending: the target is going away with it
                port.publish(last[0], False)


def _removed_region(resolved: Resolved) -> _RemovedRegion | None:
    """The material model's workpiece as the run starts (None for eq. 6.18's cutting)."""
    cutting_json = native_args(resolved)[3]
    if json.loads(cutting_json).get("model") != "material":
        return None
    w = _native.workpiece_initial(cutting_json)
    return _RemovedRegion(w["materials"], w["origin_m"], float(w["voxel_m"]))


class LiveServer:
    """The live view of one run. `start()` returns the URL (with the token)."""

    def __init__(self, feed: LiveFeed, resolved: Resolved, prefix: str, token: str, port: int, arm):
        if not token:
            raise ValueError("live view: the token must not be empty")
        self.feed, self.resolved, self.token, self.arm = feed, resolved, token, arm
        self.region = msgspec.to_builtins(resolved.target.monitor.region)
        #: A drawn boundary stays this far inside the monitor's region (as the scenario's does).
        self.margin_m = monitor_margin_m(resolved, feed.initial)
        self.hand = _HandRelay(prefix)
        self.frames = _Frames(feed, arm, self.hand, _removed_region(resolved))
        self.static = {p: (resources.files("knee_ctl.live").joinpath("static", f).read_bytes(), t) for p, (f, t) in STATIC.items()}
        self.draw_lock = threading.Lock()
        self.stopping = False
        self.httpd = _Server(("127.0.0.1", port), _handler(self), token=token)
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

    def config(self) -> dict:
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

    def constraint(self) -> dict:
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

    def set_hand(self, body: dict) -> tuple[int, dict]:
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

    def set_constraint(self, body: dict) -> tuple[int, dict]:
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


def _handler(live: LiveServer):
    class Handler(BaseHTTPRequestHandler):
        server_version = "knee-ctl-live"
        protocol_version = "HTTP/1.1"
        #: The socket's timeout: a connection that sends nothing (or reads nothing) this long is closed.
        timeout = inputs.LIVE_IDLE_TIMEOUT_S

        def log_message(self, format, *args):  # the terminal belongs to the progress display
            pass

        def _host_ok(self) -> bool:
            # DNS rebinding: a page from elsewhere that resolves to 127.0.0.1 carries its own Host.
            host = self.headers.get("Host", "")
            return host in (f"127.0.0.1:{live.port}", f"localhost:{live.port}")

        def _send(self, code: int, body: bytes | list[bytes], ctype: str, close: bool = False) -> None:
            parts = [body] if isinstance(body, bytes) else body
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(sum(len(p) for p in parts)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            if close:
                self.send_header("Connection", "close")  # sets close_connection: the request's body is not read
            self.end_headers()
            for p in parts:
                self.wfile.write(p)

        def _json(self, code: int, obj, close: bool = False) -> None:
            self._send(code, json.dumps(obj).encode(), "application/json", close)

        def _refuse(self, code: int, error: str) -> None:
            """A reply before the request's body is read: the connection closes after it, or
            the unread body would be taken for the next request (HTTP/1.1 keep-alive)."""
            self._json(code, {"error": error}, close=True)

        def _origin_ok(self) -> bool:
            # A page from another site may send requests here; the browser names it in Origin.
            origin = self.headers.get("Origin")
            return origin is None or origin in (f"http://127.0.0.1:{live.port}", f"http://localhost:{live.port}")

        def _token_ok(self) -> bool:
            token = self.headers.get("X-Knee-Token")
            if token is None:
                query = urllib.parse.parse_qs(self.path.split("?", 1)[1] if "?" in self.path else "")
                token = (query.get("token") or [""])[0]
            return hmac.compare_digest(token.encode(), live.token.encode())

        def _guard(self) -> bool:
            """The checks every request passes (False: refused, the reply sent)."""
            if not self._host_ok():
                self._refuse(403, "Host header: open the page at 127.0.0.1 or localhost")
            elif not self._origin_ok():
                self._refuse(403, "Origin: requests come only from the live view's own page")
            elif self.path.startswith("/api/") and not self._token_ok():
                self._refuse(403, "token: missing or wrong; send X-Knee-Token (or ?token=) as in the URL printed by knee-ctl run --live")
            else:
                return True
            return False

        def _has_body(self) -> bool:
            return self.headers.get("Content-Length", "0").strip() not in ("", "0") or "Transfer-Encoding" in self.headers

        def do_GET(self):
            if self._has_body():
                self.close_connection = True  # a GET's body is never read
            if not self._guard():
                return None
            path = self.path.split("?", 1)[0]
            if path in live.static:
                body, ctype = live.static[path]
                return self._send(200, body, ctype)
            if path == "/api/config":
                return self._json(200, live.config())
            if path == "/api/constraint":
                return self._json(200, live.constraint())
            if path == "/api/cut":
                return self._cut()
            if path == "/api/stream":
                return self._stream()
            return self._json(404, {"error": f"{path}: no such page"})

        def _cut(self) -> None:
            query = self.path.split("?", 1)[1] if "?" in self.path else ""
            start = 0
            for item in query.split("&"):
                key, _, value = item.partition("=")
                if key == "from":
                    try:
                        start = int(value)
                    except ValueError:
                        start = -1
            try:
                body = live.frames.cut.body(start)
            except ValueError:
                return self._json(400, {"error": f"from={start}: give a point index from 0 to {len(live.frames.cut)}"})
            return self._send(200, body, "application/json")

        def _stream(self) -> None:
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-store")
            self.send_header("Connection", "close")
            self.end_headers()
            self.close_connection = True
            seen = -1
            live.frames.viewer(+1)
            try:
                while not live.stopping:
                    seen, frame = live.frames.wait_next(seen, 1.0)
                    if frame is None:
                        self.wfile.write(b": waiting for the target\n\n")
                    else:
                        self.wfile.write(b"data: " + frame + b"\n\n")
                    self.wfile.flush()
            except (BrokenPipeError, ConnectionResetError, OSError):
                return
            finally:
                live.frames.viewer(-1)

        def do_POST(self):
            if not self._guard():
                return None
            if "X-Knee-Token" not in self.headers:  # an action's token comes in its header, not in a link
                return self._refuse(403, "X-Knee-Token: missing; use the page at the URL printed by knee-ctl run --live")
            if not self.headers.get("Content-Type", "").startswith("application/json"):
                return self._refuse(415, "Content-Type: send application/json")
            if "Transfer-Encoding" in self.headers:
                return self._refuse(411, "Transfer-Encoding: not accepted; send the body with a Content-Length")
            try:
                n = int(self.headers.get("Content-Length", "0"))
            except ValueError:
                n = -1
            if not 0 < n <= MAX_BODY:
                return self._refuse(400, f"Content-Length: give a JSON body of 1 to {MAX_BODY} bytes")
            try:
                raw = self.rfile.read(n)
            except TimeoutError:
                return self._refuse(408, f"body: fewer than the {n} bytes of Content-Length came within {inputs.LIVE_IDLE_TIMEOUT_S:g} s")
            if len(raw) < n:
                return self._refuse(400, f"body: {len(raw)} of the {n} bytes of Content-Length came")
            try:
                inputs.json_depth(raw, inputs.LIVE_JSON_MAX_DEPTH, "body")
                body = json.loads(raw)
            except inputs.InputError as e:
                return self._json(400, {"error": str(e)})
            except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as e:
                return self._json(400, {"error": f"body: not valid JSON ({inputs.one_line(str(e), 120)})"})
            if not isinstance(body, dict):
                return self._json(400, {"error": "body: give a JSON object"})
            path = self.path.split("?", 1)[0]
            if path == "/api/hand":
                return self._json(*live.set_hand(body))
            if path == "/api/constraint":
                return self._json(*live.set_constraint(body))
            return self._json(404, {"error": f"{path}: no such action"})

    return Handler
