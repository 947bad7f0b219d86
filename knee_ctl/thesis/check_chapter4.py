"""Chapter 4's closed-form results against the lockstep simulation of the one-link rig.

Each check runs :class:`OneDofCase` s through the target's real law, emulation and plant, and
compares the measured figure with ``knee_ctl.thesis.closed_form``. The derivations assume no
friction and no quantisation, and a continuous derivative; the lockstep run has no Coulomb
friction and an ideal encoder and DAC, but the force sensor's 12-bit A/D. The transient
results (4.16–4.43) are convergence tests over Ts2 (:mod:`knee_ctl.thesis.convergence`); zone
III's steady states do not depend on the sampling and are asked to agree within a budget
derived before the run from what the lockstep still has that the derivation has not
(:class:`SteadyBudget`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace

import numpy as np

from knee_ctl import _native
from knee_ctl.thesis import closed_form as th
from knee_ctl.thesis import convergence
from knee_ctl.thesis.one_dof import OneDofCase, inertia, rig_toml, run, theta, viscous
from knee_ctl.thesis.verdict import judge

#: The steady state is the mean over the run's last ticks (0.1 s at the cases' Ts2 of 50 µs).
WINDOW_TICKS = 2000
#: One gram-weight, N (the force sensor's calibration is in gw: Appendix B).
GRAM_WEIGHT_N = 9.80665e-3


@dataclass(frozen=True)
class SteadyBudget:
    """What separates a steady state of the lockstep from its closed form (4.46, 4.65), each
    term as a fraction of F_s/K_p, from the case and the rig before any run.

    With θ̇ = 0 the sampled law equals the continuous one (no sampling bias: the one-tick
    difference reads 0, the held torque is the law's), the plant has no friction and the load
    is the constant m g L; what remains is:

    - the DAC: the torque is a whole code, δτ = (full scale / 2^(bits−1)) × N·m per volt; at an
      equilibrium between two codes the link dithers, its mean within one code of F_s:
      δτ / F_s;
    - the encoder: the law and the telemetry each read θ to a count: 2 counts × K_p / F_s;
    - the force sensor's A/D (4.65 only, θ̇_d = K_f F_s from the measured force): each bridge
      reads to ½ code, so the tangential force to ½(|K_yx| + |K_yy|) gw and F_s to L times
      that; through K_d K_f the equilibrium moves by |K_d K_f| δF_s / K_p: |K_d K_f| δF_s / F_s;
    - the settling: the slowest pole of M s² + (K_d + B) s + K_p decays at σ; the link is in
      zone III by t_e (started there at rest: 0; else twice x2 / v, v ≥ F_s / (K_d + B + K_p Δt)
      the speed through zones I–II, where the spring acts over at most one Δt of motion); from
      there the deviation is within (offset + v/ω_n) and after T = t_w − t_e (t_w the start of
      the averaging window) within that × (1 + ω_n T) e^(−σT);
    - floating point: below 1e-12 of F_s/K_p, not counted.
    """

    dac: float
    encoder: float
    force_adc: float
    settling: float

    @property
    def total(self) -> float:
        return self.dac + self.encoder + self.force_adc + self.settling

    def text(self) -> str:
        return (
            "derived before the run from the rig's I/O (ideal encoder and DAC, the force sensor's 12-bit A/D) and the case's gains, in F_s/K_p: "
            f"DAC one code {self.dac:.2g}, encoder two counts {self.encoder:.2g}, force A/D ½ code through K_d K_f {self.force_adc:.2g}, "
            f"settling {self.settling:.2g}; total {self.total:.3g} (no sampling bias at θ̇ = 0)"
        )


def steady_budget(case: OneDofCase) -> SteadyBudget:
    """:class:`SteadyBudget` for `case`, its steady state the mean over its last WINDOW_TICKS."""
    rig = json.loads(_native.parse_one_dof_rig(rig_toml(case)))
    io, length = rig["io"], rig["link"]["length_m"]
    f, kp, kd = case.load_nm, case.kp, case.kd
    dac_nm = io["dac_full_scale_v"] / 2 ** (io["dac_bits"] - 1) * io["effort_per_volt"][0]
    count_rad = 1.0 / io["encoder_counts_per_unit"][0]
    k = io["force"]["k_xy_gw_per_code"]
    force_nm = length * 0.5 * (abs(k[1][0]) + abs(k[1][1])) * GRAM_WEIGHT_N
    m, b = inertia(case), viscous(case)
    sigma, wn = float(np.min(-np.roots([m, kd + b, kp]).real)), float(np.sqrt(kp / m))
    unit = f / kp
    if case.q0_rad > case.x2_rad:  # started in zone III, at rest
        t_e, dev = 0.0, abs(case.q0_rad - case.x2_rad) / unit + 1.0
    else:
        v = f / (kd + b + kp * case.dt_s)
        t_e, dev = 2.0 * (case.x2_rad - case.q0_rad) / v, 1.0 + (f / (kd + b)) / wn / unit
    span = case.duration_s - WINDOW_TICKS * case.ts2_s - t_e
    settling = dev * (1.0 + wn * span) * float(np.exp(-sigma * span)) if span > 0.0 else float("inf")
    return SteadyBudget(dac=dac_nm / f, encoder=2.0 * count_rad * kp / f, force_adc=abs(kd * case.kf) * force_nm / f, settling=settling)


def _steady(tel: np.ndarray, x2_rad: float) -> float:
    _, th_ = theta(tel)
    return float(np.mean(th_[-WINDOW_TICKS:]) - x2_rad)


def _entry(cid: str, what: str, thesis: float, ours: float, unit: str, budget: SteadyBudget, scale: float = 1.0) -> dict:
    """A steady state against its closed form: the relative error within the budget, which is
    in F_s/K_p, over `scale` (the closed form in F_s/K_p: 1 for 4.46, 1 + K_d K_f for 4.65)."""
    tol = budget.total / scale
    err = abs(ours - thesis) / abs(thesis)
    e = {"id": cid, "what": what, "thesis": thesis, "ours": ours, "unit": unit, "rel_error": err, "pass": bool(err <= tol), "budget": asdict(budget)}
    return judge(e, "matches", f"±{100 * tol:.2g} %", budget.text() + (f"; over the closed form's {scale:g} F_s/K_p" if scale != 1.0 else ""))


def zone3_error(cid: str = "eq4.46") -> dict:
    case = OneDofCase(kp=540.0, kd=6.75, load_nm=1.0, x2_rad=0.05, duration_s=1.5)
    ours = _steady(run(case), case.x2_rad)
    return _entry(cid, "zone III steady error F_s/K_p (K_p 4000 units = 540 N·m/rad, 1 N·m)", th.zone3_steady_error(case.load_nm, case.kp), ours, "rad", steady_budget(case))


def zone3_error_modified_damping(cid: str = "eq4.65") -> dict:
    """Eq. 4.65: with θ̇_d = K_f F_s the zone III error is (1 + K_d K_f) F_s / K_p; the checking
    rule's K_f = −1/K_d cancels it. Here K_f = 0.5/K_d (the error grows by half)."""
    kp, kd = 540.0, 6.75
    case = OneDofCase(kp=kp, kd=kd, kf=0.5 / kd, load_nm=1.0, x2_rad=0.05, duration_s=1.5, ideal_io=True)
    ours = _steady(run(case), case.x2_rad)
    thesis = th.zone3_steady_error_modified_damping(case.load_nm, kp, kd, case.kf)
    return _entry(cid, "zone III steady error with modified damping, (1 + K_d K_f) F_s/K_p, K_f = 0.5/K_d", thesis, ours, "rad", steady_budget(case), 1.0 + kd * case.kf)


def zone3_error_cancelled(cid: str = "eq4.65-check", kf_kd: float = -1.0) -> dict:
    """The checking rule after eq. 4.65: K_f = −1/K_d in zone III makes the error vanish.

    Under the derivation's condition, the link in zone III throughout. With the error cancelled
    the equilibrium is X2 itself, the zone's edge, where the printed rule chatters (any dip
    below X2 is zone II, where the load pushes it out again: 3.4 % of F_s/K_p remains, the
    ``edge`` figure). So the rule's zone III is taken to begin 10 mrad before X2 (X_d = X2
    there too), the link starting 10 mrad past X2 at rest, near critical damping (ζ ≈ 0.99 with the load's m L²), the load
    pushing outward. The error is given relative to F_s/K_p (the error without the rule).
    `kf_kd`: K_f K_d, the rule's −1 (another value is a wrong rule, which the check must catch)."""
    kp, kd = 540.0, 6.75
    case = OneDofCase(kp=kp, kd=kd, kf=kf_kd / kd, load_nm=1.0, x2_rad=0.05, zone3_from_rad=0.04, q0_rad=0.06, duration_s=1.5, ideal_io=True)
    _, th_ = theta(run(case))
    _, edge = theta(run(replace(case, zone3_from_rad=None)))
    plain = th.zone3_steady_error(case.load_nm, kp)
    ours = float(np.mean(th_[-WINDOW_TICKS:]) - case.x2_rad)
    budget = steady_budget(case)
    assert case.zone3_from_rad is not None
    deepest_in = float(case.zone3_from_rad - np.min(th_))
    stayed = deepest_in <= 0.0
    e = {
        "id": cid,
        "what": "zone III steady error with K_f = −1/K_d, as a fraction of F_s/K_p, the link kept in zone III (the rule's zone III from 10 mrad before X2)",
        "thesis": 0.0,
        "ours": ours / plain,
        "unit": "of F_s/K_p",
        "rel_error": None,
        "stayed_in_zone3": stayed,
        "deepest_into_zone2_rad": deepest_in,
        "at_the_edge_of_fraction": (float(np.mean(edge[-WINDOW_TICKS:])) - case.x2_rad) / plain,
        "budget": asdict(budget),
        "pass": bool(abs(ours) <= budget.total * plain and stayed),
    }
    return judge(e, "matches", f"|error| ≤ {budget.total:.3g} F_s/K_p, and the link never leaves the rule's zone III", budget.text())


def critical_damping(cid: str = "eq4.50") -> dict:
    """Eq. 4.50: released 50 mrad inside zone III, the link returns to the boundary X2 without
    crossing it when K_d is on the bound 2√(M K_p) − K_c, and crosses it 10 % below the bound.

    (The smallest non-crossing K_d cannot be measured to 2 %: just under critical damping the
    crossing is exponentially small, e^(−πζ/√(1−ζ²)) of the step.)"""
    base = OneDofCase(kp=540.0, kd=0.0, q0_rad=0.07, x2_rad=0.02, duration_s=0.5)
    m, kc = inertia(base), viscous(base)
    kd_min = th.critical_damping_min_kd(m, base.kp, kc)

    def crossing(kd: float) -> float:
        _, th_ = theta(run(replace(base, kd=kd)))
        return max(0.0, float(base.x2_rad - np.min(th_)))

    at, below = crossing(kd_min), crossing(0.9 * kd_min)
    e = {
        "id": cid,
        "what": f"crossing of the boundary when returning from zone III at K_d = 2√(M K_p) − K_c = {kd_min:.3g} N·m·s/rad (none), and at 0.9× ({below:.2g} rad)",
        "thesis": 0.0,
        "ours": at,
        "unit": "rad",
        "rel_error": None,
        "crossing_below_bound_rad": below,
        "pass": bool(at < 1e-7 and below > 1e-6),
    }
    # At ζ = 1 the continuous response does not cross; the sampled one may by O(Ts2²) of the
    # 50 mrad step. At 0.9× (ζ ≈ 0.9) it crosses by e^(−πζ/√(1−ζ²)) ≈ 1.5e-3 of the step.
    return judge(e, "matches", "crossing < 1e-7 rad at the bound, > 1e-6 rad at 0.9×", "ζ = 1 does not overshoot; ζ = 0.9 overshoots by e^(−πζ/√(1−ζ²)) of the step (7e-5 rad)")


def checks() -> list:
    """Every chapter-4 check, as (id, function) pairs: the convergence of each closed form
    (:mod:`knee_ctl.thesis.convergence`), then zone III's."""
    return [
        *convergence.checks(),
        ("eq4.46", zone3_error),
        ("eq4.65", zone3_error_modified_damping),
        ("eq4.65-check", zone3_error_cancelled),
        ("eq4.50", critical_damping),
    ]


__all__ = ["checks"]
