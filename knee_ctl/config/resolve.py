"""From the checked scenario file (its own units) to the resolved scenario (SI).

The field checks are the schema's (:mod:`knee_ctl.config.check`); what is left here are the
checks between fields (Ts2 against Ts1, the boundary against the arm's reach, the gains
against eqs. 4.50/4.51 and the target's bounds) and the conversions: gains in controller units
(the DAC input, 0.135 N·m each on joints 1–2, eq. 4.71) become SI.
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from knee_ctl import _native
from knee_ctl.arm.kinematics import Arm
from knee_ctl.arm.rig_model import IoScales, RigModel, decode_rig
from knee_ctl.config import input_bounds as inputs
from knee_ctl.config import resolved as r
from knee_ctl.config import schema as s
from knee_ctl.config import target_limits
from knee_ctl.config.can_spec import CanSpecError, parse_can_spec
from knee_ctl.config.errors import ScenarioError
from knee_ctl.config.resolved import encode_json
from knee_ctl.constraint import Constraint, GeometryError
from knee_ctl.constraint.spec import build_from_spec, dome_parts

#: Controller units per DAC volt: the thesis's DAC input ±100 spans ±10 V.
UNITS_PER_VOLT = 10.0
#: Grams-weight in newtons: the thesis's force unit (6.2.2, Fig. 7.20).
GW_N = 9.80665e-3


def _vec3(a: Any) -> r.Vec3:
    v = [float(x) for x in a]
    return (v[0], v[1], v[2])


def _vec2(a: Any) -> r.Vec2:
    v = [float(x) for x in a]
    return (v[0], v[1])


def _rig_text(rig: s.Rig, base: Path) -> str:
    if rig.file == "thesis":
        return str(_native.default_rig_toml())
    p = Path(rig.file) if Path(rig.file).is_absolute() else base / rig.file
    try:  # bounded here: the Rust parser quotes a bad line whole and recurses into arrays
        text = inputs.read_text(p, inputs.RIG_MAX_BYTES, "rig file")
        inputs.toml_depth(text, inputs.TOML_MAX_DEPTH, f"rig file {p}")
        inputs.check_tree(tomllib.loads(text), f"rig file {p}", inputs.TOML_MAX_DEPTH, inputs.TOML_MAX_ARRAY)
    except inputs.InputError as e:
        raise ScenarioError(str(e)) from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"rig file {p}: not valid TOML ({inputs.one_line(str(e))}); fix the line it names") from None
    return text


def circle_points(radius_m: float, n: int = 36) -> np.ndarray:
    """Control points whose closed B-spline lies on the circle (knots exactly, between within ~1e-6 R).

    A uniform cubic B-spline's knot is (P_{i−1} + 4P_i + P_{i+1})/6, so control points on a
    circle of radius R·6/(4 + 2cos(2π/n)) put the knots on the circle of radius R.
    """
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    rc = radius_m * 6.0 / (4.0 + 2.0 * math.cos(2 * math.pi / n))
    return np.column_stack((rc * np.cos(a), rc * np.sin(a)))


def _z_range(z_mm: tuple[float, float], name: str) -> list[float]:
    if not z_mm[1] > z_mm[0]:
        raise ScenarioError(f"{name} = {[float(z_mm[0]), float(z_mm[1])]}: must go from low to high")
    return [z_mm[0] * 1e-3, z_mm[1] * 1e-3]


def _points_m(points_mm: tuple[tuple[float, ...], ...]) -> np.ndarray:
    m: np.ndarray = np.array(points_mm, dtype=float) * 1e-3
    return m


def _part(p: s.PartBase | s.ConstraintBase, kind: str, name: str) -> dict[str, Any]:
    """One solid primitive's SI description, in the constraint's own frame."""
    offset = [x * 1e-3 for x in getattr(p, "offset_mm", (0.0, 0.0, 0.0))]
    out: dict[str, Any] = {"kind": kind, "offset_m": offset}
    if isinstance(p, (s.ColumnPart, s.Column)):
        out.update(radius_m=p.radius_mm * 1e-3, z_range_m=_z_range(p.z_range_mm, f"{name}.z_range_mm"))
    elif isinstance(p, (s.ConePart, s.Cone)):
        out.update(radius_top_m=p.radius_top_mm * 1e-3, radius_bottom_m=p.radius_bottom_mm * 1e-3, z_range_m=_z_range(p.z_range_mm, f"{name}.z_range_mm"))
    elif isinstance(p, (s.HemispherePart, s.Hemisphere)):
        out.update(radius_m=p.radius_mm * 1e-3, up=p.facing == "up")
        offset[2] += p.z_mm * 1e-3
    elif isinstance(p, s.BallPart):
        out.update(radius_m=p.radius_mm * 1e-3)
    return out


def _constraint(con: s.Constraint, start: tuple[float, float, float], arm: Arm, base: Path = Path("."), margin_m: float = 3e-3) -> tuple[dict[str, Any], Constraint, float | None]:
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
                rel = _points_m(con.points_mm)
            z_rel = _z_range(con.z_range_mm, "constraint.z_range_mm")
            spec.update(points_m=place(rel).tolist(), z_range_m=[z0 + z_rel[0], z0 + z_rel[1]])
        else:
            slices = []
            for i, sl in enumerate(con.slices):
                if (sl.radius_mm is None) == (sl.points_mm is None):
                    raise ScenarioError(f"constraint.slices[{i}]: give either points_mm or radius_mm")
                rel = circle_points(sl.radius_mm * 1e-3) if sl.radius_mm is not None else _points_m(sl.points_mm or ())
                slices.append({"z_m": z0 + sl.z_mm * 1e-3, "points_m": place(rel).tolist()})
            # Order and spacing (5.1.1 note 2) are the closed volume's own checks, at build.
            spec.update(slices=slices, z_range_m=[slices[0]["z_m"], slices[-1]["z_m"]])
    elif isinstance(con, s.Trajectory):
        pts = _points_m(con.points_mm)
        if pts.shape[1] == 2:
            pts = np.column_stack((pts, np.zeros(len(pts))))
        limit = con.length_limit_mm * 1e-3 if con.length_limit_mm is not None else None
        spec.update(type="trajectory", path_m=pts.tolist(), width_m=con.width_mm * 1e-3, length_limit_m=limit, smooth=con.smooth, frame=frame)
    elif isinstance(con, s.Point):
        spec.update(type="point", point_m=[x * 1e-3 for x in con.point_mm], capture_radius_m=con.capture_radius_mm * 1e-3, free_radius_m=con.free_radius_mm * 1e-3, frame=frame)
    elif isinstance(con, s.Dome):
        radius = con.radius_mm * 1e-3
        z_rel = _z_range(con.z_range_mm, "constraint.z_range_mm")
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


def resolve_rates(rates: s.Rates) -> r.Rates:
    """[rates] in SI, the host delay within a host period. Ts1 need not be a whole multiple of
    Ts2: the target then wakes the host at the first tick after each multiple of Ts1 (its
    own clock), every ⌊Ts1/Ts2⌋ or ⌊Ts1/Ts2⌋ + 1 ticks."""
    ts1_s = rates.ts1_ms * 1e-3
    # Divided, not multiplied: a whole number of µs is then the f64 nearest its value in
    # seconds, as the target's bounds are written (20 × 1e-6 is one ULP below 20 µs, and the
    # target reads it exactly).
    ts2_s = rates.ts2_us / 1e6
    equal_rates = rates.allow_equal_rates
    if equal_rates and abs(ts2_s - ts1_s) > 1e-12:
        raise ScenarioError("rates.allow_equal_rates: only for Ts2 = Ts1 (Fig. 6.11's study); remove it or set ts2_us = 1000 × ts1_ms")
    if ts2_s >= ts1_s and not equal_rates:
        raise ScenarioError(
            f"rates: Ts2 = {ts2_s * 1e6:g} µs is not shorter than Ts1 = {ts1_s * 1e3:g} ms; the inner loop must run faster than the host (with Ts2 = Ts1 the thesis's Fig. 6.11 goes unstable)"
        )
    k = ts1_s / ts2_s
    whole = abs(k - round(k)) <= 1e-6
    ticks = round(k) if whole else math.floor(k)
    if rates.host_delay_ticks > ticks:
        raise ScenarioError(f"rates.host_delay_ticks = {rates.host_delay_ticks}: must not exceed ⌊Ts1/Ts2⌋ = {ticks}")
    return r.Rates(ts1_s=ticks * ts2_s if whole else ts1_s, ts2_s=ts2_s, ticks_per_host=ticks, host_delay_ticks=rates.host_delay_ticks, lockstep_only=equal_rates, whole_ticks=whole)


def _at_most(name: str, v: float, hi: float) -> float:
    if v > hi:
        raise ScenarioError(f"strategy.{name} = {v}: must be at most {hi:g}")
    return v


def _strategy(st: s.Strategy, io: IoScales, rig: RigModel, ts1_s: float, effort_limit: r.Vec3) -> r.AnyStrategy:
    per_unit = np.array(io.effort_per_volt, dtype=float) / UNITS_PER_VOLT  # effort per controller unit (eq. 4.71)
    scale = per_unit if st.units == "controller" else np.ones(3)

    def joint(v: tuple[float, float, float]) -> r.Vec3:
        return _vec3(np.array(v) * scale)

    common: dict[str, Any] = {
        "kp_free": joint(st.kp_free),
        "kd_free": joint(st.kd_free),
        "kp_boundary": joint(st.kp_boundary),
        "kd_boundary": joint(st.kd_boundary),
        "inward_factor": st.inward_factor,
        "ki": joint(st.ki),
        "integral_limit": _vec3(st.integral_limit),
        "integral_distance_m": st.integral_distance_mm * 1e-3,
        "integral_at": st.integral_at,
        # Eq. 5.32's decoupling feed-forward (M*θ̈_d + h* + f* + c*), from the host's model of the rig
        # (knee_ctl.arm.dynamics); always on for "damping-decoupled", optional for the others (Fig. 6.14).
        "decoupling": st.decoupling,
        "friction_compensation": st.friction_compensation,
        "cutting_compensation_n_s_per_m": st.cutting_compensation_n_s_per_m,
        "decoupling_filter_s": st.decoupling_filter_ms * 1e-3,
        "model": rig,
        "ts1_s": ts1_s,
        "effort_limit": effort_limit,
    }
    if isinstance(st, s.ImplicitCartesian):
        # Cartesian gains, N/m and N·s/m ([normal, tangent] at the boundary), 5.3.1.2 / 7.3.2.
        return r.ImplicitCartesianConfig(
            **common,
            kpc_free=float(st.kpc_free * scale[0]),
            kdc_free=float(st.kdc_free * scale[0]),
            kpc_boundary=_vec2(np.array(st.kpc_boundary) * scale[0]),
            kdc_boundary=_vec2(np.array(st.kdc_boundary) * scale[0]),
            kp_floor=_vec2(np.array(st.kp_floor) * scale[:2]),
            kd_floor=_vec2(np.array(st.kd_floor) * scale[:2]),
            damping_ratio_min=st.damping_ratio_min,
        )
    if isinstance(st, s.Damping):
        if isinstance(st, s.DampingDecoupled) and not st.decoupling:
            raise ScenarioError('strategy.decoupling = false: "damping-decoupled" is modified damping with decoupling; use name = "damping" instead')
        # K_f in (m/s)/N; with units = "controller", the thesis's (mm/s)/gw (6.2.2: 0.02, 0.01).
        controller = st.units == "controller"
        kf_scale = 1e-3 / GW_N if controller else 1.0
        force_scale = GW_N if controller else 1.0  # f1, f2 of Fig. 7.20 in gw
        dead = st.force_dead_zone * force_scale if st.force_dead_zone is not None else s.FORCE_DEAD_ZONE_N
        sat = st.force_saturation * force_scale if st.force_saturation is not None else s.FORCE_SATURATION_N
        if sat <= dead:
            raise ScenarioError("strategy.force_saturation: must be above strategy.force_dead_zone (Fig. 7.20)")
        cls = r.DampingDecoupledConfig if isinstance(st, s.DampingDecoupled) else r.DampingConfig
        return cls(
            **common,
            kf_free=_at_most("kf_free", st.kf_free, 1.0 / kf_scale) * kf_scale,
            kf_boundary=_at_most("kf_boundary", st.kf_boundary, 1.0 / kf_scale) * kf_scale,
            force_dead_zone_n=dead,
            force_saturation_n=sat,
            normal_feedforward=st.normal_feedforward,
        )
    if isinstance(st, s.WallStrategy):
        # Its joint image Jᵀ b n nᵀ J is largest, b (l1 + l2)², with the arm stretched along n.
        reach = rig.arm.l1_m + rig.arm.l2_m
        b_max = min(target_limits.KD_MAX[0], target_limits.KD_MAX[1]) / reach**2
        if st.normal_damping_n_s_per_m > b_max:
            raise ScenarioError(f"strategy.normal_damping_n_s_per_m = {st.normal_damping_n_s_per_m:g}: its joint image would pass the target's K_d bound; give at most {b_max:.0f} N·s/m")
        return r.WallStrategyConfig(**common, normal_damping_n_s_per_m=st.normal_damping_n_s_per_m)
    return r.ImplicitJointConfig(**common)


def _mill_hand(h: s.MillHand, centre: tuple[float, float], start_z: float) -> r.MillHandConfig:
    """The milling hand in SI; its top relative to the start height, as the constraint's z."""
    if h.lag_mm <= h.margin_mm:
        raise ScenarioError(f"hand.lag_mm = {h.lag_mm:g}: must exceed hand.margin_mm = {h.margin_mm:g} (else the hand waits forever where the constraint holds the cutter short of a line's end)")
    hc = (h.centre_mm[0] * 1e-3, h.centre_mm[1] * 1e-3) if h.centre_mm is not None else centre
    return r.MillHandConfig(
        centre_m=(float(hc[0]), float(hc[1])),
        half_size_m=(h.half_size_mm[0] * 1e-3, h.half_size_mm[1] * 1e-3),
        round=h.round,
        bottom_half_size_m=None if h.bottom_half_size_mm is None else (h.bottom_half_size_mm[0] * 1e-3, h.bottom_half_size_mm[1] * 1e-3),
        top_m=start_z + h.top_mm * 1e-3,
        depth_m=h.depth_mm * 1e-3,
        layer_m=h.layer_mm * 1e-3,
        step_over_m=h.step_over_mm * 1e-3,
        feed_m_per_s=h.feed_mm_s * 1e-3,
        margin_m=h.margin_mm * 1e-3,
        stiffness_n_per_m=h.stiffness_n_per_m,
        damping_n_s_per_m=h.damping_n_s_per_m,
        force_limit_n=h.force_limit_n,
        lag_m=h.lag_mm * 1e-3,
        wait_s=h.wait_s,
        noise_n=h.noise_n,
        resample_s=h.resample_s,
        start_s=h.start_s,
    )


def _hand(h: s.Hand, centre: tuple[float, float], radius: float | None, shape: str, start_z: float = 0.0) -> r.AnyHand:
    if isinstance(h, s.MillHand):
        return _mill_hand(h, centre, start_z)
    if isinstance(h, s.SpringHand):  # and its alias eq5.49
        # Eq. 5.49: a spring-damper toward the hand position X_E2, which the live view's
        # mouse (or a script) sets at run time over the `hand` service.
        return r.SpringHandConfig(stiffness_n_per_m=h.stiffness_n_per_m, damping_n_s_per_m=h.damping_n_s_per_m, force_limit_n=h.force_limit_n)
    if isinstance(h, s.ScriptedHand):
        hc = (h.centre_mm[0] * 1e-3, h.centre_mm[1] * 1e-3) if h.centre_mm is not None else centre
        if h.boundary_radius_mm is not None:
            hr = h.boundary_radius_mm * 1e-3
        elif radius is not None:
            hr = radius
        else:
            raise ScenarioError(f"hand.boundary_radius_mm: eq. 6.17 needs the radius at which the hand turns along the boundary, and a {shape} constraint has no single radius; give it")
        if h.along_within_mm * 1e-3 >= hr:
            raise ScenarioError(f"hand.along_within_mm = {h.along_within_mm:g}: must be below the radius where the hand turns ({hr * 1e3:g} mm)")
        return r.ScriptedHandConfig(
            force_n=h.force_n, noise_n=h.noise_n, centre_m=(float(hc[0]), float(hc[1])), boundary_radius_m=hr, start_s=h.start_s, resample_s=h.resample_s, along_within_m=h.along_within_mm * 1e-3
        )
    return r.NoHandConfig()


def _workpiece(w: s.Workpiece) -> r.AnyWorkpiece:
    pose = {"position_m": _vec3([x * 1e-3 for x in w.position_mm]), "rotation_rad": _vec3([math.radians(a) for a in w.rotation_deg])}
    if isinstance(w, s.BlockWorkpiece):
        return r.BlockConfig(size_m=_vec3([x * 1e-3 for x in w.size_mm]), material=w.material, position_m=pose["position_m"], rotation_rad=pose["rotation_rad"])
    most = s._CUT["cortical_max_m"] * w.scale  # the cortex scales with the bone
    if w.cortical_thickness_mm * 1e-3 > most:
        raise ScenarioError(f"cutting.workpiece.cortical_thickness_mm = {w.cortical_thickness_mm:g}: must be at most {most * 1e3:g} mm at scale {w.scale:g} (10 mm times the scale); make it thinner")
    kind = r.FemurConfig if isinstance(w, s.FemurWorkpiece) else r.TibiaConfig
    return kind(
        scale=w.scale,
        cortical_thickness_m=w.cortical_thickness_mm * 1e-3,
        shaft_length_m=w.shaft_length_mm * 1e-3,
        position_m=pose["position_m"],
        rotation_rad=pose["rotation_rad"],
    )


def _cutter(c: s.Cutter) -> r.AnyCutter:
    if isinstance(c, s.EndMill):
        return r.EndMillConfig(diameter_m=c.diameter_mm * 1e-3, flute_length_m=c.flute_length_mm * 1e-3, flutes=c.flutes)
    return r.BallConfig(diameter_m=c.diameter_mm * 1e-3, flutes=c.flutes)


def _offset_for_cutter(con: s.Constraint, cutter: s.Cutter) -> s.Constraint:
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


def _registration(g: s.Registration | None, cutting: r.AnyCutting) -> r.RegistrationConfig | None:
    """[registration] in SI; it registers a bone, so it needs the material model's femur or tibia."""
    if g is None:
        return None
    if not isinstance(cutting, r.MaterialCuttingConfig) or isinstance(cutting.workpiece, r.BlockConfig):
        raise ScenarioError('registration: needs a bone to touch; set [cutting] model = "material" with a [cutting.workpiece] kind = "femur" or "tibia", or remove [registration]')
    if g.touches == "arm":
        cutter = cutting.cutter
        if not isinstance(cutter, r.BallConfig) or abs(cutter.radius_m - g.probe_radius_mm * 1e-3) > 1e-9:
            raise ScenarioError(
                f'registration.touches = "arm": the cutter\'s tip is the probe, so it must be a ball of radius registration.probe_radius_mm = {g.probe_radius_mm:g} mm; '
                f'set [cutting.cutter] kind = "ball", diameter_mm = {2 * g.probe_radius_mm:g}, or touches = "computed"'
            )
        if g.bump_translation_mm is not None or g.bump_rotation_deg is not None:
            raise ScenarioError('registration.bump_translation_mm / bump_rotation_deg: the arm touches the rig\'s bone, which does not move during a run; use touches = "computed" for a bump')
    return r.RegistrationConfig(
        touches=g.touches,
        landmarks=g.landmarks,
        surface_points=g.surface_points,
        probe_radius_m=g.probe_radius_mm * 1e-3,
        landmark_sigma_m=g.landmark_sigma_mm * 1e-3,
        noise_m=g.noise_mm * 1e-3,
        fit_rms_max_m=g.fit_rms_max_mm * 1e-3,
        checkpoint_max_m=g.checkpoint_max_mm * 1e-3,
        bump_translation_m=None if g.bump_translation_mm is None else _vec3(np.asarray(g.bump_translation_mm) * 1e-3),
        bump_rotation_rad=None if g.bump_rotation_deg is None else _vec3(np.radians(g.bump_rotation_deg)),
    )


def _displacement(d: s.Displacement | None) -> r.AnyDisplacement | None:
    """[cutting.displacement] in SI: radians and metres."""
    if d is None:
        return None
    if isinstance(d, s.GivenDisplacement):
        rot, tr = np.radians(d.rotation_deg), np.asarray(d.translation_mm) * 1e-3
        for name, v, most in (("rotation_deg", float(np.degrees(np.linalg.norm(rot))), 20.0), ("translation_mm", float(np.linalg.norm(tr) * 1e3), 20.0)):
            if v > most:
                raise ScenarioError(f"cutting.displacement.{name}: its size is {v:.2f}, over {most:g}; a displacement is a clamp's, not another bone's: make it smaller")
        return r.GivenDisplacementConfig(rotation_rad=_vec3(rot), translation_m=_vec3(tr))
    return r.DrawnDisplacementConfig(max_rotation_rad=float(np.radians(d.max_rotation_deg)), max_translation_m=d.max_translation_mm * 1e-3)


def _cutting(c: s.Cutting, arm: Arm, start: tuple[float, float, float]) -> tuple[r.AnyCutting, list[str]]:
    """[cutting] in SI, with the material model's checks between fields: the grid's memory
    (before anything is made), the workpiece within the arm's reach and clear of the cutter's
    start. Returns it and its warnings."""
    if isinstance(c, s.Eq618Cutting):
        return r.Eq618CuttingConfig(b_n_s_per_m=c.b_n_s_per_m), []
    m = c.materials
    cfg = r.MaterialCuttingConfig(
        workpiece=_workpiece(c.workpiece),
        cutter=_cutter(c.cutter),
        voxel_m=c.voxel_mm * 1e-3,
        spindle_rpm=c.cutter.rpm,
        specific_energy_j_per_m3=r.SpecificEnergies(foam=m.foam_j_per_mm3 * 1e9, cortical=m.cortical_j_per_mm3 * 1e9, cancellous=m.cancellous_j_per_mm3 * 1e9),
        thrust_share=c.thrust_share,
        ripple_share=c.ripple_share,
        lookahead_m=c.lookahead_mm * 1e-3,
        contact_stiffness_n_per_m=c.contact_stiffness_n_per_m,
        contact_damping_n_s_per_m=c.contact_damping_n_s_per_m,
        displacement=_displacement(c.displacement),
    )
    text = encode_json(cfg)
    try:
        grid: dict[str, Any] = _native.workpiece_grid(text)
    except _native.ConfigError as e:
        raise ScenarioError(inputs.one_line(str(e))) from None
    if grid["bytes"] > grid["budget_bytes"]:
        fits = grid["finest_voxel_m"]
        fix = f"use cutting.voxel_mm ≥ {fits * 1e3:.3f}, or a smaller workpiece" if fits is not None and fits <= s._CUT["voxel_m"][1] else "use a smaller workpiece"
        nx, ny, nz = grid["dims"]
        raise ScenarioError(
            f"cutting.voxel_mm = {c.voxel_mm:g}: the workpiece's grid of {nx} × {ny} × {nz} voxels needs {grid['bytes'] / 1e6:.1f} MB, over the {grid['budget_bytes'] >> 20} MiB budget; {fix}"
        )
    lo, hi = np.array(grid["lo_m"]), np.array(grid["hi_m"])
    # The box's footprint against the arm's annulus of reach: nothing of it within reach is refused.
    near = math.hypot(max(lo[0], 0.0, -hi[0]) if not lo[0] <= 0.0 <= hi[0] else 0.0, max(lo[1], 0.0, -hi[1]) if not lo[1] <= 0.0 <= hi[1] else 0.0)
    far = max(math.hypot(x, y) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]))
    inner, outer = abs(arm.l1_m - arm.l2_m), arm.l1_m + arm.l2_m
    if near > outer or far < inner:
        raise ScenarioError(
            f"cutting.workpiece.position_mm = {[round(x * 1e3, 3) for x in cfg.workpiece.position_m]}: the workpiece "
            f"(x {lo[0] * 1e3:.1f}–{hi[0] * 1e3:.1f}, y {lo[1] * 1e3:.1f}–{hi[1] * 1e3:.1f} mm) lies outside the arm's reach "
            f"({inner * 1e3:.0f}–{outer * 1e3:.0f} mm from the base); move it within reach"
        )
    warnings = []
    # The cutter's solid at the start against the workpiece's box: with the spindle stopped the
    # uncut material is a stiff contact, and a cutter started inside it is thrown out.
    rad = cfg.cutter.radius_m
    below, above = (rad, rad) if isinstance(cfg.cutter, r.BallConfig) else (0.0, cfg.cutter.flute_length_m)
    p = np.array(start)
    c_lo, c_hi = p - np.array([rad, rad, below]), p + np.array([rad, rad, above])
    if np.all(c_lo < hi) and np.all(c_hi > lo):
        what = f"the cutter at its start ({p[0] * 1e3:.1f}, {p[1] * 1e3:.1f}, {p[2] * 1e3:.1f}) mm"
        if isinstance(cfg.workpiece, r.BlockConfig) and not any(cfg.workpiece.rotation_rad):
            raise ScenarioError(
                f"cutting.workpiece.position_mm = {[round(x * 1e3, 3) for x in cfg.workpiece.position_m]}: {what} lies in the block "
                "(the stopped spindle's material is a stiff contact that would throw it out); place the block clear of the start"
            )
        warnings.append(f"cutting.workpiece: {what} may touch the workpiece (its box); if it does, the stopped spindle's contact throws it out — place the workpiece clear of the start")
    try:
        _native.check_cutting(text)  # the rig's own checks, as it will make them
    except _native.ConfigError as e:
        raise ScenarioError(inputs.one_line(str(e))) from None
    return cfg, warnings


def _peripherals(p: s.Peripherals) -> r.PeripheralsConfig:
    """[peripherals]: the handpiece's CAN bus and, for the simulated rig, its emulated devices."""
    if p.can not in ("none", "virtual"):
        try:
            parse_can_spec(p.can)
        except CanSpecError as e:
            raise ScenarioError(f"peripherals.can: {e}") from None
    for name, script in (("deadman", p.deadman), ("estop", p.estop)):
        if [t for t, _ in script] != sorted(t for t, _ in script):
            raise ScenarioError(f"peripherals.{name}: give a list of [time_s, pressed] pairs in time order, e.g. [[0.0, true], [2.0, false]]")
    return r.PeripheralsConfig(
        can=p.can,
        devices=p.devices,
        deadman=tuple((float(t), b) for t, b in p.deadman),
        estop=tuple((float(t), b) for t, b in p.estop),
        heartbeat_timeout_s=p.heartbeat_timeout_ms * 1e-3,
        service_timeout_s=p.service_timeout_ms * 1e-3,
        spindle_rpm=p.spindle_rpm,
    )


def _cpu(name: str, v: Any, auto: int | None) -> int | None:
    if v == "auto":
        return auto
    if v == "none":
        return None
    n = os.cpu_count() or 1
    if not 0 <= v < n:
        raise ScenarioError(f'realtime.{name} = {v!r}: give "auto", "none" or a CPU number from 0 to {n - 1}')
    return int(v)


def _realtime(t: s.Realtime, ts2_s: float) -> r.RealtimeConfig:
    """[realtime]: how the target and host processes ask the OS for real-time service (falls back with a
    warning where refused). "auto" pins the target to the last CPU and the host to the first
    when there are at least two."""
    n = os.cpu_count() or 1
    if t.spin_us > ts2_s * 1e6 * 0.9:
        raise ScenarioError(f"realtime.spin_us = {t.spin_us}: must be at most {ts2_s * 1e6 * 0.9:g} (0.9 × Ts2)")
    return r.RealtimeConfig(
        target_fifo_priority=t.target_fifo_priority or None,
        target_cpu=_cpu("target_cpu", t.target_cpu, n - 1 if n > 1 else None),
        host_cpu=_cpu("host_cpu", t.host_cpu, 0 if n > 1 else None),
        lock_memory=t.lock_memory,
        spin_us=t.spin_us,
    )


def joint_inertias(rig: RigModel, q: list[float]) -> list[float]:
    """The diagonal of M(q) (eq. 6.12) and the Z axis's mass: each joint's own inertia."""
    from knee_ctl.arm.dynamics import ArmDynamics

    return [float(x) for x in np.diag(ArmDynamics.from_rig(rig).mass_matrix(q))]


def _gain_bounds(safety: s.Safety, strategy: r.StrategyConfig, rig: RigModel, q0: list[float]) -> list[str]:
    """Eq. 4.50 (K_d ≥ 2√(M K_p) − K_c, no oscillation) and eq. 4.51 (K_p ≤ M ω_r²/4, the loop's
    natural frequency below half the mechanism's resonance) for the boundary gains of each
    joint, with M the joint's inertia at the start configuration. `gain_bounds` = "warn"
    (default: print and go on), "refuse", or "ignore"."""
    from knee_ctl.thesis.closed_form import critical_damping_min_kd, resonance_max_kp

    omega_r = 2 * math.pi * safety.resonance_hz
    viscous = [*rig.arm.viscous_nm_s_per_rad, rig.z_axis.viscous_n_s_per_m]
    found = []
    for j, m in enumerate(joint_inertias(rig, q0)):
        kp, kd = strategy.kp_boundary[j], strategy.kd_boundary[j]
        kd_min = critical_damping_min_kd(m, kp, viscous[j])
        kp_max = resonance_max_kp(m, omega_r)
        if kd < kd_min * (1 - 1e-9):
            found.append(f"strategy.kd_boundary[{j}] = {kd:g} is below eq. 4.50's damping bound {kd_min:.3g} (M = {m:.4g}): joint {j + 1} will oscillate; raise it")
        if kp > kp_max * (1 + 1e-9):
            found.append(f"strategy.kp_boundary[{j}] = {kp:g} is above eq. 4.51's resonance bound {kp_max:.4g} (M = {m:.4g}, resonance {omega_r / 2 / math.pi:g} Hz); lower it")
    if safety.gain_bounds == "refuse" and found:
        raise ScenarioError(found[0] + ' (or set safety.gain_bounds = "warn")')
    return found if safety.gain_bounds == "warn" else []


def _wall_stability(wall: s.Wall, volume: Constraint, strategy: r.AnyStrategy, rig: RigModel, target: r.TargetConfig) -> None:
    """[wall]'s gains against the stability of the wall's sampled loop at the scenario's Ts2 and
    computation delay, at the lightest boundary point (docs/wall.md, "Stability of the wall"):
    one spectral radius; refused, naming the field and the largest stable value, at ρ ≥ 1."""
    if not wall.enabled:
        return
    from knee_ctl import strategies
    from knee_ctl.tools import wall_stability as ws

    try:
        axis = ws.worst_axis(rig, volume, strategies.build(strategy))
    except ValueError:
        return  # no boundary point within reach: nothing for the wall to push against
    sampling = ws.Sampling(ts2_s=target.ts2_s, delay_ticks=target.compute_delay_ticks, velocity_filter_hz=target.velocity_filter_hz, velocity_window_s=target.velocity_window_s)
    problem = ws.check_wall(axis, sampling, wall.stiffness_n_per_m, wall.damping_n_s_per_m)
    if problem is not None:
        raise ScenarioError(problem)


#: The coupled check's results by its inputs: runs that differ only in seed, hand or duration
#: (the thesis's checks, sweeps) share one computation.
_COUPLED_CACHE: dict[str, Any] = {}


def _coupled_stability(safety: s.Safety, spec: dict[str, Any], volume: Constraint, strategy: r.AnyStrategy, rig: RigModel, target: r.TargetConfig) -> list[str]:
    """Zone III's gains against the coupled arm's sampled loop at every boundary configuration
    within reach (knee_ctl/tools/zone_stability.py): a warning, or with `coupled_stability` =
    "refuse" the scenario refused, at ρ ≥ 1."""
    if safety.coupled_stability == "ignore":
        return []
    from knee_ctl import strategies
    from knee_ctl.tools import zone_stability as zs

    sampling = (target.ts2_s, target.compute_delay_ticks, target.velocity_filter_hz, target.velocity_window_s)
    key = json.dumps([rig, spec, encode_json(strategy), sampling], sort_keys=True, default=str)
    if key not in _COUPLED_CACHE:
        if len(_COUPLED_CACHE) >= 64:
            _COUPLED_CACHE.pop(next(iter(_COUPLED_CACHE)))
        _COUPLED_CACHE[key] = zs.zone_iii(rig, volume, strategies.build(strategy), *sampling)
    found = _COUPLED_CACHE[key]
    if found is None or found.spectral_radius < zs.RHO_MAX:
        return []
    if safety.coupled_stability == "refuse":
        raise ScenarioError(found.message() + ' (or set safety.coupled_stability = "warn")')
    return [found.message()]


def _monitor(safety: s.Safety, constraint: Constraint, arm: Arm) -> r.Monitor:
    """[safety]: the target's own checks (2.4 layers 1 and 3) — the force limit, and the position
    monitor's region: the constraint's bounding cylinder, `monitor_margin_mm` beyond it."""
    margin = safety.monitor_margin_mm * 1e-3
    reg = constraint.monitor_region()
    region = r.Region(centre_m=_vec2(reg["centre_m"]), radius_m=float(reg["radius_m"]) + margin, z_min_m=float(reg["z_min_m"]) - margin, z_max_m=float(reg["z_max_m"]) + margin)
    return r.Monitor(force_limit_n=safety.force_limit_n, region=region, l1_m=arm.l1_m, l2_m=arm.l2_m)


def _friction(fc: s.FrictionCompensation) -> r.FrictionModel | None:
    """[friction_compensation] as the target's model; its two efforts are required when it is on."""
    if not fc.enabled:
        return None
    for key in ("coulomb_effort", "stiction_effort"):
        if getattr(fc, key) is None:
            raise ScenarioError(f"friction_compensation.{key}: required with enabled = true; run `knee-ctl identify --friction` on the rig and paste the table it prints")
    assert fc.coulomb_effort is not None and fc.stiction_effort is not None
    for j in range(3):
        if fc.stiction_effort[j] < fc.coulomb_effort[j]:
            raise ScenarioError(
                f"friction_compensation.stiction_effort[{j}] = {fc.stiction_effort[j]:g}: below coulomb_effort[{j}] = {fc.coulomb_effort[j]:g}; break-away is at least the sliding friction"
            )
    return r.FrictionModel(coulomb_effort=_vec3(fc.coulomb_effort), stiction_effort=_vec3(fc.stiction_effort), velocity_band=_vec3(fc.velocity_band), share=fc.share)


def _target(tg: s.Target, rates: r.Rates, io: IoScales, monitor: r.Monitor, peripherals: r.PeripheralsConfig, wall: s.Wall, friction: r.FrictionModel | None) -> r.TargetConfig:
    ts2_s = rates.ts2_s
    effort_max = target_limits.dac_effort_max(io.effort_per_volt, io.dac_full_scale_v, io.dac_bits)
    for j in range(3):
        if tg.effort_limit[j] > effort_max[j]:
            raise ScenarioError(f"target.effort_limit[{j}] = {tg.effort_limit[j]:g}: exceeds what the DAC can command ({effort_max[j]:.2f})")
    if tg.velocity_filter_hz > 0.5 / ts2_s:
        raise ScenarioError(f"target.velocity_filter_hz = {tg.velocity_filter_hz}: must be at most {0.5 / ts2_s:g} (half the inner rate, 1/(2·Ts2))")
    lo_us, hi_us = ts2_s * 1e6, min(target_limits.VELOCITY_WINDOW_S_MAX, target_limits.VELOCITY_WINDOW_TICKS_MAX * ts2_s) * 1e6
    if not lo_us <= tg.velocity_window_us <= hi_us:
        raise ScenarioError(
            f"target.velocity_window_us = {tg.velocity_window_us}: must be between Ts2 = {lo_us:g} and {hi_us:g} µs "
            f"({target_limits.VELOCITY_WINDOW_TICKS_MAX} ticks, at most {target_limits.VELOCITY_WINDOW_S_MAX * 1e3:g} ms)"
        )
    bounds = r.Bounds(
        kp_max=target_limits.KP_MAX,
        kd_max=target_limits.KD_MAX,
        ki_max=target_limits.KI_MAX,
        effort_max=effort_max,
        watchdog_min_s=target_limits.WATCHDOG_S_MIN,
        watchdog_max_s=target_limits.WATCHDOG_S_MAX,
        # A wall the scenario asks for is the most the target takes; without one, none.
        wall_stiffness_max_n_per_m=wall.stiffness_n_per_m if wall.enabled else 0.0,
        wall_damping_max_n_s_per_m=wall.damping_n_s_per_m if wall.enabled else 0.0,
    )
    # The target reads the handpiece service itself (2.4, layer 2) when the run has one.
    handpiece_timeout_s = None if peripherals.can == "none" else peripherals.service_timeout_s
    return r.TargetConfig(
        ts2_s=ts2_s,
        ticks_per_host=rates.ticks_per_host,
        ts1_s=None if rates.whole_ticks else rates.ts1_s,
        compute_delay_ticks=tg.compute_delay_ticks,
        velocity_filter_hz=tg.velocity_filter_hz,
        velocity_window_s=tg.velocity_window_us / 1e6,
        handpiece_timeout_s=handpiece_timeout_s,
        bounds=bounds,
        io=io,
        monitor=monitor,
        friction=friction,
        wall_hand_force_share=wall.hand_force_share if wall.enabled else 0.0,
    )


def resolve_scenario(sc: s.Scenario, base: Path) -> r.Resolved:
    """The checked scenario file `sc` (relative paths from `base`) in SI, with the checks
    between fields."""
    rates = resolve_rates(sc.rates)
    rig_toml = _rig_text(sc.rig, base)
    try:
        rig = decode_rig(_native.parse_rig(rig_toml))
    except _native.ConfigError as e:
        raise ScenarioError(inputs.one_line(str(e))) from None
    except msgspec.ValidationError as e:
        raise ScenarioError(f"rig.file = {sc.rig.file!r}: its driver describes a robot this host cannot model ({e}); a scenario needs a three-axis arm rig (as thesis-3dof)") from None
    arm = Arm(rig.arm.l1_m, rig.arm.l2_m)
    q0 = list(rig.q0)
    start = arm.forward(q0)

    plan = None
    if isinstance(sc.cutting, s.MaterialCutting):
        stated_spec, cuts = None, sc.cutting
        if cuts.plan == "surface":
            # The cutter's centre obeys the surface to leave offset inward by the cutter.
            stated_spec = _constraint(sc.constraint, start, arm, base, sc.safety.monitor_margin_mm * 1e-3)[0]
            sc = msgspec.structs.replace(sc, constraint=_offset_for_cutter(sc.constraint, cuts.cutter))
        plan = r.PlanConfig(stated=cuts.plan, constraint=stated_spec)
    constraint, volume, radius = _constraint(sc.constraint, start, arm, base, sc.safety.monitor_margin_mm * 1e-3)
    at_start = volume.query(*start)
    if at_start.zone == 3:
        # The first cycle would pull the cutter onto the boundary: a jump.
        raise ScenarioError(
            f"constraint: the cutter's start ({start[0] * 1e3:.1f}, {start[1] * 1e3:.1f}, {start[2] * 1e3:.1f}) mm is in zone III, "
            f"{-at_start.distance_m * 1e3:.2f} mm past the boundary; move the constraint (centre_mm, points_mm) so that the start is inside it"
        )
    io = rig.io
    effort_limit = _vec3(sc.target.effort_limit)
    strategy = _strategy(sc.strategy, io, rig, rates.ts1_s, effort_limit)
    hand = _hand(sc.hand, (constraint["centre_m"][0], constraint["centre_m"][1]), radius, constraint["shape"], float(start[2]))
    monitor = _monitor(sc.safety, volume, arm)
    peripherals = _peripherals(sc.peripherals)
    # The wall strategy is the free zone's gains and the wall: [wall] is on with it.
    wall = sc.wall if sc.wall.enabled or not isinstance(sc.strategy, s.WallStrategy) else msgspec.structs.replace(sc.wall, enabled=True)
    friction = _friction(sc.friction_compensation)
    target = _target(sc.target, rates, io, monitor, peripherals, wall, friction)
    _wall_stability(wall, volume, strategy, rig, target)
    realtime = _realtime(sc.realtime, rates.ts2_s)
    cutting, cutting_warnings = _cutting(sc.cutting, arm, (float(start[0]), float(start[1]), float(start[2])))
    warnings = list(cutting_warnings)
    if isinstance(hand, r.MillHandConfig) and isinstance(cutting, r.MaterialCuttingConfig) and hand.step_over_m >= cutting.cutter.diameter_m:
        raise ScenarioError(
            f"hand.step_over_mm = {hand.step_over_m * 1e3:g}: must be under the cutter's diameter "
            f"(cutting.cutter.diameter_mm = {cutting.cutter.diameter_m * 1e3:g}), or the raster leaves ridges uncut between its lines"
        )
    if isinstance(hand, r.SpringHandConfig) and hand.force_limit_n >= monitor.force_limit_n:
        warnings.append(
            f"hand.force_limit_n = {hand.force_limit_n:g} N reaches safety.force_limit_n = {monitor.force_limit_n:g} N: "
            "a hard pull will put the robot in the safe state (cause force); lower it to feel the constraint instead"
        )
    if wall.enabled and wall.hand_force_share > 0.0 and isinstance(strategy, r.DampingConfig) and strategy.normal_feedforward:
        # 5.41's θ̇_d2 is the torque −Jᵀ F_n through the law's K_d; the wall's take-up is the
        # same −F_n at the inner rate. Both would cancel the push twice and hold the cutter
        # F/k inside the plane.
        strategy = msgspec.structs.replace(strategy, normal_feedforward=False)
        warnings.append(
            "strategy.normal_feedforward: off with [wall] hand_force_share > 0, which takes up the hand's outward push in the target "
            "(eq. 5.39 at the inner rate); with both the push is cancelled twice. Set strategy.normal_feedforward = false, "
            "or wall.hand_force_share = 0 to keep 5.41"
        )
    warnings = _gain_bounds(sc.safety, strategy, rig, q0) + _coupled_stability(sc.safety, constraint, volume, strategy, rig, target) + warnings
    for key, lim in (("kp_boundary", target_limits.KP_MAX), ("kd_boundary", target_limits.KD_MAX), ("kp_free", target_limits.KP_MAX), ("kd_free", target_limits.KD_MAX)):
        gains = getattr(strategy, key)
        for j in range(3):
            if gains[j] > lim[j]:
                raise ScenarioError(f"strategy.{key}[{j}] = {gains[j]:g} (SI): above the target's bound {lim[j]:g}; lower it")
    try:
        _native.check_target_config(encode_json(target))
    except _native.ConfigError as e:
        raise ScenarioError(str(e)) from None
    return r.Resolved(
        seed=sc.seed,
        duration_s=sc.duration_s,
        rates=rates,
        rig_toml=rig_toml,
        rig=rig,
        constraint=constraint,
        strategy=strategy,
        hand=hand,
        cutting=cutting,
        target=target,
        interpreter=r.InterpreterSettings(
            watchdog_s=sc.target.watchdog_ms * 1e-3,
            effort_limit=effort_limit,
            cutter=sc.target.cutter,
            wall=r.WallSettings(stiffness_n_per_m=wall.stiffness_n_per_m, damping_n_s_per_m=wall.damping_n_s_per_m, lead_s=0.5 * rates.ts1_s) if wall.enabled else None,
        ),
        realtime=realtime,
        peripherals=peripherals,
        warnings=tuple(warnings),
        plan=plan,
        registration=_registration(sc.registration, cutting),
    )
