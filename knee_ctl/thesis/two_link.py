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
    #: Where eq. 6.17's hand turns along the boundary, inside the circle by this much (0: at
    #: the circle, as printed: r ≥ zone III).
    hand_turn_inside_mm: float = 0.0
    #: The joints' Coulomb friction and stiction (Table 6.1, 6.2); False: none.
    friction: bool = True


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


def resolve(case: Case) -> scenario.Resolved:
    data = tomllib.loads(scenario.default_scenario_text())
    data["seed"] = case.seed
    data["rates"] = {"ts1_ms": case.ts1_ms, "ts2_us": case.ts2_us, "host_delay_ticks": 1}
    if case.ts2_us == 1000.0 * case.ts1_ms:
        data["rates"]["allow_equal_rates"] = True  # Fig. 6.11's extreme case, lockstep only
    data["constraint"].update(radius_mm=case.radius_mm, zone2_width_mm=case.zone2_mm)
    data["strategy"] = dict(case.strategy)
    data["hand"] = {"model": "eq6.17", "force_n": case.hand_force_n, "noise_n": case.hand_noise_n, "start_s": 0.2, "resample_s": case.ts1_ms * 1e-3}
    if case.hand_turn_inside_mm:
        data["hand"]["boundary_radius_mm"] = case.radius_mm - case.hand_turn_inside_mm
    data["cutting"] = {"b_n_s_per_m": case.cutting_b}
    data["peripherals"] = {"can": "none"}
    data["safety"] = {"gain_bounds": "ignore", "force_limit_n": 60.0}
    data["target"]["velocity_window_us"] = max(625.0, case.ts2_us)
    data["target"]["velocity_filter_hz"] = min(150.0, 0.4e6 / case.ts2_us)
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

    @property
    def penetration_mm(self) -> np.ndarray:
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
    return Run(case, tel[:, COL["time_s"]], xy, np.hypot(xy[:, 0], xy[:, 1]), tel[:, COL["force_n0"] : COL["force_n0"] + 3], case.radius_mm, cause)
