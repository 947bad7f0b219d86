"""What every constraint is (5.1): one small protocol, and the zone rule shared by all types.

A constraint answers, for a cutter position in the base frame (m):

- ``query(x, y, z) -> Query``: zone, depth through zone II, distance to the zone II/III
  boundary, outward normal, nearest boundary point (5.2);
- ``penetration_many(xyz)``: signed distance past the zone II/III boundary of (n, 3) points
  (m, > 0 in zone III), for recordings;
- ``zones_many(xyz)``: zone (1, 2, 3) of (n, 3) points;
- ``outline(z)``: the zone boundaries in the horizontal slice at height z, as a list of
  ``(label, (n, 2) array)`` polylines in metres (label "zone II/III" or "zone I/II"; a polyline
  whose last point equals its first is closed); for the XY plots and the live view;
- ``monitor_region()``: the vertical cylinder bounding the region,
  ``dict(centre_m=[x, y], radius_m, z_min_m, z_max_m)`` (the scenario adds its margin).

Zones (Fig. 5.1) from a signed distance φ to the zone II/III boundary (φ < 0 inside):
zone I for φ ≤ −D, zone II for −D < φ < 0, zone III for φ ≥ 0; depth = 1 + φ/D.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

Vec3 = tuple[float, float, float]
#: ``dict(centre_m=[x, y], radius_m, z_min_m, z_max_m)``, m: see the module docstring.
MonitorRegion = dict[str, Any]
ZONE_BOUNDARY = "zone II/III"
ZONE_INNER = "zone I/II"


@dataclass(frozen=True)
class Query:
    """Where a point is relative to the constraint."""

    zone: int
    #: Depth through zone II: 0 at the zone I/II boundary, 1 at the zone II/III boundary
    #: (< 0 in zone I, > 1 in zone III).
    depth: float
    #: Distance inside the zone II/III boundary, m (negative: penetration into zone III).
    distance_m: float
    #: Unit outward normal of the nearest wall.
    normal: Vec3
    #: The nearest boundary point in zone III (eqs. 5.10–5.16 in the plane, clamped in z);
    #: the point itself elsewhere.
    boundary_point: Vec3
    #: The boundary point the desired position snaps to within Δr of the boundary (5.2.1 i): on
    #: the ray from the centre for a polar table, the nearest boundary point otherwise.
    radial_point: Vec3
    #: A desired position the constraint itself prescribes, overriding 5.2.1's rule: the
    #: nearest path point clamped to its ends for a trajectory (5.2.2), the point itself for a
    #: point constraint within its capture radius (2.5); None otherwise.
    desired_point: Vec3 | None = None


class Constraint(Protocol):
    """The protocol every constraint type meets (see the module docstring)."""

    zone2_width_m: float

    def query(self, x: float, y: float, z: float) -> Query: ...

    def penetration_many(self, xyz: np.ndarray) -> np.ndarray: ...

    def zones_many(self, xyz: np.ndarray) -> np.ndarray: ...

    def outline(self, z: float) -> list[tuple[str, np.ndarray]]: ...

    def monitor_region(self) -> MonitorRegion: ...


def zone_of(phi: float, width_m: float) -> int:
    return 3 if phi >= 0.0 else (2 if phi > -width_m else 1)


def zones_from_phi(phi: np.ndarray, width_m: float) -> np.ndarray:
    return np.where(phi >= 0.0, 3, np.where(phi > -width_m, 2, 1))


def _vec3(v: Sequence[float] | np.ndarray) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def query_from_phi(p: Sequence[float] | np.ndarray, phi: float, normal: Sequence[float] | np.ndarray, nearest: Sequence[float] | np.ndarray, width_m: float, desired: Vec3 | None = None) -> Query:
    """The Query of a point p with signed distance φ, outward normal and nearest boundary point."""
    zone = zone_of(phi, width_m)
    b = _vec3(nearest)
    point = b if zone == 3 else _vec3(p)
    return Query(zone, 1.0 + phi / width_m, -phi, _vec3(normal), point, b, desired)


def region(centre_xy: Sequence[float] | np.ndarray, radius_m: float, z_min_m: float, z_max_m: float) -> MonitorRegion:
    return {"centre_m": [float(centre_xy[0]), float(centre_xy[1])], "radius_m": float(radius_m), "z_min_m": float(z_min_m), "z_max_m": float(z_max_m)}


# The outline of any constraint from its signed distance: marching squares on a grid over the
# monitor region, then the cell segments chained into polylines.

_CASES = {  # edge pairs crossed, per corner sign pattern (bit i: corner i inside), corners
    # 0 (i, j), 1 (i+1, j), 2 (i+1, j+1), 3 (i, j+1); edges 0: c0–c1, 1: c1–c2, 2: c2–c3, 3: c3–c0
    1: [(3, 0)],
    2: [(0, 1)],
    3: [(3, 1)],
    4: [(1, 2)],
    5: [(3, 0), (1, 2)],
    6: [(0, 2)],
    7: [(3, 2)],
    8: [(2, 3)],
    9: [(2, 0)],
    10: [(0, 1), (2, 3)],
    11: [(2, 1)],
    12: [(1, 3)],
    13: [(1, 0)],
    14: [(0, 3)],
}


def contour(field: npt.ArrayLike, xs: np.ndarray, ys: np.ndarray, level: float) -> list[np.ndarray]:
    """Polylines where the (len(xs), len(ys)) array `field` crosses `level` (linear in each cell)."""
    f = np.asarray(field, dtype=float) - level
    inside = f < 0.0
    code = (inside[:-1, :-1] * 1 + inside[1:, :-1] * 2 + inside[1:, 1:] * 4 + inside[:-1, 1:] * 8).astype(int)

    def point(i: int, j: int, edge: int) -> tuple[float, float]:
        a, b = [((i, j), (i + 1, j)), ((i + 1, j), (i + 1, j + 1)), ((i + 1, j + 1), (i, j + 1)), ((i, j + 1), (i, j))][edge]
        fa, fb = f[a], f[b]
        t = 0.5 if fa == fb else fa / (fa - fb)
        return (float(xs[a[0]] + t * (xs[b[0]] - xs[a[0]])), float(ys[a[1]] + t * (ys[b[1]] - ys[a[1]])))

    def key(i: int, j: int, edge: int) -> tuple[int, int, int]:
        # The same grid edge seen from both of its cells.
        return [(i, j, 0), (i + 1, j, 1), (i, j + 1, 0), (i, j, 1)][edge]

    Key = tuple[int, int, int]
    nbr: dict[Key, list[Key]] = {}
    pos: dict[Key, tuple[float, float]] = {}
    for i, j in zip(*np.nonzero((code > 0) & (code < 15)), strict=True):
        for e0, e1 in _CASES[int(code[i, j])]:
            k0, k1 = key(i, j, e0), key(i, j, e1)
            nbr.setdefault(k0, []).append(k1)
            nbr.setdefault(k1, []).append(k0)
            pos[k0], pos[k1] = point(i, j, e0), point(i, j, e1)
    # Walk from the open ends first (on the grid's border), then around the closed loops.
    order = [k for k, v in nbr.items() if len(v) == 1] + list(nbr)
    seen: set[Key] = set()
    lines = []
    for first in order:
        if first in seen:
            continue
        chain: list[Key] = [first]
        prev: Key | None = None
        seen.add(first)
        while True:
            ahead = [k for k in nbr[chain[-1]] if k != prev and (k not in seen or (k == first and len(chain) > 2))]
            if not ahead:
                break
            prev = chain[-1]
            chain.append(ahead[0])
            if ahead[0] == first:
                break
            seen.add(ahead[0])
        if len(chain) > 2:
            lines.append(np.array([pos[k] for k in chain]))
    return lines


def outline_from_field(constraint: Constraint, z: float, width_m: float, cells: int = 160) -> list[tuple[str, np.ndarray]]:
    """outline(z) of any constraint from its penetration_many (its signed distance)."""
    reg = constraint.monitor_region()
    if not (reg["z_min_m"] <= z <= reg["z_max_m"]):
        return []
    (cx, cy), r = reg["centre_m"], reg["radius_m"] * 1.05 + 1e-4
    xs = np.linspace(cx - r, cx + r, cells + 1)
    ys = np.linspace(cy - r, cy + r, cells + 1)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pts = np.column_stack((gx.ravel(), gy.ravel(), np.full(gx.size, z)))
    phi = constraint.penetration_many(pts).reshape(gx.shape)
    out = [(ZONE_BOUNDARY, line) for line in contour(phi, xs, ys, 0.0)]
    out += [(ZONE_INNER, line) for line in contour(phi, xs, ys, -width_m)]
    return out


def rotation_matrix(roll_rad: float = 0.0, pitch_rad: float = 0.0, yaw_rad: float = 0.0) -> np.ndarray:
    """R = Rz(yaw) · Ry(pitch) · Rx(roll): the constraint frame's axes in the base frame."""
    cr, sr, cp, sp, cy, sy = math.cos(roll_rad), math.sin(roll_rad), math.cos(pitch_rad), math.sin(pitch_rad), math.cos(yaw_rad), math.sin(yaw_rad)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    r: np.ndarray = rz @ ry @ rx
    return r
