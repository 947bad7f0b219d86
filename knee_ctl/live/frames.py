"""The live view's frames: the newest host cycle the DPM pump left in the feed, built into one
JSON frame for every page at FRAME_HZ, and the cut region (the cutter's path with the spindle
on, or with the material model's workpiece the material really removed, as Fig. 7.34 draws it).
Only the frame builder's thread adds to them; the HTTP threads read."""

from __future__ import annotations

import json
import math
import threading
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from knee_ctl import _native
from knee_ctl.arm.kinematics import Arm
from knee_ctl.config.resolved import Resolved, encode_json
from knee_ctl.live.feed import LiveFeed
from knee_ctl.live.hand_relay import HandRelay
from knee_ctl.wire.messages import COL, STATE, StateView

FRAME_HZ = 50.0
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


class CutRegion:
    """The region already cut: a point every CUT_STEP_M along the cutter's path while the
    spindle runs, the path being the host cycles' states joined by straight segments (so the
    spacing holds at any speed). Only the frame builder adds; each point is JSON-encoded once,
    as it is added, and every CUT_BLOCK of them joined once, so that serving the region is a
    few slices and short joins whatever its size (no long hold of the GIL per request)."""

    def __init__(self) -> None:
        self.points: list[list[float]] = []
        self.encoded: list[bytes] = []
        self.blocks: list[bytes] = []  # blocks[k]: b",".join(encoded[k*CUT_BLOCK:(k+1)*CUT_BLOCK])
        self._prev: tuple[float, float, float] | None = None  # the last sample, while the spindle runs
        self._carry = 0.0  # path travelled since the last point kept, m

    def __len__(self) -> int:
        return len(self.encoded)

    def _add(self, p: Sequence[float]) -> None:
        pt = [round(float(v), 6) for v in p]
        self.points.append(pt)
        self.encoded.append(json.dumps(pt, separators=(",", ":")).encode())
        n = len(self.encoded)
        if n % CUT_BLOCK == 0:
            self.blocks.append(b",".join(self.encoded[n - CUT_BLOCK : n]))

    def add_cells(self, cells: Iterable[Sequence[float]]) -> None:
        """Cells of the material removed, [x, y, depth] (m); a cell comes again as it deepens."""
        for c in cells:
            if len(self.encoded) >= CUT_MAX_POINTS:
                return
            self._add(c)

    def add_samples(self, xyz: Iterable[Sequence[float]], on: Iterable[bool]) -> None:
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


class RemovedRegion:
    """The cut region as Fig. 7.34 draws it, from the material really removed: the target's
    ``workpiece`` samples (whole 8³ blocks) against the grid as the run started, and per cell of
    about CUT_CELL_M in the XY plane (a whole number of voxels) the depth reached below the
    workpiece's top there at the start: the bottom of the lowest removed voxel."""

    def __init__(self, materials: np.ndarray, origin_m: Sequence[float] | np.ndarray, voxel_m: float) -> None:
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

    def apply(self, sample: dict[str, Any]) -> list[list[float]]:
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


class Frames:
    """The frame builder: the newest cycle → one JSON frame, and the cut region."""

    def __init__(self, feed: LiveFeed, arm: Arm, hand: HandRelay, removed: RemovedRegion | None = None) -> None:
        self.feed, self.arm, self.hand = feed, arm, hand
        self.cut = CutRegion()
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


def removed_region(resolved: Resolved) -> RemovedRegion | None:
    """The material model's workpiece as the run starts (None for eq. 6.18's cutting)."""
    cutting_json = encode_json(resolved.cutting)
    if json.loads(cutting_json).get("model") != "material":
        return None
    w = _native.workpiece_initial(cutting_json)
    return RemovedRegion(w["materials"], w["origin_m"], float(w["voxel_m"]))
