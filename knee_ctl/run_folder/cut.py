"""The cut against the plan (thesis 7.5: the cut "compared to the computer design"): the
workpiece's grid at the start and at the end of a run, measured against the region the cutter
may enter.

**The plan.** The constraint bounds the cutter's point (the thesis's convention: its shapes are
defined for the cutter's centre, and its 40 mm groove cuts 45 mm long). The cutter's solid S
about its point reaches beyond it, so the region the cutter may enter is the constraint C grown
by S, the Minkowski sum A = C ⊕ S: the **cutter compensation** (:class:`Compensation`), named
by the cutter:

- ``ball``: S is the ball of radius R about the point; A is C grown by R in every direction,
  and a point's distance past the plan is d = pen − R (pen: the constraint's exact distance,
  ``penetration_many``);
- ``end-mill``: S is the flat-ended cylinder of radius R from the point up the flute length L;
  A is C grown by R sideways, not at all below (the flat end is the point's height) and by L
  above: d(p) = min over s in S of pen⁺(p − s).

**What is measured** (voxel counts × voxel volume; the grid is the simulated rig's):

- ``removed``: material at the start, empty at the end;
- ``planned``: material at the start inside A; ``coverage``: the share of it removed;
- ``overcut_mm3``: removed outside A; ``undercut_mm3``: planned and left;
- the cut surface: every face between a removed voxel and one still holding material. Its
  distance past the plan, d⁺ = max(d, 0) at each face's centre, gives ``overcut_max_mm``,
  ``overcut_rms_mm`` and ``overcut_p95_mm`` over the whole surface. The surface is known to
  half a voxel (the cutter empties the voxels whose centres it covers), so a cut that follows
  the plan exactly reads up to h/2.

**How, in bounded time.** The constraint's distance is evaluated on a lattice every
``LATTICE_M`` (2 voxels at 0.2 mm), only where it decides anything: blocks of the lattice
whose centre lies deeper inside C, or farther outside it, than the block's size plus the
cutter's reach are given their Lipschitz bound instead (the distance changes by at most the
distance moved), unless cut-surface faces lie within the cutter's reach of them. The lattice
is interpolated (trilinearly) to the voxels and faces; the end mill's sum takes the minimum
down each lattice column over L, then over 49 samples of its flat end's disc at the faces, and
a disc dilation (a distance transform per layer) of the voxels for the region A.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from knee_ctl.constraint import Constraint

#: The lattice's spacing on which the constraint's distance is evaluated, m (a whole number of
#: voxels, at least one).
LATTICE_M = 0.4e-3
#: Lattice nodes per block edge for the pruning.
BLOCK = 8
#: The disc samples of the end mill's flat end: (ring radius as a share of R, samples on it).
DISC_RINGS = ((0.0, 1), (1 / 3, 8), (2 / 3, 16), (1.0, 24))


@dataclass(frozen=True)
class Grid:
    """A workpiece's voxels: material codes (nx, ny, nz), 0 empty; voxel (i, j, k) is the cube
    from origin + (i, j, k) h."""

    materials: np.ndarray
    origin_m: np.ndarray
    voxel_m: float

    @classmethod
    def of(cls, d: dict[str, Any]) -> Grid:
        """From the binding's workpiece dict (or workpiece.npz's arrays)."""
        return cls(np.asarray(d["materials"], dtype=np.uint8), np.asarray(d["origin_m"], dtype=float).reshape(3), float(np.asarray(d["voxel_m"])))

    def centres(self, idx: np.ndarray) -> np.ndarray:
        """Base-frame centres of voxels at (n, 3) integer (or half-integer) indices, m."""
        out: np.ndarray = self.origin_m + (idx + 0.5) * self.voxel_m
        return out


@dataclass(frozen=True)
class Compensation:
    """The cutter compensation: the cutter's solid about the point the constraint bounds.
    `kind` ``ball`` (radius R), ``end-mill`` (radius R, flute length L above its flat end), or
    ``none`` (the constraint is itself the plan's surface)."""

    kind: str
    radius_m: float = 0.0
    length_m: float = 0.0

    @classmethod
    def for_cutter(cls, cutter: Any) -> Compensation:
        """From the resolved cutter (``EndMillConfig`` or ``BallConfig``)."""
        if getattr(cutter, "flute_length_m", None) is not None:
            return cls("end-mill", 0.5 * cutter.diameter_m, cutter.flute_length_m)
        return cls("ball", 0.5 * cutter.diameter_m)

    @property
    def below_m(self) -> float:
        return self.radius_m if self.kind == "ball" else 0.0

    @property
    def above_m(self) -> float:
        return {"ball": self.radius_m, "end-mill": self.length_m}.get(self.kind, 0.0)

    @property
    def reach_m(self) -> float:
        """How far from the point the solid reaches at most."""
        return math.hypot(self.radius_m, self.length_m) if self.kind == "end-mill" else self.radius_m


def disc_offsets(radius_m: float) -> np.ndarray:
    """The flat end's samples: (n, 3) horizontal offsets in the disc of `radius_m`."""
    out = []
    for share, n in DISC_RINGS:
        a = np.arange(n) * 2 * math.pi / n
        out.append(np.column_stack((share * radius_m * np.cos(a), share * radius_m * np.sin(a), np.zeros(n))))
    return np.vstack(out)


class _Lattice:
    """The constraint's distance on a lattice of spacing `m` voxels over the index box [lo, hi)
    (voxel indices, the lattice's nodes at voxel centres lo + a m)."""

    def __init__(self, grid: Grid, lo: np.ndarray, hi: np.ndarray, m: int):
        self.grid, self.m = grid, m
        self.lo = lo
        self.shape = tuple(int(x) for x in (hi - lo + m - 1) // m + 1)
        self.spacing = m * grid.voxel_m
        self.origin = grid.centres(lo.astype(float))  # node (0, 0, 0)

    def nodes(self, a: np.ndarray) -> np.ndarray:
        """Base-frame positions of nodes at (n, 3) lattice indices."""
        out: np.ndarray = self.origin + a * self.spacing
        return out

    def evaluate(self, constraint: Constraint, band: tuple[float, float], keep: np.ndarray, field: np.ndarray | None = None, done: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The distance at every node, exact where it decides something: in the blocks whose
        range of values (their centre's, ± their size) meets `band` (low, high), found in two
        steps (blocks of BLOCK nodes, then of 2), and in the blocks flagged in `keep` (a mask of
        blocks of BLOCK). Elsewhere the Lipschitz bound from the smallest block's centre (the
        distance moves by at most the distance moved): an upper bound below the band, a lower
        bound above it. With `field` and `done` (a node mask of exact values), only what is new
        is evaluated. Returns the field and the mask of exact nodes."""
        if field is None or done is None:
            field, done = np.empty(self.shape), np.zeros(self.shape, dtype=bool)
            todo = self._bound(constraint, field, BLOCK, np.ones(self.shape, dtype=bool), band)
            todo = self._bound(constraint, field, 2, todo, band)
        else:
            todo = np.zeros(self.shape, dtype=bool)
        todo |= self._block_mask(keep)
        todo &= ~done
        if todo.any():
            where = np.nonzero(todo)
            field[where] = constraint.penetration_many(self.nodes(np.column_stack(where).astype(float)))
            self.evaluations += int(todo.sum())
        return field, done | todo

    evaluations = 0

    def _block_mask(self, keep: np.ndarray) -> np.ndarray:
        """A mask of blocks of BLOCK nodes as a node mask."""
        return _expand(keep, BLOCK, self.shape)

    def _bound(self, constraint: Constraint, field: np.ndarray, size: int, among: np.ndarray, band: tuple[float, float]) -> np.ndarray:
        """Evaluates the centres of the blocks of `size` nodes that hold nodes of `among`, writes
        their bound at those nodes, and returns the nodes of the blocks whose range meets `band`."""
        n = np.array(self.shape)
        nb = (n + size - 1) // size
        first = [np.arange(k) * size for k in nb]
        last = [np.minimum(f + size, k) - 1 for f, k in zip(first, n, strict=True)]
        centre = [(f + g) / 2.0 for f, g in zip(first, last, strict=True)]
        half = [(g - f) / 2.0 * self.spacing for f, g in zip(first, last, strict=True)]
        # The blocks holding nodes of `among`: padded to whole blocks and reduced over each.
        padded = np.zeros(nb * size, dtype=bool)
        padded[: n[0], : n[1], : n[2]] = among
        blocks = padded.reshape(nb[0], size, nb[1], size, nb[2], size).any(axis=(1, 3, 5))
        bi = np.nonzero(blocks)
        c = np.column_stack([centre[a][bi[a]] for a in range(3)])
        rho = np.sqrt(sum(half[a][bi[a]] ** 2 for a in range(3)))
        pen_c = np.full(nb, np.nan)
        pen_c[bi] = constraint.penetration_many(self.nodes(c))
        self.evaluations += len(c)
        straddle = np.zeros(nb, dtype=bool)
        straddle[bi] = (pen_c[bi] + rho >= band[0]) & (pen_c[bi] - rho <= band[1])
        # The bound at the nodes of `among`: the centre's value, plus the distance from it below
        # the band, less it above. The squared offsets along each axis, summed per node.
        sq = [((np.arange(n[a]) - centre[a][np.arange(n[a]) // size]) * self.spacing) ** 2 for a in range(3)]
        if among.all():
            # In place, a pass or two each over the lattice: pc + dist below, pc + (−dist) above.
            dist = np.sqrt(sq[0][:, None, None] + sq[1][None, :, None] + sq[2][None, None, :])
            dist *= _expand(np.where(pen_c < band[0], 1.0, -1.0), size, self.shape)
            field[...] = _expand(pen_c, size, self.shape)
            field += dist
            return _expand(straddle, size, self.shape)
        idx = np.nonzero(among)
        b = tuple(i // size for i in idx)
        dist = np.sqrt(sq[0][idx[0]] + sq[1][idx[1]] + sq[2][idx[2]])
        pc = pen_c[b]
        field[idx] = np.where(pc < band[0], pc + dist, pc - dist)
        out = np.zeros(self.shape, dtype=bool)
        meets = straddle[b]
        out[tuple(i[meets] for i in idx)] = True
        return out

    def block_of_points(self, p: np.ndarray) -> np.ndarray:
        """The block index (flat) of base-frame points (n, 3)."""
        a = np.clip(np.floor((p - self.origin) / self.spacing).astype(int), 0, np.array(self.shape) - 1)
        blocks = (np.array(self.shape) + BLOCK - 1) // BLOCK
        b = a // BLOCK
        out: np.ndarray = (b[:, 0] * blocks[1] + b[:, 1]) * blocks[2] + b[:, 2]
        return out

    def interpolate(self, field: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Trilinear interpolation of a node field at base-frame points (n, 3) (clamped to the lattice)."""
        n = np.array(self.shape)
        f = np.clip((p - self.origin) / self.spacing, 0.0, n - 1)
        i = np.minimum(f.astype(np.intp), np.maximum(n - 2, 0))
        t = f - i
        # The eight corners through the flat array (an axis of one node has no second corner).
        step = np.array([n[1] * n[2], n[2], 1]) * (n > 1)
        flat = np.ascontiguousarray(field).ravel()
        base = i @ step
        c = [flat[base + dx * step[0] + dy * step[1] + dz * step[2]] for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)]
        tx, ty, tz = t[:, 0], t[:, 1], t[:, 2]
        cz = [c[2 * j] * (1 - tz) + c[2 * j + 1] * tz for j in range(4)]
        cy = [cz[0] * (1 - ty) + cz[1] * ty, cz[2] * (1 - ty) + cz[3] * ty]
        out: np.ndarray = cy[0] * (1 - tx) + cy[1] * tx
        return out

    def upsample(self, field: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """The node field at every voxel centre of the index box [lo, hi) (separable linear
        interpolation along each axis), float32."""
        out = field.astype(np.float32)
        for axis in range(3):
            v = np.arange(lo[axis], hi[axis]) - self.lo[axis]
            f = np.clip(v / self.m, 0.0, self.shape[axis] - 1)
            i0 = np.minimum(np.floor(f).astype(int), max(self.shape[axis] - 2, 0))
            i1 = np.minimum(i0 + 1, self.shape[axis] - 1)
            w = (f - i0).astype(np.float32)
            shape = [1, 1, 1]
            shape[axis] = len(v)
            w = w.reshape(shape)
            out = np.take(out, i0, axis=axis) * (1 - w) + np.take(out, i1, axis=axis) * w
        return out


def _expand(blocks: np.ndarray, size: int, shape: tuple[int, ...]) -> np.ndarray:
    """A per-block array as a per-node one: each block's value at its `size`³ nodes."""
    nb = blocks.shape
    out = np.empty((nb[0], size, nb[1], size, nb[2], size), dtype=blocks.dtype)
    out[...] = blocks[:, None, :, None, :, None]
    return out.reshape(nb[0] * size, nb[1] * size, nb[2] * size)[: shape[0], : shape[1], : shape[2]]


def _bbox(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The index box [lo, hi) of a boolean array's True entries, or None."""
    # Two passes over the array: its columns' extent in x and y, and its layers' in z.
    xy: np.ndarray = np.any(mask, axis=2)
    if not xy.any():
        return None
    lo, hi = [], []
    for idx in (np.nonzero(xy.any(axis=1))[0], np.nonzero(xy.any(axis=0))[0], np.nonzero(mask.any(axis=(0, 1)))[0]):
        lo.append(idx[0])
        hi.append(idx[-1] + 1)
    return np.array(lo), np.array(hi)


def _down_min(pen: np.ndarray, steps: int) -> np.ndarray:
    """The minimum of a node field down each column over `steps` nodes: the end mill's flutes
    above its point reach material that far above C."""
    if steps < 1:
        return pen
    # Over [k − steps, k]: a window of steps + 1 nodes, shifted to end at k.
    out: np.ndarray = ndimage.minimum_filter1d(pen, size=steps + 1, axis=2, origin=steps // 2, mode="nearest")
    return out


def _reach(lat: _Lattice, pen: np.ndarray, comp: Compensation) -> np.ndarray:
    """The field the faces and the region are read from: for the end mill, the flutes' reach of
    C (the minimum of pen down each column over L); pen for the others."""
    return _down_min(pen, math.ceil(comp.length_m / lat.spacing)) if comp.kind == "end-mill" else pen


def _past(lat: _Lattice, e: np.ndarray, faces: np.ndarray, comp: Compensation) -> np.ndarray:
    """The distance past the plan at the faces (m), from `e` (:func:`_reach`): pen − R for the
    ball; for the end mill the least of the flutes' reach of C over the flat end's disc; pen
    for none."""
    if comp.kind == "ball":
        out: np.ndarray = lat.interpolate(e, faces) - comp.radius_m
        return out
    if comp.kind != "end-mill":
        return lat.interpolate(e, faces)
    # The disc's centre first: where it reads 0 or less, so does the least over the disc, and
    # the face lies within the plan (d⁺ = 0) whatever the other samples read.
    offsets = disc_offsets(comp.radius_m)
    d = lat.interpolate(e, faces - offsets[0])
    out_of = np.nonzero(d > 0.0)[0]
    p = faces[out_of]
    for o in offsets[1:]:
        d[out_of] = np.minimum(d[out_of], lat.interpolate(e, p - o))
    return d


def _grow(mask: np.ndarray, side: int, down: int) -> np.ndarray:
    """`mask` (blocks) with every block within `side` of a flagged one sideways and above, and
    within `down` below it, flagged too."""
    out = mask.copy()
    n = mask.shape
    for ox in range(-side, side + 1):
        for oy in range(-side, side + 1):
            for oz in range(-side, down + 1):
                # out[q] |= mask[q + (ox, oy, oz)]: q lies below the flagged block by oz.
                src = tuple(slice(max(o, 0), n[a] + min(o, 0)) for a, o in enumerate((ox, oy, oz)))
                dst = tuple(slice(max(-o, 0), n[a] - max(o, 0)) for a, o in enumerate((ox, oy, oz)))
                if all(sl.stop > sl.start for sl in src):
                    out[dst] |= mask[src]
    return out


def _faces(removed: np.ndarray, left: np.ndarray) -> np.ndarray:
    """The cut surface: half-integer voxel indices (n, 3) of the face centres between a removed
    voxel and one still holding material."""
    out = []
    for axis in range(3):
        a = [slice(None)] * 3
        b = [slice(None)] * 3
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        pair = (removed[tuple(a)] & left[tuple(b)]) | (left[tuple(a)] & removed[tuple(b)])
        idx = np.argwhere(pair).astype(float)
        idx[:, axis] += 0.5
        out.append(idx)
    return np.vstack(out) if out else np.zeros((0, 3))


def lattice_for(spec: dict[str, Any]) -> float:
    """The lattice's spacing for a constraint's SI description: LATTICE_M, and at most a quarter
    of a groove's width (a trajectory's tube is as thin as its width: the lattice must see its
    inside)."""
    width = spec.get("width_m") if spec.get("type") == "trajectory" else None
    return min(LATTICE_M, width / 4) if width else LATTICE_M


def measure_cut(initial: Grid, final: Grid, constraint: Constraint, compensation: Compensation, lattice_m: float = LATTICE_M, faces_out: dict[str, np.ndarray] | None = None) -> dict[str, Any]:
    """The cut of a run: `initial` and `final` are the workpiece's grid at its start and end,
    `constraint` the one the cutter's point obeyed, `compensation` the cutter's solid about it,
    `lattice_m` the spacing at which its distance is evaluated (rounded to whole voxels, at
    least one, never coarser than it). Returns the ``cut`` figures (mm, mm³) and, under ``measure``, how it was
    measured. With `faces_out`, the cut surface's face centres (``points_m``, (n, 3)) and their
    signed distance past the plan (``past_m``) are put in it (for the exported mesh)."""
    if initial.materials.shape != final.materials.shape or not np.allclose(initial.origin_m, final.origin_m) or initial.voxel_m != final.voxel_m:
        raise ValueError("the initial and final workpiece grids differ in shape, origin or voxel size")
    h = initial.voxel_m
    dims = np.array(initial.materials.shape)
    # The whole grid is read once here (tens of MB); the rest works on the crop around the cut.
    removed = (initial.materials != 0) & (final.materials == 0)
    voxel_mm3 = (h * 1e3) ** 3
    # What A can reach: the constraint's monitored cylinder grown by the cutter, within the grid and the material.
    reg = constraint.monitor_region()
    c, r = np.array(reg["centre_m"], dtype=float), float(reg["radius_m"])
    grow = compensation.radius_m + 2 * h
    box_lo = np.array([c[0] - r - grow, c[1] - r - grow, reg["z_min_m"] - compensation.below_m - 2 * h])
    box_hi = np.array([c[0] + r + grow, c[1] + r + grow, reg["z_max_m"] + compensation.above_m + 2 * h])
    lo = np.clip(np.floor((box_lo - initial.origin_m) / h).astype(int), 0, dims)
    hi = np.clip(np.ceil((box_hi - initial.origin_m) / h).astype(int), 0, dims)
    boxes = []
    if np.all(hi > lo):
        inner = _bbox(initial.materials[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] != 0)
        if inner is not None:
            boxes.append((lo + inner[0], lo + inner[1]))
    cut_box = _bbox(removed)
    if cut_box is not None:
        boxes.append(cut_box)
    result: dict[str, Any] = {"removed_mm3": round(float(np.count_nonzero(removed)) * voxel_mm3, 3)}
    if not boxes:
        return {**result, "planned_mm3": 0.0, "coverage": None, "overcut_max_mm": 0.0, "overcut_rms_mm": 0.0, "overcut_p95_mm": 0.0, "overcut_mm3": 0.0, "undercut_mm3": 0.0, "cut_surface_mm2": 0.0}
    lo = np.maximum(np.min([b[0] for b in boxes], axis=0) - 1, 0)  # a voxel more: the cut surface's far side
    hi = np.minimum(np.max([b[1] for b in boxes], axis=0) + 1, dims)
    crop = tuple(slice(int(lo[a]), int(hi[a])) for a in range(3))
    was_c, now_c, removed_c = initial.materials[crop] != 0, final.materials[crop] != 0, removed[crop]
    faces = initial.centres(_faces(removed_c, now_c) + lo)

    # The lattice over the crop, reaching beyond it by the cutter (the faces' samples) and two nodes.
    m = max(1, math.floor(lattice_m / h + 1e-9))  # never coarser than lattice_m
    side = math.ceil(compensation.radius_m / h) + 2 * m
    below = math.ceil((compensation.length_m if compensation.kind == "end-mill" else compensation.below_m) / h) + 2 * m
    lat = _Lattice(initial, lo - np.array([side, side, below]), hi + np.array([side, side, 2 * m]), m)
    # Exact from inside C to where the plan's surface lies and a little beyond: a face within
    # the band reads exact values (the end mill's disc samples reach R from C's surface).
    sp = lat.spacing
    band = (compensation.radius_m - sp, compensation.radius_m + 2 * sp) if compensation.kind == "ball" else (-sp, (compensation.radius_m if compensation.kind == "end-mill" else 0.0) + 2 * sp)
    nb = (np.array(lat.shape) + BLOCK - 1) // BLOCK
    pen, done = lat.evaluate(constraint, band, np.zeros(nb, dtype=bool))
    e = _reach(lat, pen, compensation)
    d_faces = _past(lat, e, faces, compensation)
    # A face farther past the plan than the band reaches may read a bound: its neighbourhood,
    # as far as the cutter reaches from it, is made exact and it is read again.
    far = d_faces > band[1] - band[0] - 3 * sp if compensation.kind == "end-mill" else d_faces > sp
    if far.any():
        keep = np.zeros(nb, dtype=bool)
        keep.reshape(-1)[np.unique(lat.block_of_points(faces[far]))] = True
        keep = _grow(keep, math.ceil((compensation.radius_m + lat.spacing) / (BLOCK * lat.spacing)) + 1, math.ceil((compensation.reach_m + lat.spacing) / (BLOCK * lat.spacing)) + 1)
        pen, done = lat.evaluate(constraint, band, keep, pen, done)
        e = _reach(lat, pen, compensation)
        d_faces[far] = _past(lat, e, faces[far], compensation)

    # The region the cutter may enter, at the voxels.
    if compensation.kind == "end-mill":
        # The disc sideways: in each layer, within R of the flutes' reach of C.
        pad = np.array([math.ceil(compensation.radius_m / h) + 1] * 2 + [0])
        e_vox = lat.upsample(e, lo - pad, hi + pad)
        # Layer by layer, each layer contiguous (z first): k is the grid's fastest axis.
        e_k = np.ascontiguousarray(np.moveaxis(e_vox, 2, 0))
        chimney = e_k <= 0.0
        inside_k = np.zeros(chimney.shape, dtype=bool)
        previous: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        for k in range(chimney.shape[0]):
            layer = chimney[k]
            if layer.all():
                inside_k[k] = True
            elif layer.any():
                # From the nearest voxel within the flutes' reach of C, less its depth inside: the
                # distance to that reach's surface, not to the voxel's centre. A layer like the
                # last (a prism's walls) has the same distances and nearest voxels.
                if previous is None or not np.array_equal(previous[0], layer):
                    dist, (ni, nj) = ndimage.distance_transform_edt(~layer, sampling=h, return_indices=True)
                    previous = (layer, dist, ni, nj)
                _, dist, ni, nj = previous
                inside_k[k] = dist + e_k[k][ni, nj] <= compensation.radius_m
        inside_p = np.moveaxis(inside_k, 0, 2)
        inside = inside_p[pad[0] : pad[0] + (hi - lo)[0], pad[1] : pad[1] + (hi - lo)[1], :]
    else:
        inside = lat.upsample(e, lo, hi) <= (compensation.radius_m if compensation.kind == "ball" else 0.0)

    if faces_out is not None:
        faces_out.update(points_m=faces, past_m=d_faces)
    planned = was_c & inside
    hit = removed_c & inside
    d_plus = np.maximum(d_faces, 0.0) * 1e3
    n_planned = int(planned.sum())
    return {
        **result,
        "planned_mm3": round(n_planned * voxel_mm3, 3),
        "coverage": round(int(hit.sum()) / n_planned, 4) if n_planned else None,
        "overcut_max_mm": round(float(d_plus.max()), 4) if len(d_plus) else 0.0,
        "overcut_rms_mm": round(float(np.sqrt(np.mean(d_plus**2))), 4) if len(d_plus) else 0.0,
        "overcut_p95_mm": round(float(np.percentile(d_plus, 95)), 4) if len(d_plus) else 0.0,
        "overcut_mm3": round(int((removed_c & ~inside).sum()) * voxel_mm3, 3),
        "undercut_mm3": round(int((planned & now_c).sum()) * voxel_mm3, 3),
        "cut_surface_mm2": round(len(faces) * (h * 1e3) ** 2, 2),
        "measure": {
            "compensation": compensation.kind,
            "cutter_radius_mm": round(compensation.radius_m * 1e3, 4),
            "flute_length_mm": round(compensation.length_m * 1e3, 4),
            "voxel_mm": round(h * 1e3, 4),
            "lattice_mm": round(lat.spacing * 1e3, 4),
            "distance_evaluations": lat.evaluations,
        },
    }
