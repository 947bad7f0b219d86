"""Solid primitives by signed distance, and their unions, intersections and differences.

Every primitive of Figs. 7.28–7.30 is a convex solid of revolution about a vertical axis.
Columns (cylinders) and cones (or frusta) have a polygon profile: their signed distance is the
2-D signed distance, in the (r, z) half-plane, to that polygon (the edges on the axis are not
boundary). Balls and hemispheres have their own exact formulas.

``evaluate(p)`` of (n, 3) points returns (φ, nearest boundary point, unit outward normal), φ < 0
inside; ``evaluate_one(x, y, z)`` is the same for one point in plain floats, for the host's
cycle (numpy's per-call cost on one point is most of the work otherwise).

Set operations: φ = min for a union, max for an intersection, max(φa, −φb) for a difference.
φ stays exact outside a union and inside an intersection. Inside a union |φ| can be less than
the distance to the wall (near an internal seam), which only widens zone II there. Outside an
intersection its nearest point is found by alternating projections onto the parts, and φ is
the distance to that point: exact where one part decides, otherwise an upper bound (within
0.1 mm of the true corner in the tests), so penetration is never underestimated there.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

Evaluation = tuple[np.ndarray, np.ndarray, np.ndarray]
Point = tuple[float, float, float]
#: (φ, nearest boundary point, unit outward normal) of one point, in plain floats.
EvaluationOne = tuple[float, Point, Point]
#: (centre_xy, radius, z_min, z_max) of a vertical cylinder holding a solid.
Bounds = tuple[np.ndarray, float, float, float]


class Shape:
    def evaluate(self, p: np.ndarray) -> Evaluation:
        raise NotImplementedError

    def bounds(self) -> Bounds | None:
        """(centre_xy, radius, z_min, z_max) of a vertical cylinder holding the solid; None if unbounded."""
        raise NotImplementedError

    def evaluate_one(self, x: float, y: float, z: float) -> EvaluationOne:
        """`evaluate` for one point, without numpy (the host cycle's path)."""
        raise NotImplementedError

    def level_circles(self, z: float, level: float) -> list[tuple[np.ndarray, float]]:
        """Circles (centre_xy, radius) in the slice at z on which some part's φ equals `level`:
        the candidates for the set's own level curve there.

        For a primitive (convex, symmetric about its axis) φ never decreases along r at fixed z,
        so its level is one circle or none, bracketed on a grid four times over."""
        b = self.bounds()
        assert b is not None
        centre, rmax = b[0], b[1]

        def phi(r: np.ndarray) -> np.ndarray:
            return self.evaluate(np.column_stack((centre[0] + r, np.full(len(r), centre[1]), np.full(len(r), z))))[0]

        lo, hi = 0.0, rmax + abs(level) + 1e-6
        if phi(np.array([lo]))[0] > level:
            return []
        for _ in range(4):
            r = np.linspace(lo, hi, 129)
            k = int(np.nonzero(phi(r) <= level)[0][-1])
            if k == len(r) - 1:
                return []
            lo, hi = float(r[k]), float(r[k + 1])
        return [(centre, 0.5 * (lo + hi))] if hi > 1e-12 else []


class Revolved(Shape):
    """The solid swept by a counter-clockwise (r, z) profile polygon about the vertical axis
    through `centre_xy` (m). Profile vertices have r ≥ 0; edges along r = 0 are the axis."""

    def __init__(self, centre_xy: npt.ArrayLike, profile_rz: npt.ArrayLike):
        v = np.asarray(profile_rz, dtype=float).copy()
        v[np.abs(v[:, 0]) < 1e-12, 0] = 0.0  # on the axis (cos 90° is not quite 0)
        keep = np.ones(len(v), bool)
        keep[1:] = np.any(np.abs(np.diff(v, axis=0)) > 1e-15, axis=1)
        v = v[keep]
        if np.allclose(v[0], v[-1]):
            v = v[:-1]
        x, y = v[:, 0], v[:, 1]
        if 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)) < 0:
            v = v[::-1].copy()
        self.centre = np.asarray(centre_xy, dtype=float)[:2]
        self.v = v
        a, b = v, np.roll(v, -1, axis=0)
        on_axis = (np.abs(a[:, 0]) < 1e-15) & (np.abs(b[:, 0]) < 1e-15)
        self.a, self.e = a[~on_axis], (b - a)[~on_axis]
        self.e2 = np.sum(self.e**2, axis=1)
        self.edge_normal = np.column_stack((self.e[:, 1], -self.e[:, 0])) / np.sqrt(self.e2)[:, None]
        self.poly_a, self.poly_e = a, b - a
        # (a_r, a_z, e_r, e_z, |e|², n_r, n_z) per boundary edge, and (a_r, a_z, e_r, e_z) per profile edge.
        self._edges: list[tuple[float, float, float, float, float, float, float]] = [
            (float(a_[0]), float(a_[1]), float(e_[0]), float(e_[1]), float(e2_), float(n_[0]), float(n_[1])) for a_, e_, e2_, n_ in zip(self.a, self.e, self.e2, self.edge_normal, strict=True)
        ]
        self._poly: list[tuple[float, float, float, float]] = [(float(a_[0]), float(a_[1]), float(e_[0]), float(e_[1])) for a_, e_ in zip(self.poly_a, self.poly_e, strict=True)]
        self._c = (float(self.centre[0]), float(self.centre[1]))

    def evaluate_one(self, x: float, y: float, z: float) -> EvaluationOne:
        dx, dy = x - self._c[0], y - self._c[1]
        # The same operations as `evaluate`'s (a correctly rounded sqrt of the same sum), so a
        # point on a face gets the same φ, and zone, on both paths.
        r = math.sqrt(dx * dx + dy * dy)
        ux, uy = (dx / r, dy / r) if r > 1e-12 else (1.0, 0.0)
        best, br, bz, en = math.inf, 0.0, 0.0, (0.0, 0.0)
        for ar, az, er, ez, e2, nr, nz in self._edges:
            t = min(max(((r - ar) * er + (z - az) * ez) / e2, 0.0), 1.0)
            fr, fz = ar + t * er, az + t * ez
            d2 = (r - fr) ** 2 + (z - fz) ** 2
            if d2 < best:
                best, br, bz, en = d2, fr, fz, (nr, nz)
        crossings = 0
        for ar, az, er, ez in self._poly:
            if (az > z) != (az + ez > z) and ar + (z - az) / ez * er > r:
                crossings += 1
        inside = crossings % 2 == 1
        d = math.sqrt(best)
        if d > 1e-9:
            sgn = -1.0 if inside else 1.0
            n_r, n_z = sgn * (r - br) / d, sgn * (z - bz) / d
        else:
            n_r, n_z = en
        return (-d if inside else d), (self._c[0] + br * ux, self._c[1] + br * uy, bz), (n_r * ux, n_r * uy, n_z)

    def bounds(self) -> Bounds:
        return self.centre, float(np.max(self.v[:, 0])), float(np.min(self.v[:, 1])), float(np.max(self.v[:, 1]))

    def evaluate(self, p: np.ndarray) -> Evaluation:
        p = np.atleast_2d(np.asarray(p, dtype=float))
        d = p[:, :2] - self.centre
        r = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
        safe = r > 1e-12
        ux = np.where(safe, d[:, 0] / np.where(safe, r, 1.0), 1.0)
        uy = np.where(safe, d[:, 1] / np.where(safe, r, 1.0), 0.0)
        q = np.column_stack((r, p[:, 2]))
        aq = q[:, None, :] - self.a[None]
        t = np.clip(np.sum(aq * self.e[None], axis=2) / self.e2[None], 0.0, 1.0)
        foot = self.a[None] + t[..., None] * self.e[None]
        dist = np.linalg.norm(q[:, None, :] - foot, axis=2)
        k = np.argmin(dist, axis=1)
        rows = np.arange(len(p))
        b = foot[rows, k]
        dmin = dist[rows, k]
        # Inside: an odd number of profile edges crossed by the ray from q toward +r.
        a, e = self.poly_a, self.poly_e
        z0, z1 = a[:, 1], a[:, 1] + e[:, 1]
        straddle = (z0[None] > q[:, 1:2]) != (z1[None] > q[:, 1:2])
        with np.errstate(divide="ignore", invalid="ignore"):
            r_cross = a[None, :, 0] + (q[:, 1:2] - z0[None]) / e[None, :, 1] * e[None, :, 0]
        inside = (np.sum(straddle & (r_cross > q[:, :1]), axis=1) % 2) == 1
        phi = np.where(inside, -dmin, dmin)
        away = q - b
        with np.errstate(divide="ignore", invalid="ignore"):
            n2 = np.where((dmin > 1e-9)[:, None], away / dmin[:, None] * np.where(inside, -1.0, 1.0)[:, None], self.edge_normal[k])
        nearest = np.column_stack((self.centre[0] + b[:, 0] * ux, self.centre[1] + b[:, 0] * uy, b[:, 1]))
        normal = np.column_stack((n2[:, 0] * ux, n2[:, 0] * uy, n2[:, 1]))
        return phi, nearest, normal


def column(centre_xy: npt.ArrayLike, radius_m: float, z_min_m: float, z_max_m: float) -> Revolved:
    """A vertical cylinder with floor and ceiling (the column of Figs. 7.24–7.27, 7.29)."""
    return Revolved(centre_xy, [(0.0, z_min_m), (radius_m, z_min_m), (radius_m, z_max_m), (0.0, z_max_m)])


def cone(centre_xy: npt.ArrayLike, z_min_m: float, z_max_m: float, radius_bottom_m: float, radius_top_m: float) -> Revolved:
    """A cone or frustum on a vertical axis (Fig. 7.28: the tip down, radius_bottom_m = 0)."""
    return Revolved(centre_xy, [(0.0, z_min_m), (radius_bottom_m, z_min_m), (radius_top_m, z_max_m), (0.0, z_max_m)])


class Ball(Shape):
    """A ball: φ = |p − c| − R."""

    def __init__(self, centre_xyz: npt.ArrayLike, radius_m: float):
        self.c = np.asarray(centre_xyz, dtype=float).reshape(3)
        self._c = (float(self.c[0]), float(self.c[1]), float(self.c[2]))  # for evaluate_one
        self.radius = float(radius_m)

    def bounds(self) -> Bounds:
        return self.c[:2], self.radius, float(self.c[2]) - self.radius, float(self.c[2]) + self.radius

    def evaluate(self, p: np.ndarray) -> Evaluation:
        d = np.atleast_2d(np.asarray(p, dtype=float)) - self.c
        rho = np.linalg.norm(d, axis=1)
        u = np.where((rho > 1e-12)[:, None], d / np.maximum(rho, 1e-12)[:, None], np.array([0.0, 0.0, 1.0]))
        return rho - self.radius, self.c + self.radius * u, u

    def evaluate_one(self, x: float, y: float, z: float) -> EvaluationOne:
        c = self._c
        d = (x - c[0], y - c[1], z - c[2])
        rho = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        u = (d[0] / rho, d[1] / rho, d[2] / rho) if rho > 1e-12 else (0.0, 0.0, 1.0)
        return rho - self.radius, (c[0] + self.radius * u[0], c[1] + self.radius * u[1], c[2] + self.radius * u[2]), u


class Hemisphere(Shape):
    """Half a ball: the flat face through the centre, the dome above it (up) or below."""

    def __init__(self, centre_xyz: npt.ArrayLike, radius_m: float, up: bool = True):
        self.c = np.asarray(centre_xyz, dtype=float).reshape(3)
        self._c = (float(self.c[0]), float(self.c[1]), float(self.c[2]))  # for evaluate_one
        self.radius = float(radius_m)
        self.s = 1.0 if up else -1.0

    def bounds(self) -> Bounds:
        z = float(self.c[2])
        return self.c[:2], self.radius, (z if self.s > 0 else z - self.radius), (z + self.radius if self.s > 0 else z)

    def evaluate(self, p: np.ndarray) -> Evaluation:
        p = np.atleast_2d(np.asarray(p, dtype=float))
        out = [self.evaluate_one(*row) for row in p.tolist()]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out]), np.array([o[2] for o in out])

    def evaluate_one(self, x: float, y: float, z: float) -> EvaluationOne:
        c, big, s = self._c, self.radius, self.s
        dx, dy, dz = x - c[0], y - c[1], z - c[2]
        w = s * dz  # height above the flat face, toward the dome
        rho = math.sqrt(dx * dx + dy * dy + dz * dz)
        r = math.hypot(dx, dy)
        u = (dx / rho, dy / rho, dz / rho) if rho > 1e-12 else (0.0, 0.0, s)
        on_sphere = (c[0] + big * u[0], c[1] + big * u[1], c[2] + big * u[2])
        face = (x, y, c[2])
        down = (0.0, 0.0, -s)
        if w >= 0.0 and rho <= big:  # inside: the nearer of the sphere and the face
            return (rho - big, on_sphere, u) if big - rho < w else (-w, face, down)
        if w >= 0.0:
            return rho - big, on_sphere, u
        if r <= big:  # under the face
            return -w, face, down
        rim = (c[0] + big * dx / r, c[1] + big * dy / r, c[2])
        d = math.hypot(r - big, w)
        return d, rim, ((x - rim[0]) / d, (y - rim[1]) / d, (z - rim[2]) / d)


def ball(centre_xyz: npt.ArrayLike, radius_m: float) -> Ball:
    return Ball(centre_xyz, radius_m)


def hemisphere(centre_xyz: npt.ArrayLike, radius_m: float, up: bool = True) -> Hemisphere:
    return Hemisphere(centre_xyz, radius_m, up)


class Complement(Shape):
    def __init__(self, shape: Shape):
        self.shape = shape

    def evaluate(self, p: np.ndarray) -> Evaluation:
        phi, b, n = self.shape.evaluate(p)
        return -phi, b, -n

    def evaluate_one(self, x: float, y: float, z: float) -> EvaluationOne:
        phi, b, n = self.shape.evaluate_one(x, y, z)
        return -phi, b, (-n[0], -n[1], -n[2])

    def bounds(self) -> None:
        return None

    def level_circles(self, z: float, level: float) -> list[tuple[np.ndarray, float]]:
        return self.shape.level_circles(z, -level)


def _pick(ev: Sequence[Evaluation], choose: Callable[..., np.ndarray]) -> Evaluation:
    """Per point, the part `choose` (argmin: union, argmax: intersection) selects by signed
    distance: (φ, nearest point, normal) of that part."""
    phi = np.column_stack([e[0] for e in ev])
    k = choose(phi, axis=1)
    rows = np.arange(len(k))
    return phi[rows, k], np.stack([e[1] for e in ev], 1)[rows, k], np.stack([e[2] for e in ev], 1)[rows, k]


class Union(Shape):
    def __init__(self, *shapes: Shape):
        self.shapes = shapes

    def evaluate(self, p: np.ndarray) -> Evaluation:
        return _pick([s.evaluate(p) for s in self.shapes], np.argmin)

    def evaluate_one(self, x: float, y: float, z: float) -> EvaluationOne:
        return min((s.evaluate_one(x, y, z) for s in self.shapes), key=lambda e: e[0])

    def bounds(self) -> Bounds | None:
        bs = [b for b in (s.bounds() for s in self.shapes) if b is not None]
        if len(bs) < len(self.shapes):
            return None
        c = bs[0][0]
        return c, max(float(np.hypot(*(b[0] - c))) + b[1] for b in bs), min(b[2] for b in bs), max(b[3] for b in bs)

    def level_circles(self, z: float, level: float) -> list[tuple[np.ndarray, float]]:
        return [c for s in self.shapes for c in s.level_circles(z, level)]


class Intersection(Shape):
    def __init__(self, *shapes: Shape):
        self.shapes = shapes

    def _once(self, p: np.ndarray) -> Evaluation:
        return _pick([s.evaluate(p) for s in self.shapes], np.argmax)

    def evaluate(self, p: np.ndarray) -> Evaluation:
        phi, b, n = self._once(p)
        # Outside, the active part's nearest point can lie outside another part: project again.
        todo = phi > 0.0
        for _ in range(12):
            if not np.any(todo):
                break
            phi_b, b2, _ = self._once(b[todo])
            off = phi_b > 1e-9
            idx = np.nonzero(todo)[0]
            b[idx[off]] = b2[off]
            todo[idx[~off]] = False
        if np.any(phi > 0.0):
            out = phi > 0.0
            gap = np.linalg.norm(np.atleast_2d(p)[out] - b[out], axis=1)
            phi = phi.copy()
            phi[out] = np.maximum(phi[out], gap)  # the projected point's distance is the true one's upper bound
        return phi, b, n

    def evaluate_one(self, x: float, y: float, z: float) -> EvaluationOne:
        phi, b, n = max((s.evaluate_one(x, y, z) for s in self.shapes), key=lambda e: e[0])
        if phi <= 0.0:
            return phi, b, n
        for _ in range(12):  # as evaluate(): project again while outside another part
            phi_b, b2, _ = max((s.evaluate_one(*b) for s in self.shapes), key=lambda e: e[0])
            if phi_b <= 1e-9:
                break
            b = b2
        return max(phi, math.dist((x, y, z), b)), b, n

    def bounds(self) -> Bounds | None:
        bs = [b for b in (s.bounds() for s in self.shapes) if b is not None]
        if not bs:
            return None
        smallest = min(bs, key=lambda b: b[1])
        return smallest[0], smallest[1], max(b[2] for b in bs), min(b[3] for b in bs)

    def level_circles(self, z: float, level: float) -> list[tuple[np.ndarray, float]]:
        return [c for s in self.shapes for c in s.level_circles(z, level)]


def difference(a: Shape, *bs: Shape) -> Intersection:
    """`a` less each of `bs`."""
    return Intersection(a, *[Complement(b) for b in bs])


def level_curves(shape: Shape, z: float, level: float, samples: int = 360) -> list[np.ndarray]:
    """The curves in the slice at z where the set's φ equals `level`: the arcs of its parts'
    level circles on which that part is the one that decides φ. Each (n, 2); closed ones end
    where they start."""
    out = []
    a = np.linspace(0.0, 2 * math.pi, samples, endpoint=False)
    for c, r in shape.level_circles(z, level):
        pts = np.column_stack((c[0] + r * np.cos(a), c[1] + r * np.sin(a), np.full(samples, z)))
        on = np.abs(shape.evaluate(pts)[0] - level) < 1e-7 + 1e-6 * r
        if not np.any(on):
            continue
        if np.all(on):
            out.append(np.vstack((pts[:, :2], pts[:1, :2])))
            continue
        # Runs of samples on the curve, cyclically: start after a sample that is off it.
        k = int(np.nonzero(~on)[0][0])
        order = np.roll(np.arange(samples), -k - 1)
        run: list[int] = []
        for i in order.tolist():
            if on[i]:
                run.append(i)
            elif run:
                out.append(pts[run, :2]) if len(run) > 1 else None
                run = []
        if len(run) > 1:
            out.append(pts[run, :2])
    return out
