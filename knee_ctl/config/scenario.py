"""Scenario files: load, validate at the edge, resolve to SI.

Every field is checked once, here, with a message that names it and says how to fix it;
after this nothing downstream sees an unchecked value. Thesis units are converted here:
gains in controller units (the DAC input, 0.135 N·m each on joints 1–2, eq. 4.71) become SI.
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from knee_ctl import _native
from knee_ctl.constraint import Constraint, GeometryError
from knee_ctl.constraint.spec import build_from_spec, dome_parts
from knee_ctl.control.interpreter import Interpreter, InterpreterConfig
from knee_ctl.control.kinematics import Arm
from knee_ctl import strategies
from knee_ctl.strategies import NAMES as STRATEGY_NAMES

#: Controller units per DAC volt: the thesis's DAC input ±100 spans ±10 V.
UNITS_PER_VOLT = 10.0
_MISSING = object()

#: The spring hand of eq. 5.49 that `knee-ctl run --live` uses when the scenario has none:
#: 1000 N/m pulls through the joints' stiction (≈ 3 N at the cutter) within 3 mm; the force
#: limit stays below the target's default safe level (safety.force_limit_n = 25 N).
SPRING_HAND = {"model": "spring", "stiffness_n_per_m": 1000.0, "damping_n_s_per_m": 5.0, "force_limit_n": 15.0}


class ScenarioError(ValueError):
    """A scenario file or one of its fields is invalid; the message names it."""


def default_scenario_text() -> str:
    return resources.files("knee_ctl").joinpath("scenarios/default.toml").read_text()


class _Table:
    """Typed, named access to one TOML table; unknown keys are an error."""

    #: When a set, every field read is added to it as its dotted name (the README's scenario
    #: reference is checked against it).
    fields_read: set[str] | None = None

    def __init__(self, data: Any, path: str):
        if not isinstance(data, dict):
            raise ScenarioError(f"{path}: must be a table")
        self.data, self.path, self.used = data, path, set()

    def _name(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def get(self, key: str, default: Any = _MISSING) -> Any:
        self.used.add(key)
        if _Table.fields_read is not None:
            _Table.fields_read.add(self._name(key))
        if key in self.data:
            return self.data[key]
        if default is _MISSING:
            raise ScenarioError(f"{self._name(key)}: missing; add it to the scenario file")
        return default

    def has(self, key: str) -> bool:
        return key in self.data

    def num(self, key: str, default: Any = _MISSING, *, lo: float | None = None, hi: float | None = None, positive: bool = False) -> float:
        v = self.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ScenarioError(f"{self._name(key)} = {v!r}: must be a number")
        v = float(v)
        if not math.isfinite(v):
            raise ScenarioError(f"{self._name(key)} = {v}: must be finite (no nan or inf)")
        if positive and v <= 0:
            raise ScenarioError(f"{self._name(key)} = {v}: must be positive")
        if lo is not None and v < lo:
            raise ScenarioError(f"{self._name(key)} = {v}: must be at least {lo}")
        if hi is not None and v > hi:
            raise ScenarioError(f"{self._name(key)} = {v}: must be at most {hi}")
        return v

    def integer(self, key: str, default: Any = _MISSING, *, lo: int | None = None, hi: int | None = None) -> int:
        v = self.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ScenarioError(f"{self._name(key)} = {v!r}: must be a whole number")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise ScenarioError(f"{self._name(key)} = {v}: must be between {lo} and {hi}")
        return v

    def vec(self, key: str, n: int, default: Any = _MISSING, *, nonneg: bool = False) -> np.ndarray:
        v = self.get(key, default)
        if not isinstance(v, list) or len(v) != n or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v):
            raise ScenarioError(f"{self._name(key)} = {v!r}: must be a list of {n} numbers")
        a = np.array(v, dtype=float)
        if not np.all(np.isfinite(a)):
            raise ScenarioError(f"{self._name(key)} = {v!r}: every entry must be finite (no nan or inf)")
        if nonneg and np.any(a < 0):
            raise ScenarioError(f"{self._name(key)} = {v!r}: entries must be zero or positive")
        return a

    def choice(self, key: str, choices: tuple[str, ...], default: Any = _MISSING) -> str:
        v = self.get(key, default)
        if v not in choices:
            raise ScenarioError(f"{self._name(key)} = {v!r}: must be one of {', '.join(choices)}")
        return v

    def flag(self, key: str, default: Any = _MISSING) -> bool:
        v = self.get(key, default)
        if not isinstance(v, bool):
            raise ScenarioError(f"{self._name(key)} = {v!r}: must be true or false")
        return v

    def table(self, key: str, default: Any = _MISSING) -> _Table:
        return _Table(self.get(key, default), self._name(key))

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            where = f"[{self.path}]" if self.path else "the top level"
            raise ScenarioError(f"{where} has unknown field(s) {', '.join(unknown)}; check the spelling against the scenario reference in the README")


def load(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Reads a scenario file (the built-in default if None) and resolves it."""
    if path is None:
        text, origin, base = default_scenario_text(), "built-in default scenario", Path.cwd()
    else:
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as e:
            raise ScenarioError(f"scenario file {p}: cannot be read ({e.strerror}); check the path") from None
        except UnicodeDecodeError:
            raise ScenarioError(f"scenario file {p}: is not UTF-8 text; give a TOML file") from None
        origin, base = str(p), p.parent
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{origin}: not valid TOML ({e}); fix the line it names") from None
    for k, v in (overrides or {}).items():
        data[k] = v
    return resolve(data, base)


def _rig_text(rig: _Table, base: Path) -> str:
    f = rig.get("file", "thesis")
    if f == "thesis":
        return _native.default_rig_toml()
    if not isinstance(f, str):
        raise ScenarioError("rig.file: give \"thesis\" or the path of a rig TOML file")
    p = Path(f) if Path(f).is_absolute() else base / f
    try:
        return p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"rig.file = {f!r}: cannot be read ({e}); check the path") from None


def _circle_points(radius_m: float, n: int = 36) -> np.ndarray:
    """Control points whose closed B-spline lies on the circle (knots exactly, between within ~1e-6 R).

    A uniform cubic B-spline's knot is (P_{i−1} + 4P_i + P_{i+1})/6, so control points on a
    circle of radius R·6/(4 + 2cos(2π/n)) put the knots on the circle of radius R.
    """
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    rc = radius_m * 6.0 / (4.0 + 2.0 * math.cos(2 * math.pi / n))
    return np.column_stack((rc * np.cos(a), rc * np.sin(a)))


CONSTRAINT_TYPES = ("circle", "points", "slices", "trajectory", "point", "column", "cone", "hemisphere", "dome", "composite")
PART_KINDS = ("column", "cone", "hemisphere", "ball")


def _points_mm(t: _Table, key: str, dims: tuple[int, ...] = (2,), least: int = 1) -> np.ndarray:
    """A list of [x, y] (or [x, y, z] where allowed) points in mm, returned in metres."""
    v = t.get(key)
    shape = " or ".join("[" + ", ".join("xyz"[:d]) + "]" for d in dims)
    if not isinstance(v, list) or not v or not all(isinstance(p, list) and len(p) in dims for p in v):
        raise ScenarioError(f"{t._name(key)}: give a list of {shape} points in mm, relative to the constraint's centre")
    if len({len(p) for p in v}) != 1:
        raise ScenarioError(f"{t._name(key)}: mixes points of {sorted({len(p) for p in v})} coordinates; give every point as {shape}")
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for p in v for x in p):
        raise ScenarioError(f"{t._name(key)}: every coordinate must be a number")
    a = np.array(v, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ScenarioError(f"{t._name(key)}: every coordinate must be finite (no nan or inf)")
    if len(a) < least:
        raise ScenarioError(f"{t._name(key)}: {len(a)} point(s) given; give at least {least}")
    return a * 1e-3


def _z_range(t: _Table, key: str = "z_range_mm", default: Any = (-25.0, 25.0)) -> list[float]:
    z = t.vec(key, 2, list(default)) * 1e-3
    if not z[1] > z[0]:
        raise ScenarioError(f"{t._name(key)} = {(z * 1e3).tolist()}: must go from low to high")
    return [float(z[0]), float(z[1])]


def _part(t: _Table, kind: str) -> dict[str, Any]:
    """One solid primitive's fields (mm), in the constraint's own frame."""
    p: dict[str, Any] = {"kind": kind, "offset_m": (t.vec("offset_mm", 3, [0.0, 0.0, 0.0]) * 1e-3).tolist()}
    if kind == "column":
        p.update(radius_m=t.num("radius_mm", positive=True) * 1e-3, z_range_m=_z_range(t))
    elif kind == "cone":
        p.update(radius_top_m=t.num("radius_top_mm", positive=True) * 1e-3, radius_bottom_m=t.num("radius_bottom_mm", 0.0, lo=0.0) * 1e-3, z_range_m=_z_range(t))
    elif kind == "hemisphere":
        p.update(radius_m=t.num("radius_mm", positive=True) * 1e-3, up=t.choice("facing", ("up", "down"), "down") == "up")
        p["offset_m"][2] += t.num("z_mm", 0.0) * 1e-3
    elif kind == "ball":
        p.update(radius_m=t.num("radius_mm", positive=True) * 1e-3)
    return p


def _constraint(con: _Table, start: np.ndarray, arm: Arm) -> tuple[dict[str, Any], Constraint, float | None]:
    """[constraint]: any type, in its own frame (origin at `centre_mm` and the start height,
    rotated by `rotation_deg`); returns its SI description, the object, and its radius (the
    hand's default boundary radius) where it has one."""
    ctype = con.choice("type", CONSTRAINT_TYPES)
    centre_spec = con.get("centre_mm", "start")
    if centre_spec == "start":
        centre = (float(start[0]), float(start[1]))
    else:
        centre_v = con.vec("centre_mm", 2) * 1e-3
        centre = (float(centre_v[0]), float(centre_v[1]))
    origin = [centre[0], centre[1], float(start[2])]
    rot = con.vec("rotation_deg", 3, [0.0, 0.0, 0.0])
    if np.any(np.abs(rot) > 360.0):
        raise ScenarioError(f"constraint.rotation_deg = {rot.tolist()}: give angles in degrees between -360 and 360")
    width = con.num("zone2_width_mm", positive=True) * 1e-3
    delta_r = con.num("delta_r_mm", 0.2, lo=0.0) * 1e-3
    spec: dict[str, Any] = {"shape": ctype, "centre_m": list(centre), "zone2_width_m": width, "delta_r_m": delta_r}
    frame = {"origin_m": origin, "rotation_deg": rot.tolist()}
    radius = None
    if ctype in ("circle", "points", "slices"):
        # 5.1.1 note 3: the points are moved into the robot's frame before the table is built;
        # a tilt leaves the slices no longer horizontal, so a tilted volume is placed instead.
        tilted = bool(np.any(rot[:2] != 0.0))
        yaw = math.radians(rot[2])
        turn = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        shift = np.zeros(2) if tilted else np.array(centre)
        z0 = 0.0 if tilted else float(start[2])
        place = (lambda rel: rel + shift) if tilted else (lambda rel: rel @ turn.T + shift)  # noqa: E731
        spec.update(type="closed-volume", circle_radius_m=None, frame=frame if tilted else None)
        if tilted:
            spec["centre_m"] = [0.0, 0.0]
        if ctype == "circle":
            radius = con.num("radius_mm", positive=True) * 1e-3
            if width >= radius:
                raise ScenarioError(f"constraint: zone II ({width * 1e3:g} mm) is as wide as the circle's radius; make zone2_width_mm smaller than radius_mm")
            spec["circle_radius_m"] = radius
        if ctype in ("circle", "points"):
            rel = _circle_points(radius) if ctype == "circle" else _points_mm(con, "points_mm")
            z_rel = _z_range(con)
            spec.update(points_m=place(rel).tolist(), z_range_m=[z0 + z_rel[0], z0 + z_rel[1]])
        else:
            raw = con.get("slices")
            if not isinstance(raw, list) or len(raw) < 2:
                raise ScenarioError("constraint.slices: give at least two [[constraint.slices]] tables, each with z_mm and points_mm (or radius_mm)")
            slices = []
            for i, item in enumerate(raw):
                st = _Table(item, f"constraint.slices[{i}]")
                z = st.num("z_mm") * 1e-3
                if st.has("radius_mm") == st.has("points_mm"):
                    raise ScenarioError(f"constraint.slices[{i}]: give either points_mm or radius_mm")
                rel = _circle_points(st.num("radius_mm", positive=True) * 1e-3) if st.has("radius_mm") else _points_mm(st, "points_mm")
                st.done()
                slices.append({"z_m": z0 + z, "points_m": place(rel).tolist()})
            # Order and spacing (5.1.1 note 2) are the closed volume's own checks, at build.
            spec.update(slices=slices, z_range_m=[slices[0]["z_m"], slices[-1]["z_m"]])
    elif ctype == "trajectory":
        pts = _points_mm(con, "points_mm", (2, 3), least=2)
        if pts.shape[1] == 2:
            pts = np.column_stack((pts, np.zeros(len(pts))))
        limit = con.num("length_limit_mm", positive=True) * 1e-3 if con.has("length_limit_mm") else None
        spec.update(type="trajectory", path_m=pts.tolist(), width_m=con.num("width_mm", positive=True) * 1e-3,
                    length_limit_m=limit, smooth=con.flag("smooth", True), frame=frame)
    elif ctype == "point":
        spec.update(type="point", point_m=(con.vec("point_mm", 3, [0.0, 0.0, 0.0]) * 1e-3).tolist(),
                    capture_radius_m=con.num("capture_radius_mm", 1.0, positive=True) * 1e-3,
                    free_radius_m=con.num("free_radius_mm", 30.0, positive=True) * 1e-3, frame=frame)
    elif ctype == "dome":
        radius = con.num("radius_mm", positive=True) * 1e-3
        z_rel = _z_range(con)
        dome_r = con.num("dome_radius_mm", positive=True) * 1e-3
        if dome_r >= radius:
            raise ScenarioError(f"constraint.dome_radius_mm = {dome_r * 1e3:g}: the dome is as wide as the column; make it smaller than radius_mm ({radius * 1e3:g})")
        spec.update(type="solid", op="difference", parts=dome_parts(radius, z_rel, dome_r), frame=frame)
    elif ctype == "composite":
        op = con.choice("op", ("union", "intersection", "difference"))
        raw = con.get("parts")
        if not isinstance(raw, list) or len(raw) < 2:
            raise ScenarioError("constraint.parts: give at least two [[constraint.parts]] tables, each with a kind (column, cone, hemisphere, ball) and its sizes")
        parts = []
        for i, item in enumerate(raw):
            pt = _Table(item, f"constraint.parts[{i}]")
            parts.append(_part(pt, pt.choice("kind", PART_KINDS)))
            pt.done()
        spec.update(type="solid", op=op, parts=parts, frame=frame)
    else:  # a single primitive: column, cone, hemisphere
        part = _part(con, ctype)
        if ctype == "column":
            radius = part["radius_m"]
        spec.update(type="solid", op="union", parts=[part], frame=frame)
    con.done()
    try:
        built = build_from_spec(spec)
    except GeometryError as e:
        raise ScenarioError(str(e)) from None
    reg = built.monitor_region()
    heights = np.linspace(reg["z_min_m"], reg["z_max_m"], 5)
    for z in heights:
        for _, line in built.outline(float(z)):
            far = [p for p in line if not arm.reachable(p[0], p[1], margin_m=1e-3)]
            if far:
                raise ScenarioError(
                    f"constraint: the boundary leaves the arm's reach (for example at ({far[0][0] * 1e3:.1f}, {far[0][1] * 1e3:.1f}) mm; "
                    f"reach is {abs(arm.l1_m - arm.l2_m) * 1e3:.0f}–{(arm.l1_m + arm.l2_m) * 1e3:.0f} mm from the base); move or shrink it"
                )
    return spec, built, radius


def resolve(data: dict[str, Any], base: Path) -> dict[str, Any]:
    top = _Table(data, "")
    seed = top.integer("seed", 1, lo=0, hi=2**63 - 1)
    duration_s = top.num("duration_s", 10.0, positive=True)

    rates = top.table("rates", {})
    ts1_s = rates.num("ts1_ms", 5.0, positive=True) * 1e-3
    ts2_s = rates.num("ts2_us", 625.0, positive=True) * 1e-6
    delay = rates.integer("host_delay_ticks", 1, lo=1)
    equal_rates = rates.flag("allow_equal_rates", False)
    rates.done()
    if equal_rates and abs(ts2_s - ts1_s) > 1e-12:
        raise ScenarioError("rates.allow_equal_rates: only for Ts2 = Ts1 (Fig. 6.11's study); remove it or set ts2_us = 1000 × ts1_ms")
    if ts2_s >= ts1_s and not equal_rates:
        raise ScenarioError(
            f"rates: Ts2 = {ts2_s * 1e6:g} µs is not shorter than Ts1 = {ts1_s * 1e3:g} ms; the inner loop must run "
            "faster than the host (with Ts2 = Ts1 the thesis's Fig. 6.11 goes unstable)"
        )
    k = ts1_s / ts2_s
    if abs(k - round(k)) > 1e-6:
        raise ScenarioError(f"rates: Ts1 = {ts1_s * 1e3:g} ms is not a whole multiple of Ts2 = {ts2_s * 1e6:g} µs; choose Ts1 = k·Ts2")
    ticks_per_host = int(round(k))
    if ts2_s < 50e-6 or ts2_s > 5e-3:
        raise ScenarioError(f"rates.ts2_us = {ts2_s * 1e6:g}: must be between 50 and 5000 µs")
    if delay > ticks_per_host:
        raise ScenarioError(f"rates.host_delay_ticks = {delay}: must not exceed Ts1/Ts2 = {ticks_per_host}")

    rig_t = top.table("rig", {})
    rig_toml = _rig_text(rig_t, base)
    rig_t.done()
    try:
        rig = json.loads(_native.parse_rig(rig_toml))
    except _native.ConfigError as e:
        raise ScenarioError(str(e)) from None
    arm = Arm(rig["arm"]["l1_m"], rig["arm"]["l2_m"])
    q0 = [rig["arm"]["q0_rad"][0], rig["arm"]["q0_rad"][1], rig["z_axis"]["z0_m"]]
    start = arm.forward(q0)

    constraint, volume, radius = _constraint(top.table("constraint"), start, arm)
    centre = tuple(constraint["centre_m"])
    at_start = volume.query(*start)
    if at_start.zone == 3:
        # The first cycle would pull the cutter onto the boundary: a jump.
        raise ScenarioError(
            f"constraint: the cutter's start ({start[0] * 1e3:.1f}, {start[1] * 1e3:.1f}, {start[2] * 1e3:.1f}) mm is in zone III, "
            f"{-at_start.distance_m * 1e3:.2f} mm past the boundary; move the constraint (centre_mm, points_mm) so that the start is inside it"
        )

    io = rig["io"]
    per_unit = np.array(io["effort_per_volt"]) / UNITS_PER_VOLT  # effort per controller unit

    st = top.table("strategy")
    name = st.choice("name", STRATEGY_NAMES)
    units = st.choice("units", ("si", "controller"), "si")
    scale = per_unit if units == "controller" else np.ones(3)
    strategy = {
        "name": name,
        "kp_free": (st.vec("kp_free", 3, nonneg=True) * scale).tolist(),
        "kd_free": (st.vec("kd_free", 3, nonneg=True) * scale).tolist(),
        "kp_boundary": (st.vec("kp_boundary", 3, nonneg=True) * scale).tolist(),
        "kd_boundary": (st.vec("kd_boundary", 3, nonneg=True) * scale).tolist(),
        "inward_factor": st.num("inward_factor", 0.5, lo=0.0, hi=1.0),
        "ki": (st.vec("ki", 3, [0.0, 0.0, 0.0], nonneg=True) * scale).tolist(),
        "integral_limit": st.vec("integral_limit", 3, [0.5, 0.5, 5.0], nonneg=True).tolist(),
        "integral_distance_m": st.num("integral_distance_mm", 0.2, lo=0.0) * 1e-3,
    }
    if name == "implicit-cartesian":
        # Cartesian gains, N/m and N·s/m ([normal, tangent] at the boundary), 5.3.1.2 / 7.3.2.
        strategy.update(
            kpc_free=st.num("kpc_free", 0.0, lo=0.0) * scale[0],
            kdc_free=st.num("kdc_free", 100.0, lo=0.0) * scale[0],
            kpc_boundary=(st.vec("kpc_boundary", 2, [16200.0, 13.5], nonneg=True) * scale[0]).tolist(),
            kdc_boundary=(st.vec("kdc_boundary", 2, [675.0, 337.5], nonneg=True) * scale[0]).tolist(),
            kp_floor=(st.vec("kp_floor", 2, [50.0, 50.0], nonneg=True) * scale[:2]).tolist(),
            kd_floor=(st.vec("kd_floor", 2, [1.0, 1.0], nonneg=True) * scale[:2]).tolist(),
            damping_ratio_min=st.num("damping_ratio_min", 0.5, lo=0.0, hi=1.0),
        )
    if name.startswith("damping"):
        # K_f in (m/s)/N; with units = "controller", the thesis's (mm/s)/gw (6.2.2: 0.02, 0.01).
        kf_scale = 1e-3 / 9.80665e-3 if units == "controller" else 1.0
        force_scale = 9.80665e-3 if units == "controller" else 1.0  # f1, f2 of Fig. 7.20 in gw
        strategy.update(
            kf_free=st.num("kf_free", 0.002, lo=0.0, hi=1.0 / kf_scale) * kf_scale,
            kf_boundary=st.num("kf_boundary", 0.001, lo=0.0, hi=1.0 / kf_scale) * kf_scale,
            force_dead_zone_n=st.num("force_dead_zone", 0.3 / force_scale, lo=0.0) * force_scale,
            force_saturation_n=st.num("force_saturation", 15.0 / force_scale, positive=True) * force_scale,
            normal_feedforward=st.flag("normal_feedforward", True),
        )
        if strategy["force_saturation_n"] <= strategy["force_dead_zone_n"]:
            raise ScenarioError("strategy.force_saturation: must be above strategy.force_dead_zone (Fig. 7.20)")
    # Eq. 5.32's decoupling feed-forward (M*θ̈_d + h* + f* + c*), from the host's model of the rig
    # (knee_ctl.control.dynamics); always on for "damping-decoupled", optional for the others (Fig. 6.14).
    strategy.update(
        decoupling=st.flag("decoupling", name == "damping-decoupled"),
        friction_compensation=st.num("friction_compensation", 1.0, lo=0.0, hi=1.0),  # of viscous + Coulomb
        cutting_compensation_n_s_per_m=st.num("cutting_compensation_n_s_per_m", 0.0, lo=0.0, hi=1000.0),
        decoupling_filter_s=st.num("decoupling_filter_ms", 20.0, lo=0.0, hi=1000.0) * 1e-3,
        model=rig,
        ts1_s=ticks_per_host * ts2_s,
    )
    if name == "damping-decoupled" and not strategy["decoupling"]:
        raise ScenarioError("strategy.decoupling = false: \"damping-decoupled\" is modified damping with decoupling; use name = \"damping\" instead")
    st.done()

    hand_t = top.table("hand", {"model": "none"})
    model = hand_t.choice("model", ("none", "eq6.17", "spring", "eq5.49"))
    if model == "none":
        hand: dict[str, Any] = {"model": "none"}
    elif model in ("spring", "eq5.49"):
        # Eq. 5.49: a spring-damper toward the hand position X_E2, which the live view's
        # mouse (or a script) sets at run time over the `hand` service.
        hand = {
            "model": "spring",
            "stiffness_n_per_m": hand_t.num("stiffness_n_per_m", SPRING_HAND["stiffness_n_per_m"], positive=True, hi=1e5),
            "damping_n_s_per_m": hand_t.num("damping_n_s_per_m", SPRING_HAND["damping_n_s_per_m"], lo=0.0, hi=1e4),
            "force_limit_n": hand_t.num("force_limit_n", SPRING_HAND["force_limit_n"], positive=True, hi=200.0),
        }
    else:
        hc = hand_t.vec("centre_mm", 2) * 1e-3 if hand_t.has("centre_mm") else np.array(centre)
        if hand_t.has("boundary_radius_mm"):
            hr = hand_t.num("boundary_radius_mm", positive=True) * 1e-3
        elif radius is not None:
            hr = radius
        else:
            raise ScenarioError(
                f"hand.boundary_radius_mm: eq. 6.17 needs the radius at which the hand turns along the boundary, "
                f"and a {constraint['shape']} constraint has no single radius; give it"
            )
        hand = {
            "model": "eq6.17",
            "force_n": hand_t.num("force_n", 10.0, lo=0.0, hi=200.0),
            "noise_n": hand_t.num("noise_n", 10.0, lo=0.0, hi=200.0),
            "centre_m": [float(hc[0]), float(hc[1])],
            "boundary_radius_m": hr,
            "start_s": hand_t.num("start_s", 0.2, lo=0.0),
            "resample_s": hand_t.num("resample_s", 0.005, positive=True),
        }
    hand_t.done()

    cut = top.table("cutting", {})
    cutting = {"b_n_s_per_m": cut.num("b_n_s_per_m", 0.0, lo=0.0)}
    cut.done()

    tg = top.table("target", {})
    effort_max = [io["effort_per_volt"][j] * io["dac_full_scale_v"] * (2 ** (io["dac_bits"] - 1) - 1) / 2 ** (io["dac_bits"] - 1) for j in range(3)]
    watchdog_s = tg.num("watchdog_ms", 30.0, lo=2.0, hi=1000.0) * 1e-3
    effort_limit = tg.vec("effort_limit", 3, [8.0, 8.0, 60.0], nonneg=True)
    for j in range(3):
        if effort_limit[j] > effort_max[j]:
            raise ScenarioError(f"target.effort_limit[{j}] = {effort_limit[j]:g}: exceeds what the DAC can command ({effort_max[j]:.2f})")
    target = {
        "ts2_s": ts2_s,
        "ticks_per_host": ticks_per_host,
        "velocity_filter_hz": tg.num("velocity_filter_hz", 150.0, positive=True, hi=0.5 / ts2_s),
        "velocity_window_s": tg.num("velocity_window_us", 625.0, lo=ts2_s * 1e6, hi=min(50000.0, 63 * ts2_s * 1e6)) * 1e-6,
        "bounds": {
            "kp_max": [5000.0, 5000.0, 2e5],
            "kd_max": [60.0, 60.0, 5000.0],
            "ki_max": [1e5, 1e5, 1e6],
            "effort_max": effort_max,
            "watchdog_min_s": 2e-3,
            "watchdog_max_s": 1.0,
        },
        "io": io,
    }
    strategy["effort_limit"] = effort_limit.tolist()
    interp = {
        "watchdog_s": watchdog_s,
        "effort_limit": effort_limit.tolist(),
        "cutter": tg.flag("cutter", True),
    }
    tg.done()
    realtime = _realtime(top.table("realtime", {}), ts2_s)
    handpiece = _peripherals(top.table("peripherals", {}))
    # The target reads the handpiece service itself (2.4, layer 2) when the run has one.
    target["handpiece_timeout_s"] = None if handpiece["can"] == "none" else handpiece["service_timeout_s"]
    safety = top.table("safety", {})
    target["monitor"] = _monitor(safety, volume, arm)
    if hand["model"] == "spring" and hand["force_limit_n"] >= target["monitor"]["force_limit_n"]:
        warnings_hand = [f"hand.force_limit_n = {hand['force_limit_n']:g} N reaches safety.force_limit_n = {target['monitor']['force_limit_n']:g} N: "
                         "a hard pull will put the robot in the safe state (cause force); lower it to feel the constraint instead"]
    else:
        warnings_hand = []
    warnings = _gain_bounds(safety, strategy, rig, q0) + warnings_hand
    safety.done()
    top.done()
    for key in ("kp_boundary", "kd_boundary", "kp_free", "kd_free"):
        lim = target["bounds"]["kp_max" if key.startswith("kp") else "kd_max"]
        for j in range(3):
            if strategy[key][j] > lim[j]:
                raise ScenarioError(f"strategy.{key}[{j}] = {strategy[key][j]:g} (SI): above the target's bound {lim[j]:g}; lower it")

    try:
        _native.check_target_config(json.dumps(target))
    except _native.ConfigError as e:
        raise ScenarioError(str(e)) from None
    return {
        "seed": seed,
        "duration_s": duration_s,
        "rates": {"ts1_s": ticks_per_host * ts2_s, "ts2_s": ts2_s, "ticks_per_host": ticks_per_host, "host_delay_ticks": delay, "lockstep_only": equal_rates},
        "rig_toml": rig_toml,
        "rig": rig,
        "constraint": constraint,
        "strategy": strategy,
        "hand": hand,
        "cutting": cutting,
        "target": target,
        "interpreter": interp,
        "realtime": realtime,
        "peripherals": handpiece,
        "warnings": warnings,
    }


def _script(t: _Table, key: str, default: list) -> list[list]:
    v = t.get(key, default)
    ok = isinstance(v, list) and all(
        isinstance(p, list) and len(p) == 2 and isinstance(p[0], (int, float)) and not isinstance(p[0], bool)
        and math.isfinite(p[0]) and p[0] >= 0 and isinstance(p[1], bool) for p in v
    )
    if not ok or [p[0] for p in v] != sorted(p[0] for p in v):
        raise ScenarioError(f"peripherals.{key}: give a list of [time_s, pressed] pairs in time order, e.g. [[0.0, true], [2.0, false]]")
    return [[float(p[0]), p[1]] for p in v]


def _peripherals(t: _Table) -> dict[str, Any]:
    """[peripherals]: the handpiece's CAN bus and, for the simulated rig, its emulated devices."""
    from knee_ctl.peripherals import CanSpecError, parse_can_spec

    can_spec = t.get("can", "virtual")
    if not isinstance(can_spec, str):
        raise ScenarioError("peripherals.can: give \"none\", \"virtual\" or INTERFACE:CHANNEL")
    if can_spec not in ("none", "virtual"):
        try:
            parse_can_spec(can_spec)
        except CanSpecError as e:
            raise ScenarioError(f"peripherals.can: {e}") from None
    p = {
        "can": can_spec,
        "devices": t.choice("devices", ("emulated", "external"), "emulated"),
        "deadman": _script(t, "deadman", [[0.0, True]]),
        "estop": _script(t, "estop", []),
        "heartbeat_timeout_s": t.num("heartbeat_timeout_ms", 100.0, lo=20.0, hi=2000.0) * 1e-3,
        # The handpiece process publishes every host period and at once on a change; the target
        # goes safe when its newest sample is older than this.
        "service_timeout_s": t.num("service_timeout_ms", 50.0, lo=10.0, hi=1000.0) * 1e-3,
        "spindle_rpm": t.num("spindle_rpm", 12000.0, lo=0.0, hi=24000.0),
    }
    t.done()
    return p


def joint_inertias(rig: dict[str, Any], q: list[float]) -> list[float]:
    """The diagonal of M(q) (eq. 6.12) and the Z axis's mass: each joint's own inertia."""
    from knee_ctl.control.dynamics import ArmDynamics

    return np.diag(ArmDynamics.from_rig(rig).mass_matrix(q)).tolist()


def _gain_bounds(t: _Table, strategy: dict[str, Any], rig: dict[str, Any], q0: list[float]) -> list[str]:
    """Eq. 4.50 (K_d ≥ 2√(M K_p) − K_c, no oscillation) and eq. 4.51 (K_p ≤ M ω_r²/4, the loop's
    natural frequency below half the mechanism's resonance) for the boundary gains of each
    joint, with M the joint's inertia at the start configuration. `gain_bounds` = "warn"
    (default: print and go on), "refuse", or "ignore"."""
    from knee_ctl.thesis.closed_form import critical_damping_min_kd, resonance_max_kp

    mode = t.choice("gain_bounds", ("warn", "refuse", "ignore"), "warn")
    omega_r = 2 * math.pi * t.num("resonance_hz", 120.0, positive=True)
    viscous = rig["arm"]["viscous_nm_s_per_rad"] + [rig["z_axis"]["viscous_n_s_per_m"]]
    found = []
    for j, m in enumerate(joint_inertias(rig, q0)):
        kp, kd = strategy["kp_boundary"][j], strategy["kd_boundary"][j]
        kd_min = critical_damping_min_kd(m, kp, viscous[j])
        kp_max = resonance_max_kp(m, omega_r)
        if kd < kd_min * (1 - 1e-9):
            found.append(f"strategy.kd_boundary[{j}] = {kd:g} is below eq. 4.50's damping bound {kd_min:.3g} (M = {m:.4g}): joint {j + 1} will oscillate; raise it")
        if kp > kp_max * (1 + 1e-9):
            found.append(f"strategy.kp_boundary[{j}] = {kp:g} is above eq. 4.51's resonance bound {kp_max:.4g} (M = {m:.4g}, resonance {omega_r / 2 / math.pi:g} Hz); lower it")
    if mode == "refuse" and found:
        raise ScenarioError(found[0] + " (or set safety.gain_bounds = \"warn\")")
    return found if mode == "warn" else []


def _monitor(t: _Table, constraint: Constraint, arm: Arm) -> dict[str, Any]:
    """[safety]: the target's own checks (2.4 layers 1 and 3) — the force limit, and the position
    monitor's region: the constraint's bounding cylinder, `monitor_margin_mm` beyond it."""
    force = t.num("force_limit_n", 25.0, positive=True, hi=200.0)
    margin = t.num("monitor_margin_mm", 3.0, positive=True, hi=100.0) * 1e-3
    reg = constraint.monitor_region()
    return {
        "force_limit_n": force,
        "region": {"centre_m": list(reg["centre_m"]), "radius_m": reg["radius_m"] + margin, "z_min_m": reg["z_min_m"] - margin, "z_max_m": reg["z_max_m"] + margin},
        "l1_m": arm.l1_m,
        "l2_m": arm.l2_m,
    }


def _cpu(t: _Table, key: str, auto: int | None) -> int | None:
    v = t.get(key, "auto")
    if v == "auto":
        return auto
    if v == "none":
        return None
    n = os.cpu_count() or 1
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < n:
        raise ScenarioError(f"realtime.{key} = {v!r}: give \"auto\", \"none\" or a CPU number from 0 to {n - 1}")
    return v


def _realtime(t: _Table, ts2_s: float) -> dict[str, Any]:
    """[realtime]: how the two processes ask the OS for real-time service (falls back with a
    warning where refused). "auto" pins the target to the last CPU and the host to the first
    when there are at least two."""
    n = os.cpu_count() or 1
    prio = t.integer("target_fifo_priority", 80, lo=0, hi=99)
    rt = {
        "target_fifo_priority": prio or None,
        "target_cpu": _cpu(t, "target_cpu", n - 1 if n > 1 else None),
        "host_cpu": _cpu(t, "host_cpu", 0 if n > 1 else None),
        "lock_memory": t.flag("lock_memory", True),
        "spin_us": t.num("spin_us", 50.0, lo=0.0, hi=ts2_s * 1e6 * 0.9),
    }
    t.done()
    return rt


def with_spring_hand(resolved: dict[str, Any]) -> tuple[dict[str, Any], str | None]:
    """The scenario with the mouse's spring hand (eq. 5.49) for the live view: kept if the
    scenario has one, else put in place of its hand. Returns it and a note when replaced."""
    if resolved["hand"]["model"] == "spring":
        return resolved, None
    hand = dict(SPRING_HAND)
    # Below the target's force trip (2.4 layer 1), so a hard pull with the mouse does not trip it.
    hand["force_limit_n"] = min(hand["force_limit_n"], 0.8 * resolved["target"]["monitor"]["force_limit_n"])
    out = dict(resolved, hand=hand)
    return out, (f"live view: the scenario's hand ({resolved['hand']['model']}) is replaced by the mouse's spring hand of eq. 5.49 "
                 f"({hand['stiffness_n_per_m']:g} N/m, {hand['damping_n_s_per_m']:g} N·s/m, at most {hand['force_limit_n']:g} N, "
                 f"below safety.force_limit_n); set [hand] model = \"spring\" to choose its values")


def build_constraint(resolved: dict[str, Any]) -> Constraint:
    """The constraint of a resolved scenario (any type), rebuilt from its SI description."""
    return build_from_spec(resolved["constraint"])


def build_arm(resolved: dict[str, Any]) -> Arm:
    a = resolved["rig"]["arm"]
    return Arm(a["l1_m"], a["l2_m"])


def build_interpreter(resolved: dict[str, Any], constraint: Constraint | None = None) -> Interpreter:
    strategy = strategies.build(resolved["strategy"])
    i = resolved["interpreter"]
    config = InterpreterConfig(
        delta_r_m=resolved["constraint"]["delta_r_m"],
        watchdog_s=i["watchdog_s"],
        effort_limit=np.array(i["effort_limit"]),
        cutter=i["cutter"],
    )
    return Interpreter(build_arm(resolved), constraint or build_constraint(resolved), strategy, config)


def native_args(resolved: dict[str, Any]) -> tuple[str, str, str, str, int]:
    """(target JSON, rig TOML, hand JSON, cutting JSON, seed) for the Rust side."""
    return (
        json.dumps(resolved["target"]),
        resolved["rig_toml"],
        json.dumps(resolved["hand"]),
        json.dumps(resolved["cutting"]),
        int(resolved["seed"]),
    )
