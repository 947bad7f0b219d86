"""A constraint from its resolved description (SI units, plain JSON types), as the scenario
resolves it and a recording stores it; ``build_from_spec`` is the one way back to an object.

Every description has ``type`` ("closed-volume", "trajectory", "point", "solid", "mesh"),
``zone2_width_m`` and ``frame`` (None, or ``{"origin_m": [x, y, z], "rotation_deg": [about x,
about y, about z]}`` placing the constraint's own frame in the base frame, 5.1.1 note 3).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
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


def dome_parts(radius_m: float, z_range_m: Sequence[float], dome_radius_m: float) -> list[dict[str, Any]]:
    """Figs. 7.29–7.30 as a "difference" of parts: a circular column less a hemisphere standing
    on its floor. Cutting the column's material outside the hemisphere leaves the dome; the
    hemisphere is zone III. The thesis says only that the constraint "consists of a circular
    column and a half sphere" and that "cutting off the shaded area" gives the dome; a dome
    left standing is the column minus the hemisphere. (The other reading, a column over a
    hemispherical bowl, is a union: type = "composite", op = "union" in a scenario.)"""
    z0, z1 = float(z_range_m[0]), float(z_range_m[1])
    return [{"kind": "column", "offset_m": [0.0, 0.0, 0.0], "radius_m": radius_m, "z_range_m": [z0, z1]}, {"kind": "hemisphere", "offset_m": [0.0, 0.0, z0], "radius_m": dome_radius_m, "up": True}]


def solid_shape(op: str, parts: list[dict[str, Any]], what: str = "constraint") -> shapes.Shape:
    """The set `op` (union, intersection, difference: the first less the rest) of the parts."""
    solids = [solid_part(p) for p in parts]
    if len(solids) == 1:
        return solids[0]
    if op == "union":
        return shapes.Union(*solids)
    if op == "intersection":
        return shapes.Intersection(*solids)
    if op == "difference":
        return shapes.difference(solids[0], *solids[1:])
    raise GeometryError(f"{what}.op = {op!r}: use union, intersection or difference")


#: Constraints built in this process, by their description: a run builds its constraint once
#: (the scenario's check builds it, the interpreter and the plots take the same object). A
#: constraint is immutable once built, so sharing it is safe.
_BUILT: dict[str, Constraint] = {}
_BUILT_MAX = 8


def build_from_spec(c: dict[str, Any], what: str = "constraint") -> Constraint:
    """The constraint of description `c`, built once per process for each description."""
    key = json.dumps([c, what], sort_keys=True, default=str)
    found = _BUILT.get(key)
    if found is None:
        found = _build(c, what)
        if len(_BUILT) >= _BUILT_MAX:
            _BUILT.pop(next(iter(_BUILT)))
        _BUILT[key] = found
    return found


def _build(c: dict[str, Any], what: str) -> Constraint:
    kind = c["type"]
    width = c["zone2_width_m"]
    inner: Constraint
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
        inner = SolidConstraint(solid_shape(c.get("op", "union"), c["parts"], what), width, what=what)
    elif kind == "mesh":
        from knee_ctl.constraint.mesh import build_mesh_constraint

        inner = build_mesh_constraint(c, what)
    else:
        raise GeometryError(f"{what}.type = {kind!r}: unknown constraint type")
    frame = c.get("frame")
    if not frame:
        return inner
    rx, ry, rz = (math.radians(a) for a in frame["rotation_deg"])
    return Placed(inner, frame["origin_m"], rotation_matrix(rx, ry, rz))
