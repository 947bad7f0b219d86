"""Chapter 4's closed-form results against the lockstep simulation of the one-link rig.

Each check runs :class:`OneDofCase` s through the target's real law, emulation and plant, and
compares the measured figure with ``knee_ctl.thesis.closed_form``. The derivations assume no
friction and no quantisation, and a continuous derivative; the lockstep run has ideal I/O and
no Coulomb friction. The transient results (4.16–4.43) are convergence tests over Ts2
(:mod:`knee_ctl.thesis.convergence`); zone III's steady states do not depend on the sampling
and are asked to 0.1 %.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from knee_ctl.thesis import closed_form as th
from knee_ctl.thesis import convergence
from knee_ctl.thesis.one_dof import OneDofCase, inertia, run, theta, viscous
from knee_ctl.thesis.verdict import judge

#: Steady states: with θ̇ = 0 the sampled law equals the continuous one, so only the settling
#: left after the run and floating point remain.
STEADY_TOLERANCE = 1e-3
STEADY_SOURCE = "a steady state (θ̇ = 0) does not depend on the sampling; left: the settling's residual after 1.5 s (< 1e-3)"


def _entry(cid: str, what: str, thesis: float, ours: float, unit: str, tol: float = STEADY_TOLERANCE, source: str = STEADY_SOURCE) -> dict:
    err = abs(ours - thesis) / abs(thesis)
    e = {"id": cid, "what": what, "thesis": thesis, "ours": ours, "unit": unit, "rel_error": err, "pass": bool(err <= tol)}
    return judge(e, "matches", f"±{100 * tol:g} %", source)


def zone3_error(cid: str = "eq4.46") -> dict:
    case = OneDofCase(kp=540.0, kd=6.75, load_nm=1.0, x2_rad=0.05, duration_s=1.5)
    tel = run(case)
    _, th_ = theta(tel)
    ours = float(np.mean(th_[-2000:]) - case.x2_rad)
    return _entry(cid, "zone III steady error F_s/K_p (K_p 4000 units = 540 N·m/rad, 1 N·m)", th.zone3_steady_error(case.load_nm, case.kp), ours, "rad")


def zone3_error_modified_damping(cid: str = "eq4.65") -> dict:
    """Eq. 4.65: with θ̇_d = K_f F_s the zone III error is (1 + K_d K_f) F_s / K_p; the checking
    rule's K_f = −1/K_d cancels it. Here K_f = 0.5/K_d (the error grows by half)."""
    kp, kd = 540.0, 6.75
    case = OneDofCase(kp=kp, kd=kd, kf=0.5 / kd, load_nm=1.0, x2_rad=0.05, duration_s=1.5, ideal_io=True)
    tel = run(case)
    _, th_ = theta(tel)
    ours = float(np.mean(th_[-2000:]) - case.x2_rad)
    thesis = th.zone3_steady_error_modified_damping(case.load_nm, kp, kd, case.kf)
    return _entry(cid, "zone III steady error with modified damping, (1 + K_d K_f) F_s/K_p, K_f = 0.5/K_d", thesis, ours, "rad")


def zone3_error_cancelled(cid: str = "eq4.65-check") -> dict:
    """The checking rule after eq. 4.65: K_f = −1/K_d in zone III makes the error vanish.

    Under the derivation's condition, the link in zone III throughout. With the error cancelled
    the equilibrium is X2 itself, the zone's edge, where the printed rule chatters (any dip
    below X2 is zone II, where the load pushes it out again: 3.4 % of F_s/K_p remains, the
    ``edge`` figure). So the rule's zone III is taken to begin 10 mrad before X2 (X_d = X2
    there too), the link starting 10 mrad past X2 at rest, over-damped (ζ ≈ 1.2), the load
    pushing outward. The error is given relative to F_s/K_p (the error without the rule)."""
    kp, kd = 540.0, 6.75
    case = OneDofCase(kp=kp, kd=kd, kf=-1.0 / kd, load_nm=1.0, x2_rad=0.05, zone3_from_rad=0.04, q0_rad=0.06, duration_s=1.5, ideal_io=True)
    _, th_ = theta(run(case))
    _, edge = theta(run(replace(case, zone3_from_rad=None)))
    plain = th.zone3_steady_error(case.load_nm, kp)
    ours = float(np.mean(th_[-2000:]) - case.x2_rad)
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
        "at_the_edge_of_fraction": (float(np.mean(edge[-2000:])) - case.x2_rad) / plain,
        "pass": bool(abs(ours) <= STEADY_TOLERANCE * plain and stayed),
    }
    return judge(e, "matches", f"|error| ≤ {STEADY_TOLERANCE:g} F_s/K_p, and the link never leaves the rule's zone III", STEADY_SOURCE)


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
