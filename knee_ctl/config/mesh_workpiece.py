"""A workpiece from a closed triangle mesh (STL, OBJ, PLY): voxelised by the host into the rig's
grid layout (one byte per voxel, 0 empty, 2 cortical, 3 cancellous bone; voxel (i, j, k) the
cube from ``origin_m`` + (i, j, k) h, k fastest: ``firmware_sim``'s ``Grid::from_bytes``), with a
cortical shell of a given thickness over a cancellous interior.

The mesh goes through the mesh loader the constraints use (``knee_ctl.constraint.mesh.load_mesh``):
readable, bounded, finite, watertight, consistently wound, outward. A mesh that is not closed
is refused there in one line naming the field (``cutting.workpiece.file``) and the fix.

**Inside** is found per column along z (the cutter's axis, the grid's contiguous one): the
surface's crossings of the line through each column's centre, sorted, fill the voxels whose
centres lie between the 1st and 2nd, the 3rd and 4th, ... (even-odd: a closed surface crosses
every line an even number of times). A crossing is the triangle's plane at the centre, for the
triangles whose xy projection holds it (the lines nudged off the centres by 10⁻⁷ voxel, so that
none runs through an edge or a vertex, which would count one crossing twice).
**The shell**: a voxel is cortical when its centre lies within the thickness of the surface,
measured as the Euclidean distance transform to the nearest empty voxel less half a voxel
(the surface lies halfway between their centres).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

FOAM, CORTICAL, CANCELLOUS = 1, 2, 3
#: The column lines' offset from the voxels' centres, in voxels: irrational, so that a line
#: meets a mesh's edges and vertices (on round numbers, as CAD writes them) with probability 0.
JITTER = np.array([np.sqrt(2.0), np.sqrt(3.0)]) * 1e-7


@dataclass(frozen=True)
class VoxelGrid:
    """Material codes (nx, ny, nz) uint8 over the box from `origin_m`, voxels of `voxel_m`."""

    materials: np.ndarray
    origin_m: np.ndarray
    voxel_m: float

    def to_bytes(self) -> bytes:
        """The rig's layout: i slowest, k fastest (C order of (nx, ny, nz))."""
        return np.ascontiguousarray(self.materials, dtype=np.uint8).tobytes()


def load_workpiece_mesh(path: Path, scale_to_m: float) -> Any:
    """The mesh in metres, checked by the constraints' mesh loader, its refusals naming
    ``cutting.workpiece.file``."""
    from knee_ctl.constraint.mesh import load_mesh

    return load_mesh(path, scale_to_m, what="cutting.workpiece")


#: (triangle, column) pairs tried at once: the crossings' working memory is bounded (about
#: 150 bytes a pair) however large the mesh's triangles are against the voxels.
PAIRS = 1 << 17


def _crossings(vertices: np.ndarray, faces: np.ndarray, origin: np.ndarray, h: float, n: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The z of every crossing of the surface with the vertical lines through the columns'
    centres: (flat column index, z), unsorted."""
    tri = vertices[faces]  # (m, 3, 3)
    # Column coordinates of the vertices: the centre of column (i, j) is at (i, j), the lines
    # nudged off it by a hair (JITTER) so that none runs exactly through an edge or a vertex.
    c = (tri[:, :, :2] - origin[:2]) / h - 0.5 - JITTER
    lo = np.maximum(np.ceil(c.min(axis=1)).astype(np.int64), 0)
    hi = np.minimum(np.floor(c.max(axis=1)).astype(np.int64), np.array(n) - 1)
    span = np.maximum(hi - lo + 1, 0)
    count = span[:, 0] * span[:, 1]
    keep = count > 0
    tri, c, lo, span, count = tri[keep], c[keep], lo[keep], span[keep], count[keep]
    # Batches of whole triangles, each of about PAIRS pairs (one triangle's may be more).
    ends = np.searchsorted(np.cumsum(count), np.arange(1, int(count.sum()) // PAIRS + 2) * PAIRS, side="right")
    cols, zs = [], []
    start = 0
    for end in [*np.unique(np.clip(ends, 1, len(tri))).tolist(), len(tri)]:
        if end > start:
            cc, zz = _batch(tri[start:end], c[start:end], lo[start:end], span[start:end], count[start:end], n)
            cols.append(cc)
            zs.append(zz)
            start = end
    if not cols:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    return np.concatenate(cols), np.concatenate(zs)


def _batch(tri: np.ndarray, c: np.ndarray, lo: np.ndarray, span: np.ndarray, count: np.ndarray, n: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    owner = np.repeat(np.arange(len(tri)), count)
    k = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    ci = lo[owner, 0] + k // span[owner, 1]
    cj = lo[owner, 1] + k % span[owner, 1]
    a, b, d = c[owner, 0], c[owner, 1], c[owner, 2]
    p = np.column_stack((ci, cj)).astype(float)
    # Barycentric coordinates of the centre in the projected triangle.
    e1, e2, q = b - a, d - a, p - a
    den = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    ok = np.abs(den) > 1e-12  # a triangle seen edge-on from above has no crossing of its own
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (q[:, 0] * e2[:, 1] - q[:, 1] * e2[:, 0]) / den
        v = (e1[:, 0] * q[:, 1] - e1[:, 1] * q[:, 0]) / den
        w = 1.0 - u - v
        inside = ok & (u >= 0.0) & (v >= 0.0) & (w >= 0.0)
        z = tri[owner, 0, 2] * w + tri[owner, 1, 2] * u + tri[owner, 2, 2] * v
    return (ci * n[1] + cj)[inside], z[inside]


def layout(lo: np.ndarray, hi: np.ndarray, voxel_m: float) -> tuple[np.ndarray, tuple[int, int, int]]:
    """The grid over the box lo–hi at `voxel_m`: its origin on the voxel lattice, an empty voxel
    all round, and its dims (what the rig's memory budget is checked against before any voxel
    is made)."""
    h = float(voxel_m)
    origin = np.floor(np.asarray(lo, dtype=float) / h) * h - h
    n = np.ceil((np.asarray(hi, dtype=float) - origin) / h).astype(int) + 1
    return origin, (int(n[0]), int(n[1]), int(n[2]))


#: The shell's distance transform is taken over slabs of this many x-layers (and a margin of
#: the shell's depth either side): its working memory is a slab's, not the grid's 20 bytes a voxel.
SLAB = 16


def _slabs(solid: np.ndarray, h: float, most_m: float) -> Iterator[tuple[slice, np.ndarray]]:
    """Each voxel's depth below the surface (m: the distance from its centre to the nearest
    empty voxel's, less half a voxel), slab by slab, exact up to `most_m` and at least
    `most_m` beyond."""
    margin = int(np.ceil(most_m / h + 0.5)) + 1
    nx = solid.shape[0]
    for a in range(0, nx, SLAB):
        b = min(a + SLAB, nx)
        lo, hi = max(a - margin, 0), min(b + margin, nx)
        # Within the slab and its margin the nearest empty voxel up to `margin` voxels away is
        # seen; one farther is not, which only makes the depth larger than `most_m`, as it is.
        d = ndimage.distance_transform_edt(solid[lo:hi], sampling=h)
        yield slice(a, b), d[a - lo : b - lo] - h / 2


def deeper_than(solid: np.ndarray, h: float, depth_m: float) -> np.ndarray:
    """Where the voxels lie deeper than `depth_m` below the surface."""
    out = np.zeros(solid.shape, dtype=bool)
    for at, depth in _slabs(solid, h, depth_m):
        out[at] = depth > depth_m
    return out


def deepest(solid: np.ndarray, h: float, most_m: float) -> float:
    """The deepest voxel's depth below the surface (m), exact when it is at most `most_m`."""
    return max((float(depth.max(initial=0.0)) for _, depth in _slabs(solid, h, most_m)), default=0.0)


def voxelise(mesh: Any, voxel_m: float, cortical_thickness_m: float | None, code: int = CANCELLOUS) -> VoxelGrid:
    """The mesh (closed, in metres, in the base frame) as the rig's grid at `voxel_m`: a
    cortical shell `cortical_thickness_m` deep over a cancellous interior, or (None) all of
    one material `code`."""
    h = float(voxel_m)
    origin, n = layout(mesh.bounds[0], mesh.bounds[1], h)
    cols, z = _crossings(np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64), origin, h, (n[0], n[1]))
    order = np.lexsort((z, cols))
    cols, z = cols[order], z[order]
    # Even-odd per column: the k of each crossing (the voxel centres above it), paired.
    kz = np.clip(np.ceil((z - origin[2]) / h - 0.5).astype(np.int64), 0, n[2])
    starts = np.r_[0, np.nonzero(np.diff(cols))[0] + 1]
    counts = np.diff(np.r_[starts, len(cols)])
    fill = np.zeros((n[0] * n[1], n[2] + 1), dtype=np.int8)
    rank = np.arange(len(cols)) - np.repeat(starts, counts)
    sign = np.where(rank % 2 == 0, 1, -1).astype(np.int8)
    even = np.repeat(counts % 2 == 0, counts)  # an odd count (a line grazing an edge after all): left empty
    np.add.at(fill, (cols[even], kz[even]), sign[even])
    np.cumsum(fill, axis=1, out=fill)  # 0 or 1 along each column: in place, a byte a voxel
    solid = (fill[:, : n[2]] > 0).reshape(n)
    del fill
    materials = np.zeros(n, dtype=np.uint8)
    if cortical_thickness_m is None:
        materials[solid] = code
    else:
        materials[solid] = CORTICAL
        materials[deeper_than(solid, h, cortical_thickness_m)] = CANCELLOUS  # deeper is solid
    return VoxelGrid(materials, origin, h)


def place(path: Path, scale_to_m: float, position_m: tuple[float, float, float], rotation_rad: tuple[float, float, float]) -> Any:
    """The checked mesh in metres, placed in the base frame: turned by R = R_z R_y R_x about its
    file's origin, then moved to `position_m` (the rig's pose convention)."""
    from scipy.spatial.transform import Rotation

    mesh = load_workpiece_mesh(path, scale_to_m)
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("xyz", list(rotation_rad)).as_matrix()
    t[:3, 3] = position_m
    mesh.apply_transform(t)
    return mesh
