"""The point constraint (2.5 (1)): position control within a small distance of a point.

Far from the point the cutter is free (zone I); within `capture_radius_m + zone2_width_m` the
gains rise (zone II, so the switch is not a jump); within `capture_radius_m` it is held at the
point (zone III, the strategy's boundary gains, desired position the point itself). The
"outward" normal points at the point: leaving the free region means falling into the capture.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from knee_ctl.constraint.base import ZONE_BOUNDARY, ZONE_INNER, MonitorRegion, Query, region, zone_of, zones_from_phi
from knee_ctl.constraint.polar_table import GeometryError


class PointConstraint:
    def __init__(self, point_m: npt.ArrayLike, capture_radius_m: float, zone2_width_m: float, free_radius_m: float, what: str = "constraint"):
        p = np.asarray(point_m, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise GeometryError(f"{what}: the point must be finite [x, y, z]")
        for name, v in (("capture radius", capture_radius_m), ("zone II width", zone2_width_m), ("free radius", free_radius_m)):
            if not (math.isfinite(v) and v > 0):
                raise GeometryError(f"{what}: the {name} must be a positive distance")
        if free_radius_m <= capture_radius_m + zone2_width_m:
            raise GeometryError(f"{what}: the free radius does not reach past zone II; make it larger than capture radius + zone II")
        self.point = p
        self.capture_radius_m = float(capture_radius_m)
        self.zone2_width_m = float(zone2_width_m)
        self.free_radius_m = float(free_radius_m)
        self.centre = (float(p[0]), float(p[1]))

    def query(self, x: float, y: float, z: float) -> Query:
        here = (float(x), float(y), float(z))
        d_vec = np.array(here) - self.point
        d = float(np.linalg.norm(d_vec))
        u = d_vec / d if d > 1e-12 else np.array([0.0, 0.0, 1.0])
        phi = self.capture_radius_m - d
        zone = zone_of(phi, self.zone2_width_m)
        bv = self.point + self.capture_radius_m * u
        b = (float(bv[0]), float(bv[1]), float(bv[2]))
        target = (float(self.point[0]), float(self.point[1]), float(self.point[2])) if zone == 3 else None
        # radial_point is the point itself outside the capture: the Δr snap keeps the position.
        return Query(zone, 1.0 + phi / self.zone2_width_m, -phi, (float(-u[0]), float(-u[1]), float(-u[2])), b if zone == 3 else here, here, target)

    def penetration_many(self, xyz: np.ndarray) -> np.ndarray:
        depth: np.ndarray = self.capture_radius_m - np.linalg.norm(np.asarray(xyz, dtype=float) - self.point, axis=1)
        return depth

    def zones_many(self, xyz: np.ndarray) -> np.ndarray:
        return zones_from_phi(self.penetration_many(xyz), self.zone2_width_m)

    def outline(self, z: float) -> list[tuple[str, np.ndarray]]:
        out = []
        a = np.linspace(0.0, 2 * math.pi, 73)
        for label, rho in ((ZONE_BOUNDARY, self.capture_radius_m), (ZONE_INNER, self.capture_radius_m + self.zone2_width_m)):
            r2 = rho**2 - (z - self.point[2]) ** 2
            if r2 > 0:
                r = math.sqrt(r2)
                out.append((label, np.column_stack((self.point[0] + r * np.cos(a), self.point[1] + r * np.sin(a)))))
        return out

    def monitor_region(self) -> MonitorRegion:
        f = self.free_radius_m
        return region(self.point[:2], f, self.point[2] - f, self.point[2] + f)
