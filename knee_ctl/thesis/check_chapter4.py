"""Chapter 4's closed-form results against the lockstep simulation of the one-link rig.

Each check runs one :class:`OneDofCase` through the target's real law, emulation and plant,
and compares the measured figure with ``knee_ctl.thesis.closed_form``. The derivations assume no
friction and no quantisation, and a continuous derivative; the lockstep run has ideal I/O, no
Coulomb friction, and a one-tick difference at Ts2 = 50 µs, so agreement within 2 % is asked.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from knee_ctl.thesis import closed_form as th
from knee_ctl.thesis.one_dof import OneDofCase, inertia, run, theta, viscous

TOLERANCE = 0.02


def _entry(cid: str, what: str, thesis: float, ours: float, unit: str, tol: float = TOLERANCE) -> dict:
    err = abs(ours - thesis) / abs(thesis)
    return {"id": cid, "what": what, "thesis": thesis, "ours": ours, "unit": unit, "rel_error": err, "pass": bool(err <= tol)}


def _mean_velocity(case: OneDofCase, tel: np.ndarray, settle_s: float) -> float:
    """The slope of θ over whole interpreter periods after `settle_s` (the steady mean speed)."""
    t, th_ = theta(tel)
    k = round(case.dt_s / case.ts2_s)
    i0 = int(np.searchsorted(t, settle_s)) // k * k
    n = (len(t) - 1 - i0) // k * k
    return float((th_[i0 + n] - th_[i0]) / (t[i0 + n] - t[i0]))


def _critical(case: OneDofCase, kd: float | None) -> OneDofCase:
    """The case with K_d on eq. 4.50's bound when `kd` is None (critical damping)."""
    return case if kd is not None else replace(case, kd=th.critical_damping_min_kd(inertia(case), case.kp, viscous(case)))


def steady_velocity(cid: str, kp: float, kd: float | None) -> dict:
    case = _critical(OneDofCase(kp=kp, kd=kd or 0.0, load_nm=1.0, duration_s=1.5), kd)
    kd = case.kd
    m, kc = inertia(case), viscous(case)
    tel = run(case)
    ours = _mean_velocity(case, tel, 0.5)
    thesis = th.steady_mean_velocity(case.load_nm, m, kp, kd, case.dt_s, kc)
    return _entry(cid, f"steady speed under a constant 1 N·m, {th.damping_case(m, kp, kc + kd, rel_tol=1e-9)}-damped (K_p {kp:g}, K_d {kd:.4g})", thesis, ours, "rad/s")


def stopping_distance(cid: str, kp: float, kd: float | None) -> dict:
    case = _critical(OneDofCase(kp=kp, kd=kd or 0.0, v0_rad_s=0.5, duration_s=1.0), kd)
    kd = case.kd
    m, kc = inertia(case), viscous(case)
    tel = run(case)
    _, th_ = theta(tel)
    ours = float(th_[-1] - th_[0])
    thesis = th.stopping_distance(case.v0_rad_s, m, kp, kd, case.dt_s, kc)
    return _entry(cid, f"distance after release at 0.5 rad/s, {th.damping_case(m, kp, kc + kd, rel_tol=1e-9)}-damped (K_p {kp:g}, K_d {kd:.4g})", thesis, ours, "rad")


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


#: The cancelled zone III error cannot reach 0: the derivation assumes the link stays in zone
#: III, but with the error cancelled it settles on the boundary itself and dips into zone II
#: each interval, where the rule does not apply and the load pushes it out again. What is left
#: is that chatter's mean, a few per cent of the uncancelled error.
CANCELLED_BOUND = 0.05


def zone3_error_cancelled(cid: str = "eq4.65-check") -> dict:
    """The checking rule after eq. 4.65: K_f = −1/K_d in zone III makes the error vanish.
    Its size is given relative to F_s/K_p, the error without the rule (pass: below
    CANCELLED_BOUND, see there why not 0)."""
    kp, kd = 540.0, 6.75
    case = OneDofCase(kp=kp, kd=kd, kf=-1.0 / kd, load_nm=1.0, x2_rad=0.05, duration_s=1.5, ideal_io=True)
    _, th_ = theta(run(case))
    plain = th.zone3_steady_error(case.load_nm, kp)
    ours = float(np.mean(th_[-2000:]) - case.x2_rad)
    return {
        "id": cid,
        "what": "zone III steady error with K_f = −1/K_d, as a fraction of F_s/K_p (the thesis: 0; ours settles on the boundary, dipping into zone II where the rule does not apply)",
        "thesis": 0.0,
        "ours": ours / plain,
        "unit": "of F_s/K_p",
        "rel_error": None,
        "pass": bool(abs(ours) < CANCELLED_BOUND * plain),
    }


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
    return {
        "id": cid,
        "what": f"crossing of the boundary when returning from zone III at K_d = 2√(M K_p) − K_c = {kd_min:.3g} N·m·s/rad (none), and at 0.9× ({below:.2g} rad)",
        "thesis": 0.0,
        "ours": at,
        "unit": "rad",
        "rel_error": None,
        "crossing_below_bound_rad": below,
        "pass": bool(at < 1e-7 and below > 1e-6),
    }


def checks() -> list:
    """Every chapter-4 check, cheapest first, as (id, function) pairs."""
    return [
        ("eq4.40", lambda: steady_velocity("eq4.40", 0.0, 5.0)),
        ("eq4.33", lambda: steady_velocity("eq4.33", 540.0, 0.5)),
        ("eq4.43", lambda: steady_velocity("eq4.43", 60.0, None)),
        ("eq4.23", lambda: stopping_distance("eq4.23", 0.0, 5.0)),
        ("eq4.18", lambda: stopping_distance("eq4.18", 540.0, 0.5)),
        ("eq4.26", lambda: stopping_distance("eq4.26", 60.0, None)),
        ("eq4.46", zone3_error),
        ("eq4.65", zone3_error_modified_damping),
        ("eq4.65-check", zone3_error_cancelled),
        ("eq4.50", critical_damping),
    ]


__all__ = ["checks"]
