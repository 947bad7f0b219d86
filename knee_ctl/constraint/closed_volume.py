"""The closed-volume constraint (5.1.1, 5.2.1): z-slices of polar tables.

Zones (Fig. 5.1): zone I inside the inner curve, zone II between the curves (resistance grows
toward the outside), zone III outside the outer curve ("no go"). The z-range's floor and
ceiling bound the volume the same way, with a zone II of the same width inside them.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from knee_ctl.constraint.base import ZONE_BOUNDARY, ZONE_INNER, MonitorRegion, Query, Vec3, region
from knee_ctl.constraint.polar_table import ROWS, GeometryError, PolarTable

__all__ = ["ClosedVolume", "Query"]

_new = object.__new__


def _query(zone: int, depth: float, distance: float, normal: Vec3, point: Vec3, radial: Vec3) -> Query:
    """Query(zone, depth, distance, normal, point, radial), built without the frozen
    dataclass's __init__ (a guarded set per field): a fifth of a query's time in the host's
    cycle otherwise. The instance is the same: its fields, equality and replace() are Query's."""
    q: Query = _new(Query)
    q.__dict__.update(zone=zone, depth=depth, distance_m=distance, normal=normal, boundary_point=point, radial_point=radial, desired_point=None)
    return q


def _nearest_on_curve(p: np.ndarray, table: PolarTable) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For (n, 2) points: the nearest points on the table's outer curve, the distances, and
    the segment's unit tangent there (through the curve's index: O(log m) a point)."""
    chain = table.chain
    foot, dist, k = chain.nearest(p)
    ab = chain.ab[k]
    return foot, dist, ab / np.linalg.norm(ab, axis=1)[:, None]


class ClosedVolume:
    """Slices at equal z spacing, each with its polar table; interpolated between slices."""

    def __init__(self, slices: list[tuple[float, PolarTable]], zone2_width_m: float):
        if not slices:
            raise GeometryError("constraint: no slices")
        zs = [z for z, _ in slices]
        if any(b <= a for a, b in itertools.pairwise(zs)):
            raise GeometryError("constraint: give the slices in increasing z")
        if len(zs) > 2:
            gaps = np.diff(zs)
            if np.ptp(gaps) > 1e-9 * max(1.0, abs(gaps[0])):
                raise GeometryError(f"constraint: slices must be equally spaced in z (5.1.1 note 2), got gaps of {np.round(gaps * 1e3, 3).tolist()} mm; respace them")
        self.slices = slices
        self.z = np.array(zs)
        self.z_low = float(zs[0])
        self.z_high = float(zs[-1])
        self.zone2_width_m = zone2_width_m
        self.centre = (float(slices[0][1].centre[0]), float(slices[0][1].centre[1]))
        if any(not np.allclose(t.centre, slices[0][1].centre) for _, t in slices):
            raise GeometryError("constraint: every slice's table must share the volume's centre")
        if self.z_high - self.z_low <= 2 * zone2_width_m:
            raise GeometryError("constraint: the z range is no deeper than two zone II widths; widen it or narrow zone II")
        self.multi = any(t.multi is not None for _, t in slices)
        #: One table for every slice (a prism): radii() is then that table's look-up at any z.
        self._one = slices[0][1] if all(t is slices[0][1] for _, t in slices) else None

    @classmethod
    def prism(cls, points_m: npt.ArrayLike, centre_m: npt.ArrayLike, zone2_width_m: float, z_range_m: Sequence[float], what: str = "constraint") -> ClosedVolume:
        """One curve extruded over a z-range."""
        z0, z1 = float(z_range_m[0]), float(z_range_m[1])
        if not (z1 > z0):
            raise GeometryError(f"{what}: z range must go from low to high")
        if z1 - z0 <= 2 * zone2_width_m:
            raise GeometryError(f"{what}: the z range is no deeper than two zone II widths; widen it or narrow zone II")
        table = PolarTable.from_points(points_m, centre_m, zone2_width_m, what=what)
        return cls([(z0, table), (z1, table)], zone2_width_m)

    def _slice_pair(self, z: float) -> tuple[PolarTable, PolarTable, float]:
        zs = self.z
        if len(zs) == 1 or z <= self.z_low:
            return self.slices[0][1], self.slices[0][1], 0.0
        if z >= self.z_high:
            return self.slices[-1][1], self.slices[-1][1], 0.0
        h = (self.z_high - self.z_low) / (len(zs) - 1)
        i = min(int((z - self.z_low) / h), len(zs) - 2)
        a, b = self.slices[i][1], self.slices[i + 1][1]
        return a, b, 0.0 if a is b else (z - float(zs[i])) / h

    def radii(self, theta: float, z: float) -> tuple[float, float, float]:
        """(R*, R°, β) at angle θ and height z: eqs. 5.7–5.9 in each slice, linear between."""
        if self._one is not None:
            return self._one.lookup(theta)  # _slice_pair's f is 0 between equal slices
        a, b, f = self._slice_pair(z)
        ra = a.lookup(theta)
        if f == 0.0:
            return ra
        rb = b.lookup(theta)
        return ((1.0 - f) * ra[0] + f * rb[0], (1.0 - f) * ra[1] + f * rb[1], (1.0 - f) * ra[2] + f * rb[2])

    def query(self, x: float, y: float, z: float) -> Query:
        if self.multi:
            return self._query_multi(x, y, z)
        cx, cy = self.centre
        dx, dy = x - cx, y - cy
        r = math.hypot(dx, dy)
        theta = math.atan2(dy, dx)
        r_in, r_out, beta = self.radii(theta, z)
        depth_xy = (r - r_in) / (r_out - r_in)
        tangent = theta + beta
        # Outward normal: the tangent of a counter-clockwise curve turned right.
        nx, ny = math.sin(tangent), -math.cos(tangent)
        d_floor, d_ceil = z - self.z_low, self.z_high - z
        d_z = min(d_floor, d_ceil)
        depth_z = 1.0 - d_z / self.zone2_width_m
        outside_xy, outside_z = r >= r_out, d_z <= 0.0
        if depth_z > depth_xy:
            normal = (0.0, 0.0, -1.0 if d_floor < d_ceil else 1.0)
            depth, distance = depth_z, d_z
        else:
            normal = (nx, ny, 0.0)
            depth, distance = depth_xy, r_out - r
        zone = 3 if (outside_xy or outside_z) else (2 if depth >= 0.0 else 1)
        if outside_xy:
            bx, by = self._project(r, theta, r_out, tangent, z)
        else:
            bx, by = x, y
        point = (bx, by, min(max(z, self.z_low), self.z_high))
        if depth_z > depth_xy:
            # The floor or ceiling is the nearer wall: Δr snaps onto it, not onto the side wall.
            radial = (x, y, self.z_low if d_floor < d_ceil else self.z_high)
        elif r > 1e-12:
            radial = (cx + r_out * dx / r, cy + r_out * dy / r, z)
        else:
            radial = (cx + r_out * math.cos(theta), cy + r_out * math.sin(theta), z)
        return _query(zone, depth, distance, normal, point, radial)

    def boundary_sample(self, x: float, y: float, z: float) -> tuple[float, Vec3]:
        """query(x, y, z)'s distance and normal alone, the same numbers by the same steps (the
        wall's bend samples the boundary twice a cycle and needs no more of it): without the
        nearest point's projection (5.10–5.16) and the Query."""
        if self.multi:
            q = self._query_multi(x, y, z)
            return q.distance_m, q.normal
        cx, cy = self.centre
        dx, dy = x - cx, y - cy
        r = math.hypot(dx, dy)
        theta = math.atan2(dy, dx)
        r_in, r_out, beta = self.radii(theta, z)
        depth_xy = (r - r_in) / (r_out - r_in)
        d_floor, d_ceil = z - self.z_low, self.z_high - z
        d_z = min(d_floor, d_ceil)
        if 1.0 - d_z / self.zone2_width_m > depth_xy:
            return d_z, (0.0, 0.0, -1.0 if d_floor < d_ceil else 1.0)
        tangent = theta + beta
        return r_out - r, (math.sin(tangent), -math.cos(tangent), 0.0)

    def _signed_many(self, table: PolarTable, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distance to one slice's outer curve (< 0 inside), nearest points, tangents."""
        d = xy - np.asarray(table.centre)
        inside = table.inside_many(np.arctan2(d[:, 1], d[:, 0]), np.hypot(d[:, 0], d[:, 1]))
        b, dist, tan = _nearest_on_curve(xy, table)
        return np.where(inside, -dist, dist), b, tan

    def _query_multi(self, x: float, y: float, z: float) -> Query:
        """A slice with multi-intersection rows (5.1.1 note 1): inside from the row's crossings,
        distance, normal and nearest point from the curve itself (exact, rather than 5.10–5.16,
        which assume a single crossing per ray), linear between slices."""
        a, b, f = self._slice_pair(z)

        def signed(t: PolarTable) -> tuple[float, float, float, float, float]:
            bx, by, d, tx, ty = t.nearest_one(x, y)
            return (-d if t.inside_one(x, y) else d), bx, by, tx, ty

        phi_xy, bx, by, tx, ty = signed(a)
        if f > 0.0:
            other = signed(b)
            phi_xy, bx, by, tx, ty = ((1 - f) * u + f * v for u, v in zip((phi_xy, bx, by, tx, ty), other, strict=True))
        g = math.hypot(x - bx, y - by)
        if g > 1e-9:
            sgn = 1.0 if phi_xy > 0 else -1.0
            n_xy = (sgn * (x - bx) / g, sgn * (y - by) / g)
        else:
            h = max(math.hypot(tx, ty), 1e-15)
            n_xy = (ty / h, -tx / h)
        d_floor, d_ceil = z - self.z_low, self.z_high - z
        d_z = min(d_floor, d_ceil)
        w = self.zone2_width_m
        if -d_z > phi_xy:
            normal = (0.0, 0.0, -1.0 if d_floor < d_ceil else 1.0)
            phi_all = -d_z
            radial = (x, y, self.z_low if d_floor < d_ceil else self.z_high)  # snap onto the floor/ceiling
        else:
            normal = (float(n_xy[0]), float(n_xy[1]), 0.0)
            phi_all = phi_xy
            radial = (float(bx), float(by), z)
        outside = phi_xy >= 0.0 or d_z <= 0.0
        zone = 3 if outside else (2 if phi_all > -w else 1)
        zc = min(max(z, self.z_low), self.z_high)
        bp = (float(bx), float(by), zc) if phi_xy >= 0.0 else (x, y, zc)
        return Query(zone, 1.0 + phi_all / w, -phi_all, normal, bp if outside else (x, y, z), radial)

    def radial_point(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        """The boundary point on the ray through (x, y): [R°, θ, z] of 5.2.1 (i)."""
        cx, cy = self.centre
        theta = math.atan2(y - cy, x - cx)
        _, r_out, _ = self.radii(theta, z)
        return (cx + r_out * math.cos(theta), cy + r_out * math.sin(theta), z)

    def _project(self, r: float, theta: float, r_out: float, tangent: float, z: float) -> tuple[float, float]:
        """Eqs. 5.10–5.16: the approximate nearest boundary point B of a point in zone III.

        Corrected sign: 5.15 is printed ψ = tan⁻¹{−sin 2(θ−θ*) / [(r+R°)/(r−R°) + cos 2(θ−θ*)]}
        with B at angle θ − ψ (5.16). For a straight boundary that turns B away from the foot of
        the perpendicular; without the minus sign B is that foot (tests/test_constraint.py).
        """
        cx, cy = self.centre
        if r - r_out < 1e-12:
            return (cx + r_out * math.cos(theta), cy + r_out * math.sin(theta))
        two = 2.0 * (theta - tangent)
        psi = math.atan(math.sin(two) / ((r + r_out) / (r - r_out) + math.cos(two)))
        theta_d = theta - psi
        _, r_d, _ = self.radii(theta_d, z)
        return (cx + r_d * math.cos(theta_d), cy + r_d * math.sin(theta_d))

    # Vectorised forms, for recordings, plots and the live view.

    def _pairs(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per point: the lower slice's index and the fraction toward the next (note 2)."""
        if len(self.z) == 1:
            return np.zeros(len(z), int), np.zeros(len(z))
        h = (self.z_high - self.z_low) / (len(self.z) - 1)
        u = np.clip((z - self.z_low) / h, 0.0, len(self.z) - 1)
        i = np.minimum(u.astype(int), len(self.z) - 2)
        return i, u - i

    def _per_slice(self, z: np.ndarray, fn: Callable[[PolarTable, np.ndarray], np.ndarray]) -> np.ndarray:
        """Blend fn(table, mask) — a value for the points selected by mask — between each
        point's two slices at heights z."""
        out = np.empty(len(z))
        idx, frac = self._pairs(z)
        for i in np.unique(idx):
            m = idx == i
            lo = fn(self.slices[i][1], m)
            if len(self.z) > 1 and self.slices[i + 1][1] is not self.slices[i][1] and np.any(frac[m] > 0):
                lo = (1 - frac[m]) * lo + frac[m] * fn(self.slices[i + 1][1], m)
            out[m] = lo
        return out

    def _signed_xy(self, table: PolarTable, pts: np.ndarray) -> np.ndarray:
        """Exact signed distance to the slice's densified outer curve: what a surgeon would measure.
        Points that share (x, y) (a lattice's column through the slices' z range, which is
        what measuring a cut asks) are measured once: the distance in the plane is the same."""
        xy = np.ascontiguousarray(pts[:, :2])
        if len(xy) < 64:
            return self._signed_many(table, xy)[0]
        # Rows compared by their bits (-0.0 and 0.0 apart, which only costs a duplicate).
        keys = xy.view(np.dtype((np.void, xy.dtype.itemsize * 2))).ravel()
        _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
        if len(first) > 0.8 * len(xy):
            return self._signed_many(table, xy)[0]
        out: np.ndarray = self._signed_many(table, xy[first])[0][inverse.ravel()]
        return out

    def penetration_many(self, xyz: np.ndarray) -> np.ndarray:
        """Distance past the zone II/III boundary for (n, 3) points, m (negative inside).

        In the plane it is the exact distance to the densified outer curve, not the radial
        one, linear between slices; the floor and ceiling bound it.
        """
        xyz = np.asarray(xyz, dtype=float)
        if not len(xyz):
            return np.zeros(0)
        out = self._per_slice(xyz[:, 2], lambda t, m: self._signed_xy(t, xyz[m]))
        z_out = np.maximum(self.z_low - xyz[:, 2], xyz[:, 2] - self.z_high)
        depth: np.ndarray = np.maximum(out, z_out)
        return depth

    def zones_many(self, xyz: np.ndarray) -> np.ndarray:
        """Zones as query() gives them: radial (5.7–5.8) for single-crossing tables, from the
        curve's distance for multi-intersection ones."""
        xyz = np.asarray(xyz, dtype=float)
        if not len(xyz):
            return np.zeros(0, int)
        d_z = np.minimum(xyz[:, 2] - self.z_low, self.z_high - xyz[:, 2])
        w = self.zone2_width_m
        if self.multi:
            phi = self._per_slice(xyz[:, 2], lambda t, m: self._signed_xy(t, xyz[m]))
            zone = np.where((phi <= -w) & (d_z >= w), 1, 2)
            return np.where((phi >= 0) | (d_z <= 0), 3, zone)
        c = np.array(self.centre)
        d = xyz[:, :2] - c
        r = np.hypot(d[:, 0], d[:, 1])
        theta = np.arctan2(d[:, 1], d[:, 0])
        # Eqs. 5.7–5.8 in each slice, linear between slices (note 2), as radii() does.
        r_in = self._per_slice(xyz[:, 2], lambda t, m: t.lookup_many(theta[m])[0])
        r_out = self._per_slice(xyz[:, 2], lambda t, m: t.lookup_many(theta[m])[1])
        zone = np.where((r < r_in) & (d_z >= w), 1, 2)
        return np.where((r >= r_out) | (d_z <= 0), 3, zone)

    def outline(self, z: float) -> list[tuple[str, np.ndarray]]:
        """The slice at z: the zone II/III curve and, away from the floor and ceiling, the zone
        I/II curve; each closed (last point = first). Between slices of single-crossing tables
        the curves are those the queries use, from the interpolated rows."""
        if not (self.z_low <= z <= self.z_high):
            return []
        a, b, f = self._slice_pair(z)
        show_inner = min(z - self.z_low, self.z_high - z) >= self.zone2_width_m

        def close(p: np.ndarray) -> np.ndarray:
            return np.vstack((p, p[:1]))

        if f == 0.0 or a.multi is not None or b.multi is not None:
            t = a if f < 0.5 else b
            out = [(ZONE_BOUNDARY, close(t.outer_curve))]
            if show_inner:
                out.append((ZONE_INNER, close(t.inner_curve)))
            return out
        rows = np.radians(np.arange(ROWS, dtype=float))
        u = np.column_stack((np.cos(rows), np.sin(rows)))
        c = np.asarray(a.centre)
        out = [(ZONE_BOUNDARY, close(c + ((1 - f) * a.r_outer + f * b.r_outer)[:, None] * u))]
        if show_inner:
            out.append((ZONE_INNER, close(c + ((1 - f) * a.r_inner + f * b.r_inner)[:, None] * u)))
        return out

    def monitor_region(self) -> MonitorRegion:
        cx, cy = self.centre
        radius = max(float(np.max(np.hypot(t.outer_curve[:, 0] - cx, t.outer_curve[:, 1] - cy))) for _, t in self.slices)
        return region(self.centre, radius, self.z_low, self.z_high)
