"""A constraint region given as a solid (shapes.py): columns, cones, hemispheres and their
unions, intersections and differences (Figs. 7.28–7.30), with the zones of Fig. 5.1.

Zone II is the band of width D inside the solid's surface; the desired position follows 5.2.1
with the exact nearest surface point in place of the polar approximation.
"""

from __future__ import annotations

import numpy as np

from knee_ctl.constraint.base import ZONE_BOUNDARY, ZONE_INNER, MonitorRegion, Query, query_from_phi, region, zones_from_phi
from knee_ctl.constraint.polar_table import GeometryError
from knee_ctl.constraint.shapes import Shape, level_curves


class SolidConstraint:
    def __init__(self, shape: Shape, zone2_width_m: float, what: str = "constraint"):
        if not (np.isfinite(zone2_width_m) and zone2_width_m > 0):
            raise GeometryError(f"{what}: zone II width must be a positive distance")
        b = shape.bounds()
        if b is None:
            raise GeometryError(f"{what}: the region is unbounded (a complement alone); intersect it with a bounded shape")
        self.shape = shape
        self.zone2_width_m = float(zone2_width_m)
        centre, radius, z0, z1 = b
        if not (radius > 0 and z1 > z0):
            raise GeometryError(f"{what}: the region is empty; check its sizes and z range")
        self.centre = (float(centre[0]), float(centre[1]))
        self._region = region(centre, radius, z0, z1)
        # Zone I must exist somewhere: sample the bounding cylinder for the deepest point.
        g = np.linspace(-1.0, 1.0, 25)
        gx, gy, gz = np.meshgrid(g * radius, g * radius, np.linspace(z0, z1, 25), indexing="ij")
        pts = np.column_stack((gx.ravel() + centre[0], gy.ravel() + centre[1], gz.ravel()))
        deepest = -float(np.min(shape.evaluate(pts)[0]))
        if deepest <= 0.0:
            raise GeometryError(f"{what}: the region is empty (the shapes do not overlap); check their sizes and placement")
        if deepest < zone2_width_m:
            raise GeometryError(
                f"{what}: zone II ({zone2_width_m * 1e3:.2f} mm) is wider than the region allows (its deepest point is {deepest * 1e3:.2f} mm inside); make zone II narrower or the region larger"
            )

    def query(self, x: float, y: float, z: float) -> Query:
        phi, b, n = self.shape.evaluate_one(x, y, z)
        return query_from_phi((x, y, z), phi, n, b, self.zone2_width_m)

    def penetration_many(self, xyz: np.ndarray) -> np.ndarray:
        xyz = np.asarray(xyz, dtype=float)
        out = np.empty(len(xyz))
        for s in range(0, len(xyz), 4096):
            out[s : s + 4096] = self.shape.evaluate(xyz[s : s + 4096])[0]
        return out

    def zones_many(self, xyz: np.ndarray) -> np.ndarray:
        return zones_from_phi(self.penetration_many(xyz), self.zone2_width_m)

    def outline(self, z: float) -> list[tuple[str, np.ndarray]]:
        """The slice's zone boundaries: arcs of the parts' circles at φ = 0 and φ = −D."""
        return [(label, line) for label, level in ((ZONE_BOUNDARY, 0.0), (ZONE_INNER, -self.zone2_width_m)) for line in level_curves(self.shape, z, level)]

    def monitor_region(self) -> MonitorRegion:
        return dict(self._region)
