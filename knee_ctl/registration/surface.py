"""The bone model's surface, in the bone's own frame: dense samples with outward normals and a
KD-tree over them, for ICP's closest points and for a touch's distance from the bone.

Made from a voxel grid of the bone's materials (the model a CT-based plan would segment):
marching cubes at the material's ½ level (scikit-image), whose vertices lie within the voxel
size of one another; the plane through the nearest few stands for the closest point."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from knee_ctl.registration.transform import Points, Rigid


@dataclass(frozen=True)
class Surface:
    """Samples (N, 3) and unit outward normals (N, 3) of the bone's surface, bone frame, m."""

    points_m: Points
    normals: Points
    tree: cKDTree = field(repr=False, compare=False)

    @staticmethod
    def of(points_m: Any, normals: Any) -> Surface:
        p = np.ascontiguousarray(points_m, dtype=float)
        n = np.asarray(normals, dtype=float)
        n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape != n.shape or len(p) < 3:
            raise ValueError(f"a surface needs (N, 3) points and normals, N >= 3; got {p.shape} and {n.shape}")
        return Surface(p, n, cKDTree(p))

    @staticmethod
    def from_grid(materials: Any, origin_m: Any, voxel_m: float, to_bone: Rigid | None = None, below_top_m: float | None = None) -> Surface:
        """The surface of a grid's material (codes > 0; voxel (i, j, k) the cube from origin +
        (i, j, k) h), in the base frame or, with `to_bone`, moved into the bone's frame. With
        `below_top_m`, only the grid's layers within that of its top (the exposed bone: the
        rest costs marching cubes its time and is never touched); the cut closes it flat."""
        from skimage.measure import marching_cubes

        solid = np.asarray(materials) > 0
        if below_top_m is not None:
            filled = np.flatnonzero(solid.any(axis=(0, 1)))
            k0 = max(0, int(filled[-1]) + 1 - int(np.ceil(below_top_m / voxel_m))) if len(filled) else 0
            solid = solid[:, :, k0:]
            origin_m = np.asarray(origin_m, dtype=float) + np.array([0.0, 0.0, k0 * voxel_m])
        solid = solid.astype(np.float32)
        # Pad by a voxel of empty so that a solid reaching the grid's side is closed there.
        verts, _faces, normals, _ = marching_cubes(np.pad(solid, 1), level=0.5)
        # Its normals point out of the solid (values above the level); voxel centres are at +½ h.
        p = np.asarray(origin_m, dtype=float) + (verts - 1.0 + 0.5) * voxel_m
        n = np.asarray(normals, dtype=float)
        if to_bone is not None:
            p = to_bone.apply(p)
            n = np.asarray(to_bone.rotation.apply(n), dtype=float)
        return Surface.of(p, n)

    def closest(self, points_m: Points, radius_m: float = 0.0, k: int = 12) -> tuple[Points, Points]:
        """For each point (bone frame), where it would lie `radius_m` outside the surface (a
        ball probe's centre) and its signed distance from there (positive outside), against
        the plane through its `k` nearest samples' centroid along their mean normal: the
        surface's tangent plane, smoothed over the voxels' rough normals."""
        _, idx = self.tree.query(points_m, k=min(k, len(self.points_m)))
        idx = idx.reshape(len(points_m), -1)
        c = self.points_m[idx].mean(axis=1)
        n = self.normals[idx].sum(axis=1)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        signed = np.einsum("ij,ij->i", points_m - c, n) - radius_m
        return points_m - signed[:, None] * n, signed

    def normal_at(self, points_m: Points, k: int = 12) -> Points:
        """The unit outward normal at each point (bone frame): its `k` nearest samples' mean,
        smoothed over the voxels' rough normals as in `closest`."""
        _, idx = self.tree.query(points_m, k=min(k, len(self.points_m)))
        n = self.normals[idx.reshape(len(points_m), -1)].sum(axis=1)
        return np.asarray(n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12))
