"""Kinematics of the 3-DOF arm: two revolute joints in the horizontal plane plus the Z screw.

Joint vector q = [θ1, θ2, z] (rad, rad, m); cutter position x = [x, y, z] (m).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: A joint or Cartesian 3-vector: a tuple, a list or a numpy array.
Vector = Sequence[float] | np.ndarray


class UnreachableError(ValueError):
    """A Cartesian point lies outside the arm's annulus of reach."""


@dataclass(frozen=True)
class Arm:
    l1_m: float
    l2_m: float

    def forward(self, q: Vector) -> tuple[float, float, float]:
        """Eq. 6.1: the cutter position of joint position q."""
        t1, t12 = float(q[0]), float(q[0] + q[1])
        return (
            self.l1_m * math.cos(t1) + self.l2_m * math.cos(t12),
            self.l1_m * math.sin(t1) + self.l2_m * math.sin(t12),
            float(q[2]),
        )

    def forward_many(self, q: np.ndarray) -> np.ndarray:
        """Eq. 6.1 for an (n, 3) array of joint positions; returns (n, 3) positions."""
        t1, t12 = q[:, 0], q[:, 0] + q[:, 1]
        return np.column_stack((self.l1_m * np.cos(t1) + self.l2_m * np.cos(t12), self.l1_m * np.sin(t1) + self.l2_m * np.sin(t12), q[:, 2]))

    def jacobian(self, q: Vector) -> np.ndarray:
        """Eq. 6.4 (plus ∂z/∂q3 = 1): J = ∂x/∂q."""
        s1, c1 = math.sin(q[0]), math.cos(q[0])
        s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
        l1, l2 = self.l1_m, self.l2_m
        return np.array(
            [
                [-l1 * s1 - l2 * s12, -l2 * s12, 0.0],
                [l1 * c1 + l2 * c12, l2 * c12, 0.0],
                [0.0, 0.0, 1.0],
            ]
        )

    def velocity_many(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Cartesian velocity J(q) q̇ for (n, 3) arrays."""
        s1, c1 = np.sin(q[:, 0]), np.cos(q[:, 0])
        s12, c12 = np.sin(q[:, 0] + q[:, 1]), np.cos(q[:, 0] + q[:, 1])
        l1, l2 = self.l1_m, self.l2_m
        vx = (-l1 * s1 - l2 * s12) * dq[:, 0] - l2 * s12 * dq[:, 1]
        vy = (l1 * c1 + l2 * c12) * dq[:, 0] + l2 * c12 * dq[:, 1]
        return np.column_stack((vx, vy, dq[:, 2]))

    def reachable(self, x: float, y: float, margin_m: float = 0.0) -> bool:
        r = math.hypot(x, y)
        return abs(self.l1_m - self.l2_m) + margin_m <= r <= self.l1_m + self.l2_m - margin_m

    def inverse(self, x: Vector, elbow: float = 1.0) -> tuple[float, float, float]:
        """Eq. 6.2: joint position of cutter position x, on the elbow branch of sign(elbow).

        Written with atan2 rather than 6.2's arctan and arccos of a ratio, so it holds in
        every quadrant; the two agree where 6.2 is defined.
        """
        px, py, pz = float(x[0]), float(x[1]), float(x[2])
        l1, l2 = self.l1_m, self.l2_m
        c2 = (px * px + py * py - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
        if c2 > 1.0 or c2 < -1.0:
            raise UnreachableError(f"point ({px:.4f}, {py:.4f}) m is outside the arm's reach")
        t2 = math.copysign(math.acos(c2), elbow if elbow != 0 else 1.0)
        t1 = math.atan2(py, px) - math.atan2(l2 * math.sin(t2), l1 + l2 * math.cos(t2))
        return (t1, t2, pz)
