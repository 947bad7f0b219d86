"""The two-link arm of chapter 6 (Table 6.1) and the 3-DOF rig of chapter 7, run in lockstep
on a circular constraint with the eq. 6.17 hand, and the measures the figures show.

A :class:`Case` is one run: the circle (6.2: zone I r < 5 mm, zone II to 10 mm; 7.3: 10 and
20 mm), the rates, the strategy's [strategy] table, the hand, the cutting force (6.18) and the
second link's point mass M_2. Everything else is the shipped rig and scenario defaults: the
target's real law, encoder/ADC/DAC emulation and the plant with Coulomb friction and stiction.
"""

from __future__ import annotations

import re
import tempfile
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from knee_ctl import _native
from knee_ctl.config import scenario
from knee_ctl.processes.lockstep import simulate
from knee_ctl.wire.messages import COL, SAFE_CAUSES, STATE

#: 6.2.1.1 / Fig. 6.3, our choice of the same shape (the figure's curves are not in the text):
#: per joint, K_p rises linearly with d/D through zone II from 0 to its zone III value 10000
#: (7.3.1 says the experiment used Fig. 6.3's gains, and gives 10000 and 80); K_d rises from
#: 20 to 80; moving back in, the zone II gains rise 0.4 as much (Fig. 5.7). Controller units
#: (0.135 N·m each). Z: stiff, it only has to hold still.
JOINT_GAINS: dict[str, Any] = {
    "name": "implicit-joint",
    "units": "controller",
    "kp_free": [0.0, 0.0, 0.0],
    "kd_free": [20.0, 20.0, 300.0],
    "kp_boundary": [10000.0, 10000.0, 40000.0],
    "kd_boundary": [80.0, 80.0, 500.0],
    "inward_factor": 0.4,
}

#: 6.2.2 / Fig. 6.15: as Fig. 6.3 but K_p up to 20000 and K_d 10 in zone I; K_f 0.02 in zone I
#: and 0.01 in zones II–III ((mm/s)/gw); the force filter of Fig. 7.20 (f1 30 gw, f2 1500 gw).
DAMPING_GAINS: dict[str, Any] = {
    **JOINT_GAINS,
    "name": "damping",
    "kp_boundary": [20000.0, 20000.0, 40000.0],
    "kd_free": [10.0, 10.0, 300.0],
    "kf_free": 0.02,
    "kf_boundary": 0.01,
    "force_dead_zone": 30.0,
    "force_saturation": 1500.0,
}


def cartesian_gains(kpc_normal_n_m: float, kdc_n_s_m: tuple[float, float], kpc_tangent_n_m: float) -> dict[str, Any]:
    """[strategy] for the Cartesian stiffness design (5.3.1.2), SI: N/m and N·s/m; zone I free
    with the joint design's zone I damping mapped to ~100 N·s/m."""
    return {
        "name": "implicit-cartesian",
        "units": "si",
        "kp_free": [0.0, 0.0, 0.0],
        "kd_free": [2.7, 2.7, 300.0],
        "kp_boundary": [1350.0, 1350.0, 40000.0],
        "kd_boundary": [10.8, 10.8, 500.0],
        "inward_factor": 0.4,
        "kpc_free": 0.0,
        "kdc_free": 100.0,
        "kpc_boundary": [kpc_normal_n_m, kpc_tangent_n_m],
        "kdc_boundary": list(kdc_n_s_m),
    }


#: The cutter's start (θ1 = 0, θ2 = 90°: x = L1, y = L2 of the shipped rig), mm, base frame: the
#: centre of every constraint here but the dome's (7.3: "its centre is given at the initial
#: position of the cutter").
START_MM = (130.0, 157.0)


@dataclass(frozen=True)
class Contour:
    """A closed contour through defined points, fitted by the B-spline of eqs. 5.1–5.2 and
    tabled (5.1): the tibial shape of Fig. 7.14, the rectangle of Fig. 7.13; points relative to
    the start, mm."""

    points_mm: tuple[tuple[float, float], ...]
    zone2_mm: float

    def table(self) -> dict[str, Any]:
        return {"type": "points", "centre_mm": "start", "points_mm": [list(p) for p in self.points_mm], "zone2_width_mm": self.zone2_mm, "z_range_mm": [-25.0, 25.0], "delta_r_mm": 0.2}


@dataclass(frozen=True)
class Cone:
    """Fig. 7.28: a cone on a vertical axis through the start, tip down; heights relative to the
    start's, mm."""

    radius_top_mm: float
    radius_bottom_mm: float
    z_range_mm: tuple[float, float]
    zone2_mm: float

    def table(self) -> dict[str, Any]:
        return {
            "type": "cone",
            "centre_mm": "start",
            "radius_top_mm": self.radius_top_mm,
            "radius_bottom_mm": self.radius_bottom_mm,
            "z_range_mm": list(self.z_range_mm),
            "zone2_width_mm": self.zone2_mm,
            "delta_r_mm": 0.2,
        }


@dataclass(frozen=True)
class Dome:
    """Figs. 7.29–7.30: a circular column less a hemisphere standing on its floor (the dome);
    the axis `axis_offset_mm` from the start, heights relative to the start's, mm."""

    axis_offset_mm: tuple[float, float]
    radius_mm: float
    z_range_mm: tuple[float, float]
    dome_radius_mm: float
    zone2_mm: float

    def table(self) -> dict[str, Any]:
        centre = [START_MM[0] + self.axis_offset_mm[0], START_MM[1] + self.axis_offset_mm[1]]
        return {
            "type": "dome",
            "centre_mm": centre,
            "radius_mm": self.radius_mm,
            "z_range_mm": list(self.z_range_mm),
            "dome_radius_mm": self.dome_radius_mm,
            "zone2_width_mm": self.zone2_mm,
            "delta_r_mm": 0.2,
        }


@dataclass(frozen=True)
class Line:
    """Fig. 7.11: a straight motion constraint from the start along +x, `length_mm` long (a
    trajectory whose walls are `width_mm`/2 either side of the line, ends capped), mm."""

    length_mm: float
    width_mm: float
    zone2_mm: float

    def table(self) -> dict[str, Any]:
        return {
            "type": "trajectory",
            "centre_mm": "start",
            "points_mm": [[0.0, 0.0], [self.length_mm, 0.0]],
            "width_mm": self.width_mm,
            "length_limit_mm": self.length_mm,
            "smooth": False,
            "zone2_width_mm": self.zone2_mm,
            "delta_r_mm": 0.05,
        }


Shape = Contour | Cone | Dome | Line


@dataclass(frozen=True)
class Case:
    strategy: dict[str, Any] = field(default_factory=lambda: dict(JOINT_GAINS))
    radius_mm: float = 10.0
    zone2_mm: float = 5.0
    ts1_ms: float = 5.0
    ts2_us: float = 1000.0
    duration_s: float = 6.0
    hand_force_n: float = 10.0
    hand_noise_n: float = 10.0
    cutting_b: float = 0.0
    m2_kg: float = 0.51
    seed: int = 1
    #: The target's computation delay, a fraction of Ts2: 0 as the thesis's simulation.
    compute_delay_ticks: float = 0.0
    #: Where eq. 6.17's hand turns along the boundary, inside the circle (or a shape's
    #: `hand_turn_mm`) by this much (0: at the circle, as printed: r ≥ zone III).
    hand_turn_inside_mm: float = 0.0
    #: The joints' Coulomb friction and stiction (Table 6.1, 6.2); False: none.
    friction: bool = True
    #: A constraint other than the circle (radius_mm, zone2_mm unused then); the penetration is
    #: its signed distance past the zone II/III boundary.
    shape: Shape | None = None
    #: Eq. 6.17's hand for a shape: the centre it pushes out from, relative to the start, and the
    #: radius about it where it turns along the boundary, mm.
    hand_centre_offset_mm: tuple[float, float] = (0.0, 0.0)
    hand_turn_mm: float = 10.0
    #: The tick of the host period at which the interpreter's command lands (1: the next tick,
    #: as the real-time run; ⌊Ts1/Ts2⌋: a whole host period of delay).
    host_delay_ticks: int = 1


def _rig_file(m2_kg: float, friction: bool, tmp: Path) -> str:
    """The shipped rig with the second point mass M_2 changed (Figs. 6.5, 6.17), or without
    the joints' friction."""
    if m2_kg == 0.51 and friction:
        return "thesis"
    text = _native.default_rig_toml()
    text, n = re.subn(r"point_mass_kg = \[0\.51, 0\.51\]", f"point_mass_kg = [0.51, {m2_kg!r}]", text)
    assert n == 1, "the shipped rig's point masses moved; update _rig_file"
    if not friction:
        text, n1 = re.subn(r"coulomb_nm = \[[^\]]*\]", "coulomb_nm = [0.0, 0.0]", text)
        text, n2 = re.subn(r"stiction_nm = \[[^\]]*\]", "stiction_nm = [0.0, 0.0]", text)
        assert n1 == n2 == 1, "the shipped rig's friction moved; update _rig_file"
    p = tmp / f"rig_m2_{m2_kg:g}_{'f' if friction else 'nf'}.toml"
    p.write_text(text)
    return str(p)


def velocity_filter_hz(ts2_s: float) -> float:
    """The velocity low-pass of the reproductions' target at `ts2_s`: the default 150 Hz, and
    below 0.4 of the inner rate at long Ts2 (the stability model of Figs. 6.10–6.11 uses it)."""
    return min(150.0, 0.4 / ts2_s)


def resolve(case: Case) -> scenario.Resolved:
    data = tomllib.loads(scenario.default_scenario_text())
    data["seed"] = case.seed
    data["rates"] = {"ts1_ms": case.ts1_ms, "ts2_us": case.ts2_us, "host_delay_ticks": case.host_delay_ticks}
    if case.ts2_us == 1000.0 * case.ts1_ms:
        data["rates"]["allow_equal_rates"] = True  # Fig. 6.11's extreme case, lockstep only
    data["strategy"] = dict(case.strategy)
    data["hand"] = {"model": "eq6.17", "force_n": case.hand_force_n, "noise_n": case.hand_noise_n, "start_s": 0.2, "resample_s": case.ts1_ms * 1e-3}
    if case.shape is None:
        data["constraint"].update(radius_mm=case.radius_mm, zone2_width_mm=case.zone2_mm)
        if case.hand_turn_inside_mm:
            data["hand"]["boundary_radius_mm"] = case.radius_mm - case.hand_turn_inside_mm
    else:
        data["constraint"] = case.shape.table()
        c = case.hand_centre_offset_mm
        data["hand"].update(centre_mm=[START_MM[0] + c[0], START_MM[1] + c[1]], boundary_radius_mm=case.hand_turn_mm - case.hand_turn_inside_mm)
    data["cutting"] = {"b_n_s_per_m": case.cutting_b}
    data["peripherals"] = {"can": "none"}
    data["safety"] = {"gain_bounds": "ignore", "force_limit_n": 60.0}
    data["target"]["velocity_window_us"] = max(625.0, case.ts2_us)
    data["target"]["velocity_filter_hz"] = velocity_filter_hz(case.ts2_us * 1e-6)
    data["target"]["compute_delay_ticks"] = case.compute_delay_ticks
    with tempfile.TemporaryDirectory(prefix="knee-repro-") as tmp:
        data["rig"] = {"file": _rig_file(case.m2_kg, case.friction, Path(tmp))}
        return scenario.resolve(data, Path(tmp))  # the rig's text is read here


@dataclass
class Run:
    case: Case
    t: np.ndarray
    xy_mm: np.ndarray  # relative to the circle's centre
    r_mm: np.ndarray
    force_n: np.ndarray
    radius_mm: float
    #: Why the target went to the safe state during the run, other than at the start and the
    #: end of the run ("startup", "stop"); "none" if it did not.
    safe_cause: str = "none"
    #: A shape's signed distance past its zone II/III boundary, mm (None: the circle's r − R).
    shape_penetration_mm: np.ndarray | None = None
    #: A shape's zone II/III outline at the start height, relative to the centre, mm.
    outline_mm: tuple[np.ndarray, ...] = ()
    #: The share of ticks with an arm joint's effort at its limit (saturated).
    saturated_share: float = 0.0

    @property
    def penetration_mm(self) -> np.ndarray:
        if self.shape_penetration_mm is not None:
            return self.shape_penetration_mm
        return self.r_mm - self.radius_mm

    @property
    def contact_index(self) -> int | None:
        """First sample in zone III (the hand has reached the boundary: A of Fig. 6.4)."""
        idx = np.flatnonzero(self.penetration_mm > 0.0)
        return int(idx[0]) if len(idx) else None

    def overshoot_a_mm(self, window_s: float = 0.3) -> float:
        """Largest penetration within `window_s` of the first contact (A of Fig. 6.4)."""
        i = self.contact_index
        if i is None:
            return 0.0
        j = int(np.searchsorted(self.t, self.t[i] + window_s))
        return float(np.max(self.penetration_mm[i:j]))

    def along_max_mm(self, after_s: float = 0.3) -> float:
        """Largest penetration while moving along the boundary (B, C of Fig. 6.4)."""
        i = self.contact_index
        if i is None:
            return 0.0
        j = int(np.searchsorted(self.t, self.t[i] + after_s))
        return float(np.max(self.penetration_mm[j:])) if j < len(self.t) else 0.0

    def mean_zone3_mm(self, after_s: float = 0.3) -> float:
        """Mean penetration (0 while inside) from `after_s` past the first contact: the error
        while sliding along the boundary."""
        i = self.contact_index
        if i is None:
            return 0.0
        j = int(np.searchsorted(self.t, self.t[i] + after_s))
        return float(np.mean(np.maximum(self.penetration_mm[j:], 0.0)))

    def max_mm(self) -> float:
        return float(max(np.max(self.penetration_mm), 0.0))

    def arc_mm(self) -> np.ndarray:
        """Unwrapped angle about the centre times the radius: the distance along the boundary."""
        return np.unwrap(np.arctan2(self.xy_mm[:, 1], self.xy_mm[:, 0])) * self.radius_mm

    def tangential_speed_mm_s(self, after_s: float = 0.3) -> float:
        """Mean speed along the boundary after the first contact, mm/s."""
        i = self.contact_index
        if i is None:
            return 0.0
        j = int(np.searchsorted(self.t, self.t[i] + after_s))
        arc = self.arc_mm()
        return float(abs(arc[-1] - arc[j]) / (self.t[-1] - self.t[j]))

    def roughness(self, after_s: float = 0.3, window_s: float = 0.1) -> float:
        """How jerky the motion along the boundary is: the RMS of the tangential speed about its
        `window_s` moving mean, relative to the mean speed (0: smooth)."""
        i = self.contact_index
        if i is None:
            return 0.0
        j = int(np.searchsorted(self.t, self.t[i] + after_s))
        arc = self.arc_mm()[j:]
        dt = float(self.t[1] - self.t[0])
        v = np.gradient(arc, dt)
        n = max(round(window_s / dt), 1)
        mean = np.convolve(v, np.ones(n) / n, mode="same")
        core = slice(n, len(v) - n)
        return float(np.sqrt(np.mean((v[core] - mean[core]) ** 2)) / max(abs(np.mean(v[core])), 1e-9))

    def mean_hand_force_n(self, after_s: float = 0.3) -> float:
        i = self.contact_index or 0
        j = int(np.searchsorted(self.t, self.t[i] + after_s))
        return float(np.mean(np.linalg.norm(self.force_n[j:, :2], axis=1)))

    def summary(self) -> dict[str, float | None]:
        return {
            "overshoot_a_mm": round(self.overshoot_a_mm(), 4),
            "along_max_mm": round(self.along_max_mm(), 4),
            "tangential_speed_mm_s": round(self.tangential_speed_mm_s(), 3),
            "roughness": round(self.roughness(), 4),
            "contact_s": round(float(self.t[self.contact_index]), 4) if self.contact_index is not None else None,
        }


#: Runs already simulated, by case: several checks compare against the same baseline run, and
#: lockstep is deterministic for a case (same inputs, bit-identical outputs).
_RUNS: dict[str, Run] = {}


def run(case: Case) -> Run:
    key = repr(case)
    if key not in _RUNS:
        _RUNS[key] = _simulate(case)
    return _RUNS[key]


def _simulate(case: Case) -> Run:
    resolved = resolve(case)
    tel, _, interp = simulate(resolved, case.duration_s)
    q = tel[:, COL["q0"] : COL["q0"] + 3]
    xyz = interp.arm.forward_many(q)
    c = np.array(resolved.constraint["centre_m"])
    xy = (xyz[:, :2] - c) * 1e3
    is_safe = (tel[:, COL["flags"]].astype(np.int64) & STATE["SAFE"]) != 0
    causes = [SAFE_CAUSES[int(c)] for c in np.unique(tel[is_safe, COL["safe_cause"]])]
    during = [c for c in causes if c not in ("startup", "stop", "none")]
    cause = during[0] if during else "none"
    force = tel[:, COL["force_n0"] : COL["force_n0"] + 3]
    r_mm = np.hypot(xy[:, 0], xy[:, 1])
    effort = np.abs(tel[:, COL["effort0"] : COL["effort0"] + 2])
    saturated = float(np.mean(np.any(effort >= 0.999 * np.asarray(resolved.interpreter.effort_limit[:2]), axis=1)))
    if case.shape is None:
        return Run(case, tel[:, COL["time_s"]], xy, r_mm, force, case.radius_mm, cause, saturated_share=saturated)
    pen = np.asarray(interp.constraint.penetration_many(xyz)) * 1e3
    lines = tuple((np.asarray(line) - c) * 1e3 for label, line in interp.constraint.outline(float(xyz[0, 2])) if label == "zone II/III")
    # Along the boundary: the angle about the hand's centre times its turning radius.
    return Run(case, tel[:, COL["time_s"]], xy, r_mm, force, case.hand_turn_mm, cause, pen, lines, saturated)
