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

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

CORTICAL, CANCELLOUS = 2, 3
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


def voxelise(mesh: Any, voxel_m: float, cortical_thickness_m: float) -> VoxelGrid:
    """The mesh (closed, in metres, in the base frame) as the rig's grid at `voxel_m`."""
    h = float(voxel_m)
    lo, hi = np.asarray(mesh.bounds[0], dtype=float), np.asarray(mesh.bounds[1], dtype=float)
    origin = np.floor(lo / h) * h - h  # an empty voxel all round
    n = tuple(int(x) for x in np.ceil((hi - origin) / h).astype(int) + 1)
    cols, z = _crossings(np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64), origin, h, (n[0], n[1]))
    solid = np.zeros(n, dtype=bool)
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
    solid = (np.cumsum(fill, axis=1)[:, : n[2]] > 0).reshape(n)
    materials = np.zeros(n, dtype=np.uint8)
    depth = ndimage.distance_transform_edt(solid, sampling=h) - h / 2
    materials[solid] = np.where(depth[solid] <= cortical_thickness_m, CORTICAL, CANCELLOUS)
    return VoxelGrid(materials, origin, h)
