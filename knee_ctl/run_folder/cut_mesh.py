"""The cut's surface as a triangle mesh, each vertex with its distance past the plan.

The surface of what the run left (the final grid's material) is found by marching cubes
(scikit-image) on its occupancy at level 0.5, between voxel centres: on a grid of 0s and 1s
each vertex lies at the middle of an edge joining a voxel with material to an empty one,
which is the centre of the face between them. So the mesh's vertices are the voxels' faces,
and the vertices on the cut surface (a removed voxel against one still holding material) are
exactly the faces at which :func:`knee_ctl.run_folder.cut.measure_cut` measures the cut: each
takes the distance past the plan measured there, and the summary's ``overcut_*`` figures are
the mesh's own. The rest of the surface (never cut) has no deviation and is flagged so.

``deviation_mm`` is signed: > 0 past the plan (over-cut), < 0 inside it (material left that
the plan lets the cutter take). The measure is exact from the plan's surface out; deeper inside
than a lattice spacing or two it is a bound (the surface lies at least that far inside).

Exported in mm in the base frame (STL and PLY carry no unit; CAD tools read mm).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from knee_ctl.constraint import Constraint
from knee_ctl.run_folder.cut import Compensation, Grid, measure_cut

#: The colour scale's half-range, mm: at most 7.5's 1 mm (the error the thesis holds the cut
#: to), at least 0.2 mm (a voxel at the default size); between, the largest deviation's.
COLOUR_RANGE_MM = (0.2, 1.0)
#: The never-cut surface's colour (RGBA).
UNCUT_RGBA = (200, 200, 200, 255)
FORMATS = ("ply", "stl")


@dataclass(frozen=True)
class CutMesh:
    """The final workpiece's surface: vertices (n, 3) m, triangles (m, 3), and per vertex
    ``cut`` (on the cut surface) and ``deviation_m`` (past the plan; 0 where not cut)."""

    vertices_m: np.ndarray
    triangles: np.ndarray
    cut: np.ndarray
    deviation_m: np.ndarray

    def colours(self) -> np.ndarray:
        """RGBA per vertex: the cut surface on a diverging scale (blue inside the plan, white on
        it, red past it; ``colour_range_mm``), the uncut surface grey."""
        d = self.deviation_m * 1e3
        return deviation_colours(d, self.cut, colour_range_mm(d[self.cut]))


def colour_range_mm(deviation_mm: np.ndarray) -> float:
    """The colour scale's half-range for these deviations: the largest magnitude, rounded up
    to 0.05 mm, within COLOUR_RANGE_MM (the mesh and the report's picture use the same)."""
    big = float(np.max(np.abs(deviation_mm))) if len(deviation_mm) else 0.0
    lo, hi = COLOUR_RANGE_MM
    return float(min(max(np.ceil(big / 0.05 - 1e-9) * 0.05, lo), hi))


def deviation_colours(deviation_mm: np.ndarray, cut: np.ndarray, range_mm: float) -> np.ndarray:
    """RGBA (uint8) per value: matplotlib's ``coolwarm`` over ±`range_mm`; grey where not `cut`."""
    from matplotlib import colormaps

    t = np.clip(0.5 + 0.5 * np.asarray(deviation_mm) / range_mm, 0.0, 1.0)
    rgba = (colormaps["coolwarm"](t) * 255).round().astype(np.uint8)
    rgba[~np.asarray(cut, dtype=bool)] = UNCUT_RGBA
    return rgba


def _face_keys(half_idx: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """One integer per face centre from its half-integer voxel indices (doubled, so whole)."""
    d = np.rint(2 * half_idx).astype(np.int64) + 1  # -0.5 (a face on the grid's low side) → 0
    n = 2 * dims.astype(np.int64) + 2
    out: np.ndarray = (d[:, 0] * n[1] + d[:, 1]) * n[2] + d[:, 2]
    return out


def surface(final: Grid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Marching cubes on the final grid's occupancy (cropped to its material, padded by an empty
    voxel so the surface closes): (vertices as half-integer voxel indices (n, 3), triangles
    (m, 3), and the vertices in m)."""
    from skimage.measure import marching_cubes

    solid = final.materials != 0
    if not solid.any():
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros((0, 3))
    lo = np.array([np.nonzero(solid.any(axis=tuple(b for b in range(3) if b != a)))[0][0] for a in range(3)])
    hi = np.array([np.nonzero(solid.any(axis=tuple(b for b in range(3) if b != a)))[0][-1] + 1 for a in range(3)])
    crop = solid[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
    volume = np.zeros(tuple(int(x) for x in hi - lo + 2), dtype=np.float32)
    volume[1:-1, 1:-1, 1:-1] = crop
    # "ascent": the material is the higher value, so the triangles wind outward (positive volume).
    verts, tris, _, _ = marching_cubes(volume, level=0.5, gradient_direction="ascent", allow_degenerate=False)
    idx = verts.astype(float) - 1 + lo  # voxel indices of the full grid (half-integer on one axis)
    return idx, tris.astype(np.int64), final.centres(idx)


def cut_mesh(initial: Grid, final: Grid, constraint: Constraint, compensation: Compensation, lattice_m: float) -> tuple[CutMesh, dict[str, object]]:
    """The final surface with each cut vertex's distance past the plan, measured as the summary
    measures it (the same constraint, compensation and lattice); and the cut figures."""
    faces: dict[str, np.ndarray] = {}
    figures = measure_cut(initial, final, constraint, compensation, lattice_m, faces_out=faces)
    return mesh_of(final, faces), figures


def mesh_of(final: Grid, faces: dict[str, np.ndarray]) -> CutMesh:
    """The final surface, its cut vertices given the distance past the plan at `faces`
    (``measure_cut``'s ``faces_out``: ``points_m`` and ``past_m``)."""
    idx, tris, verts = surface(final)
    cut = np.zeros(len(idx), dtype=bool)
    dev = np.zeros(len(idx))
    if faces and len(faces["points_m"]) and len(idx):
        dims = np.array(final.materials.shape)
        face_idx = (faces["points_m"] - final.origin_m) / final.voxel_m - 0.5
        fk, vk = _face_keys(face_idx, dims), _face_keys(idx, dims)
        order = np.argsort(fk)
        pos = np.clip(np.searchsorted(fk, vk, sorter=order), 0, len(fk) - 1)
        hit = fk[order[pos]] == vk
        cut[hit] = True
        dev[hit] = faces["past_m"][order[pos[hit]]]
    return CutMesh(verts, tris, cut, dev)


def write_mesh(mesh: CutMesh, path: Path) -> Path:
    """The mesh to `path` (its suffix, .ply or .stl, chooses), in mm, atomically. PLY carries
    per vertex ``deviation_mm`` (float), ``cut`` (uchar, 1 on the cut surface) and the
    colour; STL has no per-vertex data and carries the surface alone."""
    import trimesh

    from knee_ctl.run_folder.write import write_atomically

    fmt = path.suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise ValueError(f"{path}: a mesh is written as {' or '.join(FORMATS)}, not {fmt!r}")
    colours = mesh.colours() if fmt == "ply" else None
    tm = trimesh.Trimesh(vertices=mesh.vertices_m * 1e3, faces=mesh.triangles, vertex_colors=colours, process=False)
    if fmt == "ply":
        tm.vertex_attributes["deviation_mm"] = (mesh.deviation_m * 1e3).astype(np.float32)
        tm.vertex_attributes["cut"] = mesh.cut.astype(np.uint8)
    data = tm.export(file_type=fmt)

    def write(tmp: Path) -> None:
        tmp.write_bytes(data if isinstance(data, bytes) else str(data).encode())

    return write_atomically(path, write)
