"""From the thesis's CT route to a mesh: the zone II/III boundary of a closed-volume constraint
(z-slices of polar tables, 5.1.1) as a watertight triangle mesh, by marching cubes (scikit-image)
on the constraint's own signed distance over its monitor region. The mesh is written in mm in
the constraint's frame (origin at its centre and the start height), so a `mesh` constraint with
the same centre_mm and rotation_deg stands where the slices stand.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from knee_ctl.constraint.base import Constraint, rotation_matrix
from knee_ctl.constraint.polar_table import GeometryError

STEP_M = 2.5e-4


def slices_mesh(constraint: Constraint, origin_m: np.ndarray, rotation: np.ndarray, step_m: float = STEP_M) -> Any:
    """The mesh (trimesh, mm, in the frame at origin_m with `rotation`) of φ = 0 of `constraint`."""
    import trimesh
    from skimage import measure

    reg = constraint.monitor_region()
    (cx, cy), r = reg["centre_m"], reg["radius_m"] + 4 * step_m
    # Nodes off round numbers (0.37 of a step), so none lies exactly on a slice's plane.
    axes = [np.arange(lo - 1.63 * step_m, hi + 2 * step_m, step_m) for lo, hi in ((cx - r, cx + r), (cy - r, cy + r), (reg["z_min_m"] - 4 * step_m, reg["z_max_m"] + 4 * step_m))]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    phi = constraint.penetration_many(grid.reshape(-1, 3)).reshape(grid.shape[:3])
    if not (phi.min() < 0.0 < phi.max()):
        raise GeometryError("mesh-from-slices: the constraint's region is empty on the grid; check the scenario's slices")
    verts, faces, _, _ = measure.marching_cubes(phi, level=0.0, spacing=(step_m,) * 3, gradient_direction="ascent")
    base = verts + np.array([a[0] for a in axes])
    local = (base - origin_m) @ rotation
    mesh = trimesh.Trimesh(local * 1e3, faces, process=True)
    if mesh.volume < 0:
        mesh.invert()
    if not (mesh.is_watertight and mesh.is_winding_consistent):
        raise GeometryError("mesh-from-slices: marching cubes left an open surface (a slice thinner than the grid step?); use a finer --step-mm")
    return mesh


def frame_of(spec: dict[str, Any], start_z_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The constraint frame's origin and rotation from its resolved description."""
    frame = spec.get("frame")
    if frame:
        rx, ry, rz = (np.radians(a) for a in frame["rotation_deg"])
        return np.asarray(frame["origin_m"], dtype=float), rotation_matrix(float(rx), float(ry), float(rz))
    # An upright closed volume is built in the base frame (its points placed at resolve).
    return np.array([spec["centre_m"][0], spec["centre_m"][1], start_z_m]), np.eye(3)
