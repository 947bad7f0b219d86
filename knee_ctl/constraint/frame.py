"""A constraint given in its own frame, placed in the base frame by an origin and a rotation
(5.1.1 note 3). The thesis transforms the constraint's points before building its table; for a
rotation about z that is what the scenario does for a closed volume. Any other placement is
exact this way: a rigid motion keeps distances, so the query point goes into the constraint's
frame and the answer's points and normal come back.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from knee_ctl.constraint.base import Constraint, MonitorRegion, Query, Vec3, outline_from_field, region


class Placed:
    def __init__(self, inner: Constraint, origin_m: npt.ArrayLike, rotation: npt.ArrayLike):
        self.inner = inner
        self.origin = np.asarray(origin_m, dtype=float).reshape(3)
        self.rotation = np.asarray(rotation, dtype=float).reshape(3, 3)
        if not np.allclose(self.rotation @ self.rotation.T, np.eye(3), atol=1e-9) or np.linalg.det(self.rotation) < 0:
            raise ValueError("frame: the rotation must be a proper rotation matrix")
        self.zone2_width_m = inner.zone2_width_m
        self.upright = abs(self.rotation[2, 2] - 1.0) < 1e-12
        self._r: list[Vec3] = [(float(row[0]), float(row[1]), float(row[2])) for row in self.rotation]
        self._o: Vec3 = (float(self.origin[0]), float(self.origin[1]), float(self.origin[2]))
        c = self.to_base(np.array([[*inner.monitor_region()["centre_m"], 0.0]]))[0]
        self.centre = (float(c[0]), float(c[1]))

    def to_local(self, p: np.ndarray) -> np.ndarray:
        local: np.ndarray = (np.atleast_2d(p) - self.origin) @ self.rotation
        return local

    def to_base(self, p: np.ndarray) -> np.ndarray:
        base: np.ndarray = np.atleast_2d(p) @ self.rotation.T + self.origin
        return base

    def _turn(self, v: Sequence[float]) -> Vec3:
        r = self._r
        return (r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2], r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2], r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2])

    def _point(self, p: Sequence[float]) -> Vec3:
        t, o = self._turn(p), self._o
        return (t[0] + o[0], t[1] + o[1], t[2] + o[2])

    def query(self, x: float, y: float, z: float) -> Query:
        # Plain floats: the host's cycle pays numpy's per-call cost otherwise.
        r, o = self._r, self._o
        d = (x - o[0], y - o[1], z - o[2])
        local: Vec3 = (r[0][0] * d[0] + r[1][0] * d[1] + r[2][0] * d[2], r[0][1] * d[0] + r[1][1] * d[1] + r[2][1] * d[2], r[0][2] * d[0] + r[1][2] * d[1] + r[2][2] * d[2])
        q = self.inner.query(*local)
        return Query(
            q.zone,
            q.depth,
            q.distance_m,
            self._turn(q.normal),
            (float(x), float(y), float(z)) if q.zone != 3 else self._point(q.boundary_point),
            self._point(q.radial_point),
            None if q.desired_point is None else self._point(q.desired_point),
        )

    def penetration_many(self, xyz: np.ndarray) -> np.ndarray:
        return self.inner.penetration_many(self.to_local(np.asarray(xyz, dtype=float)))

    def zones_many(self, xyz: np.ndarray) -> np.ndarray:
        return self.inner.zones_many(self.to_local(np.asarray(xyz, dtype=float)))

    def outline(self, z: float) -> list[tuple[str, np.ndarray]]:
        if not self.upright:  # a tilted constraint: its slices are not the base frame's
            return outline_from_field(self, z, self.zone2_width_m)
        r2 = self.rotation[:2, :2]
        return [(label, line @ r2.T + self.origin[:2]) for label, line in self.inner.outline(float(z - self.origin[2]))]

    def monitor_region(self) -> MonitorRegion:
        m = self.inner.monitor_region()
        h = (m["z_max_m"] - m["z_min_m"]) / 2
        mid = self.to_base(np.array([[*m["centre_m"], m["z_min_m"] + h]]))[0]
        if self.upright:
            return region(mid[:2], m["radius_m"], float(mid[2] - h), float(mid[2] + h))
        reach = float(np.hypot(m["radius_m"], h))  # the cylinder's bounding sphere
        return region(mid[:2], reach, float(mid[2] - reach), float(mid[2] + reach))
