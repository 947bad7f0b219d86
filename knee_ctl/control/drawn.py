"""A constraint drawn on the page: built into a look-up table (5.1.1) and checked before the
host may swap it in. Refused: a curve the table cannot describe, one that would leave the
cutter in zone III, and one whose boundary comes closer than the monitor margin to the edge of
the target's position-monitor region (which is fixed for the run), or leaves the arm's reach."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from knee_ctl.arm.kinematics import Arm
from knee_ctl.config.resolved import Resolved
from knee_ctl.constraint import ClosedVolume, Constraint, GeometryError

#: At most this many clicked points.
MAX_POINTS = 200


class DrawError(ValueError):
    """The drawn constraint is refused; the message says why and what to do."""


def _centroid(p: np.ndarray) -> tuple[float, float]:
    """Area centroid of the control polygon (its vertex mean if it has no area)."""
    x, y = p[:, 0], p[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    a = 0.5 * float(np.sum(cross))
    if abs(a) < 1e-12:
        return float(np.mean(x)), float(np.mean(y))
    cx = float(np.sum((x + np.roll(x, -1)) * cross)) / (6 * a)
    cy = float(np.sum((y + np.roll(y, -1)) * cross)) / (6 * a)
    return cx, cy


def parse_points(value: object) -> np.ndarray:
    """The request's `points_m`: a list of [x, y] pairs in metres."""
    if not isinstance(value, list) or not all(isinstance(p, list) and len(p) == 2 for p in value):
        raise DrawError("points_m: give a list of [x, y] pairs in metres")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for p in value for v in p):
        raise DrawError("points_m: every coordinate must be a number (metres)")
    p = np.array(value, dtype=float).reshape(-1, 2)
    if not np.all(np.isfinite(p)):
        raise DrawError("points_m: every coordinate must be finite")
    if len(p) < 4:
        raise DrawError(f"points_m: {len(p)} points clicked; click at least 4 around the region to cut")
    if len(p) > MAX_POINTS:
        raise DrawError(f"points_m: {len(p)} points; give at most {MAX_POINTS}")
    return p


def monitor_margin_m(resolved: Resolved, scenario_constraint: Constraint) -> float:
    """How far the target's position-monitor region reaches beyond the scenario's constraint
    (safety.monitor_margin_mm): the region's radius less the constraint's own bounding radius
    (the region is built that way)."""
    return max(0.0, resolved.target.monitor.region.radius_m - float(scenario_constraint.monitor_region()["radius_m"]))


def drawn_volume(points_m: np.ndarray, current: Constraint) -> ClosedVolume:
    """The drawn curve's constraint, unchecked: a prism over `current`'s z-range with its zone
    II width, about the polygon's centroid (the recorder rebuilds the one the host swapped in
    from the same drawing with it). DrawError when the curve describes no volume."""
    centre = _centroid(points_m)
    extent = current.monitor_region()  # the current constraint's own z-range (no margin)
    try:
        return ClosedVolume.prism(points_m, centre, current.zone2_width_m, (extent["z_min_m"], extent["z_max_m"]), what="drawn constraint")
    except GeometryError as e:
        raise DrawError(str(e)) from None


def build_drawn(points_m: np.ndarray, current: Constraint, region: dict[str, Any], arm: Arm, cutter_m: Sequence[float] | np.ndarray, *, margin_m: float) -> ClosedVolume:
    """The drawn curve (B-spline control points, m) as a prism over the current constraint's
    z-range with its zone II width, about the polygon's centroid. `region` is the target's
    position-monitor region (resolved.target.monitor.region) and `margin_m` how far it
    reaches beyond the scenario's constraint (`monitor_margin_m`): the drawn boundary must stay
    that far inside it, as the scenario's own does, so that zone III does not begin where the
    monitor trips."""
    volume = drawn_volume(points_m, current)
    outer = volume.slices[0][1].outer_curve
    rc = np.array(region["centre_m"])
    reach = np.hypot(outer[:, 0] - rc[0], outer[:, 1] - rc[1])
    limit = region["radius_m"] - margin_m
    if np.max(reach) > limit:
        k = int(np.argmax(reach))
        raise DrawError(
            f"drawn constraint: the boundary reaches {reach[k] * 1e3:.1f} mm from the position monitor's centre at "
            f"({outer[k, 0] * 1e3:.1f}, {outer[k, 1] * 1e3:.1f}) mm; the monitor's region (fixed for the run) ends at "
            f"{region['radius_m'] * 1e3:.1f} mm and the boundary must stay its margin ({margin_m * 1e3:.1f} mm) inside it, "
            f"within {limit * 1e3:.1f} mm: draw inside the dotted circle"
        )
    far = [p for p in outer if not arm.reachable(p[0], p[1], margin_m=1e-3)]
    if far:
        raise DrawError(f"drawn constraint: the boundary leaves the arm's reach at ({far[0][0] * 1e3:.1f}, {far[0][1] * 1e3:.1f}) mm; draw it closer")
    check_cutter(volume, cutter_m)
    return volume


def check_cutter(volume: ClosedVolume, cutter_m: Sequence[float] | np.ndarray) -> None:
    """Refuses a constraint that would put the cutter in zone III (it would be pulled to the boundary: a jump)."""
    q = volume.query(float(cutter_m[0]), float(cutter_m[1]), float(cutter_m[2]))
    if q.zone == 3:
        raise DrawError(
            f"drawn constraint: the cutter at ({cutter_m[0] * 1e3:.1f}, {cutter_m[1] * 1e3:.1f}) mm would be in zone III ({-q.distance_m * 1e3:.1f} mm outside); draw the curve around the cutter"
        )
    if not math.isfinite(q.distance_m):
        raise DrawError("drawn constraint: the cutter's distance to the boundary is undefined; redraw the curve")
