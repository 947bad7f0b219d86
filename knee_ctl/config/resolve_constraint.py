"""The scenario's [constraint] resolved: its parts in metres, the boundary against the arm's
reach and the monitor's region, and a plan stated as the surface to leave offset by the
cutter (as CAM software does)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from knee_ctl.arm.kinematics import Arm
from knee_ctl.config import schema as s
from knee_ctl.config.errors import ScenarioError
from knee_ctl.config.units import points_m, z_range
from knee_ctl.constraint import Constraint, GeometryError
from knee_ctl.constraint.spec import build_from_spec, dome_parts


def circle_points(radius_m: float, n: int = 36) -> np.ndarray:
    """Control points whose closed B-spline lies on the circle (knots exactly, between within ~1e-6 R).

    A uniform cubic B-spline's knot is (P_{i−1} + 4P_i + P_{i+1})/6, so control points on a
    circle of radius R·6/(4 + 2cos(2π/n)) put the knots on the circle of radius R.
    """
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    rc = radius_m * 6.0 / (4.0 + 2.0 * math.cos(2 * math.pi / n))
    return np.column_stack((rc * np.cos(a), rc * np.sin(a)))


def _part(p: s.PartBase | s.ConstraintBase, kind: str, name: str) -> dict[str, Any]:
    """One solid primitive's SI description, in the constraint's own frame."""
    offset = [x * 1e-3 for x in getattr(p, "offset_mm", (0.0, 0.0, 0.0))]
    out: dict[str, Any] = {"kind": kind, "offset_m": offset}
    if isinstance(p, (s.ColumnPart, s.Column)):
        out.update(radius_m=p.radius_mm * 1e-3, z_range_m=z_range(p.z_range_mm, f"{name}.z_range_mm"))
    elif isinstance(p, (s.ConePart, s.Cone)):
        out.update(radius_top_m=p.radius_top_mm * 1e-3, radius_bottom_m=p.radius_bottom_mm * 1e-3, z_range_m=z_range(p.z_range_mm, f"{name}.z_range_mm"))
    elif isinstance(p, (s.HemispherePart, s.Hemisphere)):
        out.update(radius_m=p.radius_mm * 1e-3, up=p.facing == "up")
        offset[2] += p.z_mm * 1e-3
    elif isinstance(p, s.BallPart):
        out.update(radius_m=p.radius_mm * 1e-3)
    return out


def resolve_constraint(con: s.Constraint, start: tuple[float, float, float], arm: Arm, base: Path = Path("."), margin_m: float = 3e-3) -> tuple[dict[str, Any], Constraint, float | None]:
    """[constraint]: any type, in its own frame (origin at `centre_mm` and the start height,
    rotated by `rotation_deg`); returns its SI description, the object, and its radius (the
    hand's default boundary radius) where it has one."""
    ctype = str(type(con).__struct_config__.tag)
    if con.centre_mm == "start":
        centre = (float(start[0]), float(start[1]))
    else:
        centre = (con.centre_mm[0] * 1e-3, con.centre_mm[1] * 1e-3)
    origin = [centre[0], centre[1], float(start[2])]
    rot = np.array(con.rotation_deg, dtype=float)
    width = con.zone2_width_mm * 1e-3
    spec: dict[str, Any] = {"shape": ctype, "centre_m": list(centre), "zone2_width_m": width, "delta_r_m": con.delta_r_mm * 1e-3}
    frame = {"origin_m": origin, "rotation_deg": rot.tolist()}
    radius = None
    if isinstance(con, (s.Circle, s.Polygon, s.Slices)):
        # 5.1.1 note 3: the points are moved into the robot's frame before the table is built;
        # a tilt leaves the slices no longer horizontal, so a tilted volume is placed instead.
        tilted = bool(np.any(rot[:2] != 0.0))
        yaw = math.radians(rot[2])
        turn = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        shift = np.zeros(2) if tilted else np.array(centre)
        z0 = 0.0 if tilted else float(start[2])

        def place(rel: np.ndarray) -> np.ndarray:
            out: np.ndarray = rel + shift if tilted else rel @ turn.T + shift
            return out

        spec.update(type="closed-volume", circle_radius_m=None, frame=frame if tilted else None)
        if tilted:
            spec["centre_m"] = [0.0, 0.0]
        if isinstance(con, (s.Circle, s.Polygon)):
            if isinstance(con, s.Circle):
                radius = con.radius_mm * 1e-3
                if width >= radius:
                    raise ScenarioError(f"constraint: zone II ({width * 1e3:g} mm) is as wide as the circle's radius; make zone2_width_mm smaller than radius_mm")
                spec["circle_radius_m"] = radius
                rel = circle_points(radius)
            else:
                rel = points_m(con.points_mm)
            z_rel = z_range(con.z_range_mm, "constraint.z_range_mm")
            spec.update(points_m=place(rel).tolist(), z_range_m=[z0 + z_rel[0], z0 + z_rel[1]])
        else:
            slices = []
            for i, sl in enumerate(con.slices):
                if (sl.radius_mm is None) == (sl.points_mm is None):
                    raise ScenarioError(f"constraint.slices[{i}]: give either points_mm or radius_mm")
                rel = circle_points(sl.radius_mm * 1e-3) if sl.radius_mm is not None else points_m(sl.points_mm or ())
                slices.append({"z_m": z0 + sl.z_mm * 1e-3, "points_m": place(rel).tolist()})
            # Order and spacing (5.1.1 note 2) are the closed volume's own checks, at build.
            spec.update(slices=slices, z_range_m=[slices[0]["z_m"], slices[-1]["z_m"]])
    elif isinstance(con, s.Trajectory):
        pts = points_m(con.points_mm)
        if pts.shape[1] == 2:
            pts = np.column_stack((pts, np.zeros(len(pts))))
        limit = con.length_limit_mm * 1e-3 if con.length_limit_mm is not None else None
        spec.update(type="trajectory", path_m=pts.tolist(), width_m=con.width_mm * 1e-3, length_limit_m=limit, smooth=con.smooth, frame=frame)
    elif isinstance(con, s.Point):
        spec.update(type="point", point_m=[x * 1e-3 for x in con.point_mm], capture_radius_m=con.capture_radius_mm * 1e-3, free_radius_m=con.free_radius_mm * 1e-3, frame=frame)
    elif isinstance(con, s.Dome):
        radius = con.radius_mm * 1e-3
        z_rel = z_range(con.z_range_mm, "constraint.z_range_mm")
        dome_r = con.dome_radius_mm * 1e-3
        if dome_r >= radius:
            raise ScenarioError(f"constraint.dome_radius_mm = {dome_r * 1e3:g}: the dome is as wide as the column; make it smaller than radius_mm ({radius * 1e3:g})")
        spec.update(type="solid", op="difference", parts=dome_parts(radius, z_rel, dome_r), frame=frame)
    elif isinstance(con, s.Composite):
        parts = [_part(p, str(type(p).__struct_config__.tag), f"constraint.parts[{i}]") for i, p in enumerate(con.parts)]
        spec.update(type="solid", op=con.op, parts=parts, frame=frame)
    elif isinstance(con, s.Mesh):
        from knee_ctl.constraint.mesh import file_sha256

        path = Path(con.file) if Path(con.file).is_absolute() else base / con.file
        try:
            digest = file_sha256(path)
        except OSError as e:
            raise ScenarioError(f"constraint.file = {con.file!r}: cannot be read ({e.strerror}); check the path (relative to the scenario file)") from None
        # The table covers the monitor's reach (2.4 layer 3); the file's hash ties every
        # process's build to the mesh that was checked here.
        spec.update(type="mesh", file=str(path.resolve()), sha256=digest, scale_to_m=1e-3 if con.units == "mm" else 1.0, side=con.side, table_margin_m=margin_m, frame=frame)
    else:  # a single primitive: column, cone, hemisphere
        part = _part(con, ctype, "constraint")
        if isinstance(con, s.Column):
            radius = part["radius_m"]
        spec.update(type="solid", op="union", parts=[part], frame=frame)
    try:
        built = build_from_spec(spec)
    except GeometryError as e:
        raise ScenarioError(str(e)) from None
    reg = built.monitor_region()
    for z in np.linspace(reg["z_min_m"], reg["z_max_m"], 5):
        for _, line in built.outline(float(z)):
            rho = np.hypot(line[:, 0], line[:, 1])
            far = line[(rho < abs(arm.l1_m - arm.l2_m) + 1e-3) | (rho > arm.l1_m + arm.l2_m - 1e-3)]
            if len(far):
                raise ScenarioError(
                    f"constraint: the boundary leaves the arm's reach (for example at ({far[0][0] * 1e3:.1f}, {far[0][1] * 1e3:.1f}) mm; "
                    f"reach is {abs(arm.l1_m - arm.l2_m) * 1e3:.0f}–{(arm.l1_m + arm.l2_m) * 1e3:.0f} mm from the base); move or shrink it"
                )
    return spec, built, radius


def offset_for_cutter(con: s.Constraint, cutter: s.Cutter) -> s.Constraint:
    """The constraint the cutter's centre obeys when [constraint] is the surface to leave
    (plan = "surface"): inward by the cutter's radius sideways, and up from the floor by what
    reaches below the point (a ball's radius; nothing for an end mill's flat end). Exact for a
    ball; for an end mill the walls are exact, and a dome or a trajectory's round floor is left
    a little thicker (the flat end cannot follow a curve below it). The cutter must fit the
    constraint's narrowest part."""
    d = cutter.diameter_mm
    r_c = d / 2
    below = r_c if isinstance(cutter, s.BallCutter) else 0.0
    name = f"cutting.cutter.diameter_mm = {d:g}"
    alternative = 'use a smaller cutter or plan = "centre" (the constraint for the cutter\'s centre)'

    def floor(z: tuple[float, float]) -> tuple[float, float]:
        return (z[0] + below, z[1])

    if isinstance(con, (s.Circle, s.Column)):
        if con.radius_mm - r_c <= con.zone2_width_mm:
            raise ScenarioError(
                f'{name}: larger than the constraint\'s narrowest part for plan = "surface": its centre would keep within '
                f"{con.radius_mm - r_c:g} mm of the axis, no wider than zone II ({con.zone2_width_mm:g} mm); {alternative}, or a wider {type(con).__struct_config__.tag} (constraint.radius_mm)"
            )
        return msgspec.structs.replace(con, radius_mm=con.radius_mm - r_c, z_range_mm=floor(con.z_range_mm))
    if isinstance(con, s.Trajectory):
        if con.width_mm - d <= 2 * con.zone2_width_mm:
            room = "no wider than the cutter" if con.width_mm <= d else f"leaving its centre {con.width_mm - d:g} mm, not more than twice zone II ({2 * con.zone2_width_mm:g} mm)"
            raise ScenarioError(
                f'{name}: larger than the constraint\'s narrowest part for plan = "surface": the groove is {con.width_mm:g} mm wide (constraint.width_mm), {room}; {alternative}, or a wider groove'
            )
        return msgspec.structs.replace(con, width_mm=con.width_mm - d)
    if isinstance(con, s.Dome):
        gap = con.radius_mm - con.dome_radius_mm
        if gap <= d:
            raise ScenarioError(
                f'{name}: larger than the constraint\'s narrowest part for plan = "surface": the gap of {gap:g} mm between the dome '
                f"(constraint.dome_radius_mm) and the column's wall; {alternative}, or a smaller dome"
            )
        return msgspec.structs.replace(con, radius_mm=con.radius_mm - r_c, dome_radius_mm=con.dome_radius_mm + r_c, z_range_mm=floor(con.z_range_mm))
    kind = type(con).__struct_config__.tag
    raise ScenarioError(f'cutting.plan = "surface": the host offsets circle, column, trajectory and dome constraints by the cutter, not a {kind}; state it for the cutter\'s centre (plan = "centre")')
