"""A constraint from a triangle mesh (STL, OBJ, PLY) through a signed-distance table: the 3D
counterpart of the polar table of 5.1.1. All the work is done at load: the mesh is checked,
then the exact signed distance is sampled on a two-level grid over the mesh's box plus the
monitor margin — coarse bricks everywhere, fine nodes only in the bricks that the band near
the surface reaches (a narrow band) — and the table is cached on disk. The host's query is a
trilinear interpolation in one cell: zone, signed distance, outward normal from the gradient,
nearest boundary point (p − φ n).

`side = "inside"`: the region to cut is the mesh's inside (φ = the mesh's signed distance, < 0
inside); `"outside"`: the region kept free is the mesh itself (φ = −signed distance).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from knee_ctl.constraint.base import ZONE_BOUNDARY, ZONE_INNER, MonitorRegion, Query, contour, region, zones_from_phi
from knee_ctl.constraint.polar_table import GeometryError

#: At most this many faces (a planning export is 10⁴–10⁵; the table's build grows with area).
MAX_FACES = 1_000_000
#: At most this large across (m): more is beyond the arm's reach, or a mesh in the wrong units.
MAX_SIZE_M = 0.4
#: The fine grid's step (m) and the cells per brick edge: the coarse step is their product.
FINE_STEP_M = 1.25e-4
BRICK = 4
#: The accurate band: fine nodes wherever the surface is within this (m), or within zone II
#: and half a millimetre.
BAND_M = 2e-3
TABLE_VERSION = 1
SUFFIXES = (".stl", ".obj", ".ply")


def cache_dir() -> Path:
    """The table cache: $KNEE_CTL_CACHE_DIR, else the user's cache directory."""
    env = os.environ.get("KNEE_CTL_CACHE_DIR")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("knee-ctl")) / "mesh-sdf"


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def load_mesh(path: Path, scale_to_m: float, what: str = "constraint") -> Any:
    """The mesh in metres, checked: readable, bounded in faces and size, watertight,
    consistently oriented, outward-facing. A fault is refused in one line naming it."""
    import trimesh

    name = f"{what}.file = {str(path)!r}"
    if path.suffix.lower() not in SUFFIXES:
        raise GeometryError(f"{name}: not an STL, OBJ or PLY file (by its suffix); export the mesh as one of them")
    try:
        size = path.stat().st_size
    except OSError as e:
        raise GeometryError(f"{name}: cannot be read ({e.strerror}); check the path") from None
    if size > 200 * MAX_FACES:  # a binary STL is 50 bytes a face; PLY and OBJ are near
        raise GeometryError(f"{name}: {size / 1e6:.0f} MB is too large a mesh (at most {MAX_FACES:,} faces); simplify it")
    try:
        mesh = trimesh.load_mesh(str(path), process=True)
    except Exception as e:
        raise GeometryError(f"{name}: not a readable mesh ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else 'no detail'}); export it again as STL, OBJ or PLY") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise GeometryError(f"{name}: not a readable mesh (it holds no triangles); export the solid as an STL, OBJ or PLY triangle mesh")
    if len(mesh.faces) > MAX_FACES:
        raise GeometryError(f"{name}: too many faces ({len(mesh.faces):,}, at most {MAX_FACES:,}); simplify the mesh")
    mesh.apply_scale(scale_to_m)  # type: ignore[no-untyped-call]
    if not np.all(np.isfinite(mesh.vertices)):
        raise GeometryError(f"{name}: has vertices that are not finite numbers; export it again")
    across = float(np.max(mesh.extents))
    if across > MAX_SIZE_M:
        raise GeometryError(f"{name}: {across * 1e3:.0f} mm across, larger than {MAX_SIZE_M * 1e3:.0f} mm; check `units` or use a smaller mesh")
    open_edges = len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1))  # type: ignore[no-untyped-call]
    if open_edges or not mesh.is_watertight:
        raise GeometryError(f"{name}: has holes ({open_edges} open edges), it is not watertight; close the surface in the planning software")
    if not mesh.is_winding_consistent:
        raise GeometryError(f"{name}: is not consistently oriented (neighbouring faces wind opposite ways); fix the normals in the planning software")
    if mesh.volume <= 0.0:
        raise GeometryError(f"{name}: is inside out (its normals point inward, volume {mesh.volume * 1e9:.0f} mm³); flip its faces")
    return mesh


def _exact(vertices: np.ndarray, faces: np.ndarray, pts: np.ndarray, bound: float = math.inf) -> np.ndarray:
    """The exact signed distance (m, < 0 inside) of points to the mesh, libigl's AABB tree with
    the angle-weighted pseudonormal sign; beyond ±bound the value is clamped there."""
    import igl

    out = np.empty(len(pts))
    sign = igl.SignedDistanceType.SIGNED_DISTANCE_TYPE_PSEUDONORMAL
    for s in range(0, len(pts), 1 << 22):
        out[s : s + (1 << 22)] = igl.signed_distance(np.ascontiguousarray(pts[s : s + (1 << 22)]), vertices, faces, sign_type=sign, lower_bound=-bound, upper_bound=bound)[0]
    return out


def exact_signed_distance(mesh: Any, pts: np.ndarray) -> np.ndarray:
    """The exact signed distance of (n, 3) points to a loaded mesh (m, < 0 inside)."""
    return _exact(np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64), np.asarray(pts, dtype=float))


@dataclass(frozen=True)
class SdfTable:
    """The two-level table. Coarse nodes at step H = BRICK·h over the box; bricks: the coarse
    cells near the surface, each with (BRICK+1)³ fine nodes at step h."""

    origin: np.ndarray  # (3,) the box's low corner, m
    step: float  # h, m
    brick: int  # cells per brick edge
    coarse: np.ndarray  # (nx, ny, nz) float32
    brick_of_cell: np.ndarray  # (nx-1, ny-1, nz-1) int32, -1 where the cell has no brick
    fine: np.ndarray  # (nb, brick+1, brick+1, brick+1) float32

    @property
    def coarse_step(self) -> float:
        return self.step * self.brick

    @property
    def upper(self) -> np.ndarray:
        hi: np.ndarray = self.origin + (np.array(self.coarse.shape) - 1) * self.coarse_step
        return hi

    @property
    def nbytes(self) -> int:
        return int(self.coarse.nbytes + self.brick_of_cell.nbytes + self.fine.nbytes)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"origin": self.origin, "coarse": self.coarse, "brick_of_cell": self.brick_of_cell, "fine": self.fine}


def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for k in sorted(arrays):
        h.update(k.encode())
        h.update(str(arrays[k].dtype).encode() + str(arrays[k].shape).encode())
        h.update(np.ascontiguousarray(arrays[k]).tobytes())
    return h.hexdigest()


def _check_winding(vertices: np.ndarray, faces: np.ndarray, nodes: np.ndarray, sdf: np.ndarray, step: float) -> None:
    """A self-intersecting mesh (or one of overlapping shells) is watertight and oriented and
    still encloses some points twice, or gives them a sign the winding number contradicts: test
    the coarse nodes (farther than a step from the surface) with libigl's winding number."""
    import igl

    far = np.abs(sdf) > step
    w = igl.fast_winding_number(vertices, faces, np.ascontiguousarray(nodes[far]))
    bad = (w > 1.5) | (w < -0.5) | ((w > 0.5) != (sdf[far] < 0.0))
    if np.any(bad):
        p = nodes[far][np.argmax(bad)] * 1e3
        raise GeometryError(
            f"constraint.file: the mesh self-intersects or holds overlapping shells (winding number {w[np.argmax(bad)]:.1f} near ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm); "
            "union the shells or remove the crossing in the planning software"
        )


def build_table(vertices: np.ndarray, faces: np.ndarray, lo: np.ndarray, hi: np.ndarray, band_m: float, step_m: float = FINE_STEP_M, brick: int = BRICK) -> SdfTable:
    """Samples the exact signed distance: every coarse node, then the fine nodes of each coarse
    cell the band can reach (φ is 1-Lipschitz: a cell whose corners are all farther than the
    band plus its diagonal holds no point of the band)."""
    big = step_m * brick
    n = np.maximum(np.ceil((hi - lo) / big).astype(int) + 1, 2)
    axes = [lo[i] + big * np.arange(n[i]) for i in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    coarse = _exact(vertices, faces, g).reshape(tuple(n))
    _check_winding(vertices, faces, g, coarse.reshape(-1), big)
    # A cell holds a point of the band only if its centre is within the band plus half its
    # diagonal (φ is 1-Lipschitz).
    centres = np.stack(np.meshgrid(*[a[:-1] + big / 2 for a in axes], indexing="ij"), axis=-1).reshape(-1, 3)
    reach = band_m + big * math.sqrt(3.0) / 2
    near = (np.abs(_exact(vertices, faces, centres, bound=2 * reach)) <= reach).reshape(tuple(n - 1))
    cells = np.argwhere(near)
    brick_of_cell = np.full(near.shape, -1, dtype=np.int32)
    brick_of_cell[tuple(cells.T)] = np.arange(len(cells), dtype=np.int32)
    # Neighbouring bricks share their faces' nodes: each distinct fine node is computed once.
    local = np.stack(np.meshgrid(*[np.arange(brick + 1)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    node = (cells[:, None, :] * brick + local[None]).reshape(-1, 3)
    dims = (n - 1) * brick + 1
    flat = np.ravel_multi_index(tuple(node.T), tuple(dims))
    unique, back = np.unique(flat, return_inverse=True)
    pts = lo + np.column_stack(np.unravel_index(unique, tuple(dims))) * step_m
    values = _exact(vertices, faces, pts, bound=band_m + 2 * big).astype(np.float32)
    fine = values[back].reshape(len(cells), brick + 1, brick + 1, brick + 1)
    return SdfTable(np.asarray(lo, dtype=float), step_m, brick, coarse.astype(np.float32), brick_of_cell, fine)


def _save(path: Path, table: SdfTable, key: str) -> None:
    arrays = table.arrays()
    meta = {"version": TABLE_VERSION, "key": key, "step": table.step, "brick": table.brick, "digest": _digest(arrays)}
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), **arrays)  # type: ignore[arg-type]
        os.replace(tmp, path)  # whole or not at all, for a reader in another process
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _load(path: Path, key: str, step: float, brick: int) -> SdfTable | None:
    """A cached table, or None unless every check passes: its header names this key, version and
    grid; the arrays have the types and shapes that header implies, finite values, brick
    indices in range; their digest is the header's."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            arrays = {k: z[k] for k in ("origin", "coarse", "brick_of_cell", "fine")}
    except Exception:
        return None
    if not isinstance(meta, dict) or meta.get("version") != TABLE_VERSION or meta.get("key") != key or meta.get("step") != step or meta.get("brick") != brick:
        return None
    o, c, b, f = arrays["origin"], arrays["coarse"], arrays["brick_of_cell"], arrays["fine"]
    if o.shape != (3,) or o.dtype != np.float64 or c.ndim != 3 or c.dtype != np.float32 or b.dtype != np.int32 or f.dtype != np.float32:
        return None
    if b.shape != tuple(s - 1 for s in c.shape) or f.ndim != 4 or f.shape[1:] != (brick + 1,) * 3:
        return None
    if not (np.all(np.isfinite(o)) and np.all(np.isfinite(c)) and np.all(np.isfinite(f))) or b.min(initial=-1) < -1 or b.max(initial=-1) >= len(f):
        return None
    if np.count_nonzero(b >= 0) != len(f) or meta.get("digest") != _digest(arrays):
        return None
    return SdfTable(o, step, brick, c, b, f)


def table_for(mesh: Any, mesh_sha256: str, margin_m: float, band_m: float, step_m: float = FINE_STEP_M, brick: int = BRICK, cache: Path | None = None) -> tuple[SdfTable, bool]:
    """The table of a checked mesh over its box plus `margin_m`: from the cache when a valid one
    is there (and agrees with the exact distance at sampled nodes), else built and cached.
    Returns it and whether it came from the cache."""
    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces, dtype=np.int64)
    lo, hi = v.min(axis=0) - margin_m, v.max(axis=0) + margin_m
    params = {"mesh": mesh_sha256, "scale": v[:1].tolist(), "lo": lo.tolist(), "hi": hi.tolist(), "band": band_m, "step": step_m, "brick": brick, "version": TABLE_VERSION}
    key = hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest()
    folder = cache if cache is not None else cache_dir()
    path = folder / f"{key}.npz"
    table = _load(path, key, step_m, brick) if path.exists() else None
    if table is not None and _spot_check(table, v, f):
        return table, True
    table = build_table(v, f, lo, hi, band_m, step_m, brick)
    with contextlib.suppress(OSError):  # an unwritable cache costs the next run a build, nothing else
        _save(path, table, key)
    return table, False


def _spot_check(table: SdfTable, v: np.ndarray, f: np.ndarray, count: int = 64) -> bool:
    """Sampled nodes of a cached table against the exact distance: a file that passes the
    header and digest checks but was made from another mesh fails here."""
    rng = np.random.default_rng(0)
    big = table.coarse_step
    cells = np.argwhere(table.brick_of_cell >= 0)
    if len(cells) == 0:
        return False
    pick = cells[rng.integers(0, len(cells), count)]
    ijk = rng.integers(0, table.brick + 1, (count, 3))
    pts = table.origin + pick * big + ijk * table.step
    stored = table.fine[table.brick_of_cell[tuple(pick.T)], ijk[:, 0], ijk[:, 1], ijk[:, 2]]
    exact = _exact(v, f, pts, bound=BAND_M * 10)
    near = np.abs(exact) < BAND_M
    return bool(np.all(np.abs(stored[near] - exact[near]) < 1e-6))


class MeshConstraint:
    """The protocol of base.py over an SdfTable (in the mesh's own frame; `Placed` places it)."""

    def __init__(self, mesh: Any, table: SdfTable, zone2_width_m: float, side: str, what: str = "constraint"):
        if side not in ("inside", "outside"):
            raise GeometryError(f'{what}.side = {side!r}: use "inside" (cut the mesh\'s inside) or "outside" (keep out of the mesh)')
        self.mesh = mesh
        self.table = table
        self.zone2_width_m = float(zone2_width_m)
        self.side = side
        self.sign = 1.0 if side == "inside" else -1.0
        t = table
        self._o = (float(t.origin[0]), float(t.origin[1]), float(t.origin[2]))
        self._h, self._big, self._b = float(t.step), float(t.coarse_step), int(t.brick)
        self._n = t.coarse.shape
        # Flat memoryviews: indexing one gives a Python float at list speed, without a copy.
        self._coarse = np.ascontiguousarray(t.coarse).reshape(-1).data
        self._cells = np.ascontiguousarray(t.brick_of_cell).reshape(-1).data
        self._fine = np.ascontiguousarray(t.fine).reshape(-1).data
        lo, hi = mesh.bounds
        self._lo, self._hi = t.origin, t.upper
        mid = (lo + hi) / 2
        self._region = region(mid[:2], float(np.hypot(*(hi - lo)[:2]) / 2), float(lo[2]), float(hi[2]))
        deepest = -float(np.min(t.coarse)) * self.sign if side == "inside" else math.inf
        if deepest < self.zone2_width_m:
            raise GeometryError(f"{what}: zone II ({self.zone2_width_m * 1e3:.2f} mm) is wider than the mesh allows (its deepest point is {deepest * 1e3:.2f} mm inside); make zone2_width_mm smaller")

    # -- the table's interpolation --------------------------------------------------------

    def _sdf_grad(self, x: float, y: float, z: float) -> tuple[float, float, float, float]:
        """Trilinear signed distance and its gradient at one point; outside the box, the value at
        the nearest box point plus the distance to it (the box holds the mesh: p is outside)."""
        ox, oy, oz = self._o
        nx, ny, nz = self._n
        big = self._big
        u, v, w = (x - ox) / big, (y - oy) / big, (z - oz) / big
        cu, cv, cw = min(max(u, 0.0), nx - 1.0), min(max(v, 0.0), ny - 1.0), min(max(w, 0.0), nz - 1.0)
        out = math.sqrt((u - cu) ** 2 + (v - cv) ** 2 + (w - cw) ** 2) * big
        i, j, k = min(int(cu), nx - 2), min(int(cv), ny - 2), min(int(cw), nz - 2)
        fu, fv, fw = cu - i, cv - j, cw - k
        b = self._cells[(i * (ny - 1) + j) * (nz - 1) + k]
        if b >= 0:
            m = self._b
            uu, vv, ww = fu * m, fv * m, fw * m
            ii, jj, kk = min(int(uu), m - 1), min(int(vv), m - 1), min(int(ww), m - 1)
            fu, fv, fw = uu - ii, vv - jj, ww - kk
            s = m + 1
            base = ((b * s + ii) * s + jj) * s + kk
            arr, sx, sy, h = self._fine, s * s, s, self._h
        else:
            base = (i * ny + j) * nz + k
            arr, sx, sy, h = self._coarse, ny * nz, nz, big
        c000, c001 = arr[base], arr[base + 1]
        c010, c011 = arr[base + sy], arr[base + sy + 1]
        c100, c101 = arr[base + sx], arr[base + sx + 1]
        c110, c111 = arr[base + sx + sy], arr[base + sx + sy + 1]
        c00, c01 = c000 + (c001 - c000) * fw, c010 + (c011 - c010) * fw
        c10, c11 = c100 + (c101 - c100) * fw, c110 + (c111 - c110) * fw
        c0, c1 = c00 + (c01 - c00) * fv, c10 + (c11 - c10) * fv
        d = c0 + (c1 - c0) * fu
        gx = (c1 - c0) / h
        gy = ((c01 - c00) * (1.0 - fu) + (c11 - c10) * fu) / h
        e0 = (c001 - c000) * (1.0 - fv) + (c011 - c010) * fv
        e1 = (c101 - c100) * (1.0 - fv) + (c111 - c110) * fv
        gz = (e0 * (1.0 - fu) + e1 * fu) / h
        if out > 0.0:
            px, py, pz = ox + cu * big, oy + cv * big, oz + cw * big
            return d + out, (x - px) / out, (y - py) / out, (z - pz) / out
        return d, gx, gy, gz

    def sdf_many(self, xyz: np.ndarray) -> np.ndarray:
        """The table's signed distance to the mesh (< 0 inside) at (n, 3) points, vectorised."""
        p = np.asarray(xyz, dtype=float).reshape(-1, 3)
        t = self.table
        n = np.array(t.coarse.shape)
        q = (p - t.origin) / t.coarse_step
        c = np.clip(q, 0.0, n - 1.0)
        out = np.linalg.norm(q - c, axis=1) * t.coarse_step
        ijk = np.minimum(c.astype(int), n - 2)
        f = c - ijk
        b = t.brick_of_cell[ijk[:, 0], ijk[:, 1], ijk[:, 2]]
        res = np.empty(len(p))
        coarse_rows = b < 0
        res[coarse_rows] = _trilinear(t.coarse, ijk[coarse_rows], f[coarse_rows])
        fb = ~coarse_rows
        if np.any(fb):
            m = t.brick
            uu = f[fb] * m
            ii = np.minimum(uu.astype(int), m - 1)
            res[fb] = _trilinear(t.fine, ii, uu - ii, b[fb])
        total: np.ndarray = res + out
        return total

    # -- the protocol ---------------------------------------------------------------------

    def query(self, x: float, y: float, z: float) -> Query:
        x, y, z = float(x), float(y), float(z)  # numpy scalars would make every operation slow
        d, gx, gy, gz = self._sdf_grad(x, y, z)
        s = self.sign
        phi = s * d
        g = math.sqrt(gx * gx + gy * gy + gz * gz)
        if g > 1e-9:
            nx, ny, nz = s * gx / g, s * gy / g, s * gz / g
        else:  # on the medial surface's kink, where the gradient cancels: any wall is as near
            nx, ny, nz = 0.0, 0.0, 1.0
        b = (x - phi * nx, y - phi * ny, z - phi * nz)
        zone = 3 if phi >= 0.0 else (2 if phi > -self.zone2_width_m else 1)
        return Query(zone, 1.0 + phi / self.zone2_width_m, -phi, (nx, ny, nz), b if zone == 3 else (x, y, z), b)

    def penetration_many(self, xyz: np.ndarray) -> np.ndarray:
        phi: np.ndarray = self.sign * self.sdf_many(xyz)
        return phi

    def zones_many(self, xyz: np.ndarray) -> np.ndarray:
        return zones_from_phi(self.penetration_many(xyz), self.zone2_width_m)

    def outline(self, z: float) -> list[tuple[str, np.ndarray]]:
        """The zone II/III boundary: the mesh's own section at height z (trimesh); the zone I/II
        boundary: the table's level set φ = −D in that plane (marching squares)."""
        lo, hi = self._lo, self._hi
        if not (self.mesh.bounds[0][2] < z < self.mesh.bounds[1][2]):
            return []
        out: list[tuple[str, np.ndarray]] = []
        section = self.mesh.section(plane_origin=[0.0, 0.0, z], plane_normal=[0.0, 0.0, 1.0])
        if section is not None:
            out.extend((ZONE_BOUNDARY, np.asarray(line)[:, :2]) for line in section.discrete)
        cells = 160
        xs = np.linspace(lo[0], hi[0], cells + 1)
        ys = np.linspace(lo[1], hi[1], cells + 1)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        phi = self.penetration_many(np.column_stack((gx.ravel(), gy.ravel(), np.full(gx.size, z)))).reshape(gx.shape)
        out += [(ZONE_INNER, line) for line in contour(phi, xs, ys, -self.zone2_width_m)]
        return out

    def monitor_region(self) -> MonitorRegion:
        return dict(self._region)


def _trilinear(values: np.ndarray, ijk: np.ndarray, f: np.ndarray, brick: np.ndarray | None = None) -> np.ndarray:
    """Trilinear interpolation at cells ijk (n, 3) with fractions f (n, 3), in `values` (3D) or,
    with `brick`, in values[brick] (4D)."""
    i, j, k = ijk[:, 0], ijk[:, 1], ijk[:, 2]
    fu, fv, fw = f[:, 0], f[:, 1], f[:, 2]
    pre: tuple[Any, ...] = () if brick is None else (brick,)

    def at(a: int, b: int, c: int) -> np.ndarray:
        out: np.ndarray = values[(*pre, i + a, j + b, k + c)].astype(float)
        return out

    c00 = at(0, 0, 0) * (1 - fw) + at(0, 0, 1) * fw
    c01 = at(0, 1, 0) * (1 - fw) + at(0, 1, 1) * fw
    c10 = at(1, 0, 0) * (1 - fw) + at(1, 0, 1) * fw
    c11 = at(1, 1, 0) * (1 - fw) + at(1, 1, 1) * fw
    c0 = c00 * (1 - fv) + c01 * fv
    c1 = c10 * (1 - fv) + c11 * fv
    res: np.ndarray = c0 * (1 - fu) + c1 * fu
    return res


def build_mesh_constraint(spec: dict[str, Any], what: str = "constraint") -> MeshConstraint:
    """From the resolved description: file (absolute), sha256, scale_to_m, side,
    zone2_width_m, table_margin_m."""
    path = Path(spec["file"])
    try:
        digest = file_sha256(path)
    except OSError as e:
        raise GeometryError(f"{what}.file = {str(path)!r}: cannot be read ({e.strerror}); check the path") from None
    if spec.get("sha256") and digest != spec["sha256"]:
        raise GeometryError(f"{what}.file = {str(path)!r}: changed since the scenario was checked (its SHA-256 differs); run again to check the new mesh")
    mesh = load_mesh(path, float(spec["scale_to_m"]), what)
    width = float(spec["zone2_width_m"])
    band = max(BAND_M, width + 5e-4)
    table, _ = table_for(mesh, digest, float(spec["table_margin_m"]) + band, band, step_m=float(spec.get("step_m", FINE_STEP_M)))
    return MeshConstraint(mesh, table, width, spec["side"], what)
