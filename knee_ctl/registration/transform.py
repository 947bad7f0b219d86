"""A rigid transform x ↦ R x + t (SI: metres), immutable, and the scenario's way of stating
one: a rotation in degrees about the workpiece's own origin and a translation in mm."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

Points = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Rigid:
    """x ↦ rotation · x + translation_m."""

    rotation: Rotation
    translation_m: tuple[float, float, float]

    @staticmethod
    def identity() -> Rigid:
        return Rigid(Rotation.identity(), (0.0, 0.0, 0.0))

    @staticmethod
    def from_pose(position_m: Any, rotation_rad: Any) -> Rigid:
        """The workpiece's pose as the rig states it: R = Rz(γ) Ry(β) Rx(α) for [α, β, γ]."""
        return Rigid(Rotation.from_euler("xyz", list(rotation_rad)), _vec(position_m))

    def apply(self, points: Any) -> Points:
        p = np.asarray(points, dtype=float)
        return np.asarray(self.rotation.apply(p), dtype=float) + np.asarray(self.translation_m)

    def inverse(self) -> Rigid:
        inv = self.rotation.inv()
        return Rigid(inv, _vec(-np.asarray(inv.apply(self.translation_m))))

    def then(self, other: Rigid) -> Rigid:
        """`other` after `self`: x ↦ other(self(x))."""
        return Rigid(other.rotation * self.rotation, _vec(other.apply(self.translation_m)))

    def angle_deg(self) -> float:
        return float(np.degrees(self.rotation.magnitude()))

    def distance_mm(self) -> float:
        return float(np.linalg.norm(self.translation_m) * 1e3)

    def pose(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(position_m, rotation_rad [α, β, γ]) in the rig's convention."""
        return self.translation_m, _vec(self.rotation.as_euler("xyz"))

    def to_json(self) -> dict[str, Any]:
        """Its matrix (4 × 4, m), its rotation vector (deg) and translation (mm)."""
        m = np.eye(4)
        m[:3, :3] = self.rotation.as_matrix()
        m[:3, 3] = self.translation_m
        return {
            "matrix": m.tolist(),
            "rotvec_deg": np.degrees(self.rotation.as_rotvec()).tolist(),
            "translation_mm": (np.asarray(self.translation_m) * 1e3).tolist(),
            "angle_deg": self.angle_deg(),
        }


def displaced(nominal: Rigid, rotation_deg: Any, translation_mm: Any) -> Rigid:
    """The workpiece's true pose: the nominal one turned by `rotation_deg` (a rotation vector)
    about its own origin, then moved by `translation_mm` in the base frame."""
    d = Rotation.from_rotvec(np.radians(np.asarray(rotation_deg, dtype=float)))
    t = np.asarray(nominal.translation_m) + np.asarray(translation_mm, dtype=float) * 1e-3
    return Rigid(d * nominal.rotation, _vec(t))


def draw_displacement(rng: np.random.Generator, max_mm: float, max_deg: float) -> tuple[Points, Points]:
    """A displacement (rotation_deg as a rotation vector, translation_mm) drawn uniformly: a
    direction uniform on the sphere, a size uniform in [0, max] for each part."""

    def one(limit: float) -> Points:
        v = rng.normal(size=3)
        return np.asarray(v / np.linalg.norm(v) * rng.uniform(0.0, limit), dtype=float)

    return one(max_deg), one(max_mm)


def _vec(v: Any) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=float).reshape(3)
    return (float(a[0]), float(a[1]), float(a[2]))
