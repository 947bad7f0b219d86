"""A constraint from its resolved description (SI units, plain JSON types), as the scenario
resolves it and a recording stores it; ``build_from_spec`` is the one way back to an object.

Every description has ``type`` ("closed-volume", "trajectory", "point", "solid"),
``zone2_width_m`` and ``frame`` (None, or ``{"origin_m": [x, y, z], "rotation_deg": [about x,
about y, about z]}`` placing the constraint's own frame in the base frame, 5.1.1 note 3).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from knee_ctl.constraint import shapes
from knee_ctl.constraint.base import Constraint, rotation_matrix
from knee_ctl.constraint.closed_volume import ClosedVolume
from knee_ctl.constraint.frame import Placed
from knee_ctl.constraint.point import PointConstraint
from knee_ctl.constraint.polar_table import GeometryError, PolarTable
from knee_ctl.constraint.solid import SolidConstraint
from knee_ctl.constraint.trajectory import Trajectory


def solid_part(p: dict[str, Any]) -> shapes.Shape:
    """One primitive: {"kind": column | cone | hemisphere | ball, "offset_m": [x, y, z], sizes}."""
    o = np.asarray(p.get("offset_m", [0.0, 0.0, 0.0]), dtype=float)
    kind = p["kind"]
    if kind == "column":
        z0, z1 = p["z_range_m"]
        return shapes.column(o[:2], p["radius_m"], o[2] + z0, o[2] + z1)
    if kind == "cone":
        z0, z1 = p["z_range_m"]
        return shapes.cone(o[:2], o[2] + z0, o[2] + z1, p["radius_bottom_m"], p["radius_top_m"])
    if kind == "hemisphere":
        return shapes.hemisphere(o, p["radius_m"], up=p["up"])
    if kind == "ball":
        return shapes.ball(o, p["radius_m"])
    raise GeometryError(f"constraint part: unknown kind {kind!r}; use column, cone, hemisphere or ball")


def build_from_spec(c: dict[str, Any], what: str = "constraint") -> Constraint:
    kind = c["type"]
    width = c["zone2_width_m"]
    inner: Any
    if kind == "closed-volume":
        if c.get("slices"):
            tables = [(s["z_m"], PolarTable.from_points(s["points_m"], c["centre_m"], width, what=f"{what}.slices[{i}]")) for i, s in enumerate(c["slices"])]
            inner = ClosedVolume(tables, width)
        else:
            inner = ClosedVolume.prism(c["points_m"], c["centre_m"], width, c["z_range_m"], what=what)
    elif kind == "trajectory":
        inner = Trajectory(c["path_m"], c["width_m"], width, c.get("length_limit_m"), c.get("smooth", True), what=what)
    elif kind == "point":
        inner = PointConstraint(c["point_m"], c["capture_radius_m"], width, c["free_radius_m"], what=what)
    elif kind == "solid":
        parts = [solid_part(p) for p in c["parts"]]
        op = c.get("op", "union")
        if len(parts) == 1:
            shape = parts[0]
        elif op == "union":
            shape = shapes.Union(*parts)
        elif op == "intersection":
            shape = shapes.Intersection(*parts)
        elif op == "difference":
            shape = shapes.Intersection(parts[0], *[shapes.Complement(q) for q in parts[1:]])
        else:
            raise GeometryError(f"{what}.op = {op!r}: use union, intersection or difference")
        inner = SolidConstraint(shape, width, what=what)
    else:
        raise GeometryError(f"{what}.type = {kind!r}: unknown constraint type")
    frame = c.get("frame")
    if not frame:
        return inner
    rx, ry, rz = (math.radians(a) for a in frame["rotation_deg"])
    return Placed(inner, frame["origin_m"], rotation_matrix(rx, ry, rz))
