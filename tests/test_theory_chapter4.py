"""Chapter 4's closed forms (knee_ctl.thesis.closed_form) against independent numerical solutions.

The reference is the split-rate loop the derivation assumes, integrated here with
scipy's solve_ivp: a continuous PD law on M Ẍ + (K_c + K_d) Ẋ + K_p (X − X_d) = F_s, with
X_d reset to the current position every Δt (zones I–II) or held at the boundary (zone III).
The numbers are the thesis's one-link rig (4.80) with its gains in SI (×0.135, eq. 4.71).
"""

from __future__ import annotations

import inspect
import math
import re

import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq

from knee_ctl.thesis import closed_form as ch4

M = ch4.J_KG_M2  # kg·m² (the link without the mass)
M_LOADED = ch4.J_KG_M2 + 1.0 * ch4.LINK_M**2  # with the 1 kg mass at the tip
KC = ch4.B_NM_S_PER_RAD  # B of 4.80 plays K_c
KP = ch4.si_gain(4000.0)  # 540 N·m/rad, the chapter's maximum K_p
KD = ch4.si_gain(50.0)  # 6.75 N·m·s/rad, the chapter's maximum K_d
DT = 2.0e-3  # the interpreter's Δt of 4.2.2
F = 1.0 * 9.80665 * ch4.LINK_M  # the 1 kg mass at 120 mm: m g L, N·m
V0 = 0.5  # rad/s

RTOL = 1e-6  # the closed forms are exact; the brief asks for 1 %, the solver allows far better


def _interval(m, kp, c, dt, x, v, xd, force):
    """One interval of the closed loop with X_d held: (X, Ẋ) at its end."""

    def rhs(_t, y):
        return [y[1], (force + kp * (xd - y[0]) - c * y[1]) / m]

    sol = solve_ivp(rhs, (0.0, dt), [x, v], method="DOP853", rtol=1e-12, atol=1e-16)
    assert sol.success, sol.message
    return float(sol.y[0, -1]), float(sol.y[1, -1])


def split_rate(m, kp, c, dt, *, v0=0.0, force=0.0, zone3_xd=None, until=1e-10, max_intervals=5000, extra_force=0.0):
    """The interpreter's loop: X_d = X(NΔt) every Δt (or held at ``zone3_xd``).

    Runs until the velocity at the instants has settled (relative change < ``until``) or
    died out; returns (positions, velocities) at the instants NΔt. ``extra_force`` is the
    modified-damping command K_d K_f F_s, added to the force the loop sees.
    """
    x, v = 0.0, v0
    xs, vs = [x], [v]
    for _ in range(max_intervals):
        xd = x if zone3_xd is None else zone3_xd
        x, v = _interval(m, kp, c, dt, x, v, xd, force + extra_force)
        xs.append(x)
        vs.append(v)
        scale = max(abs(v0), abs(v), 1e-300)
        if force == 0.0 and extra_force == 0.0 and abs(v) < until * abs(v0):
            break
        if (force or extra_force) and abs(vs[-1] - vs[-2]) < until * scale and len(vs) > 5:
            break
    else:
        pytest.fail("the split-rate loop did not settle")
    return xs, vs


# ------------------------------------------------------------------------------------------
# Stopping distance after release at V0 (4.16–4.26).

CASES = {
    # name: (m, kp, c): the three thesis cases, their general forms and the loaded link
    "spring-only (4.18)": (M, KP, 0.0),
    "under-damped, general": (M, KP, KC + ch4.si_gain(5.0)),
    "critical (4.26)": (M, (KC + KD) ** 2 / (4 * M), KC + KD),
    "over-damped, general": (M, KP, KC + KD),
    "damper-only (4.23)": (M, 0.0, KC + KD),
    "loaded link, under-damped": (M_LOADED, KP, KC + ch4.si_gain(20.0)),
}


@pytest.mark.parametrize("name", list(CASES))
def test_stopping_distance_matches_the_split_rate_ode(name):
    m, kp, c = CASES[name]
    xs, _ = split_rate(m, kp, c, DT, v0=V0)
    s = ch4.stopping_distance(V0, m, kp, c - KC, DT, kc=KC)
    assert s == pytest.approx(xs[-1], rel=RTOL)


def test_the_three_printed_stopping_distances():
    # 4.18: K_c = K_d = 0; (V0/ω) sin ωΔt / (1 − cos ωΔt).
    w = math.sqrt(KP / M)
    printed_418 = V0 / w * math.sin(w * DT) / (1 - math.cos(w * DT))
    xs, _ = split_rate(M, KP, 0.0, DT, v0=V0)
    assert ch4.stopping_distance_underdamped(V0, M, KP, DT) == pytest.approx(printed_418, rel=1e-12)
    assert printed_418 == pytest.approx(xs[-1], rel=RTOL)
    # 4.23: K_p = 0; M V0 / (K_c + K_d), whatever Δt.
    xs, _ = split_rate(M, 0.0, KC + KD, DT, v0=V0)
    assert ch4.stopping_distance_overdamped(V0, M, KD, kc=KC) == pytest.approx(M * V0 / (KC + KD), rel=1e-15)
    assert pytest.approx(xs[-1], rel=RTOL) == M * V0 / (KC + KD)
    # 4.26: critical.
    c = KC + KD
    kp = c * c / (4 * M)
    a = c / (2 * M)
    e = math.exp(-a * DT)
    printed_426 = V0 * DT * e / (1 - e + a * DT * e)
    xs, _ = split_rate(M, kp, c, DT, v0=V0)
    assert ch4.stopping_distance_critical(V0, M, KD, DT, kc=KC) == pytest.approx(printed_426, rel=1e-12)
    assert printed_426 == pytest.approx(xs[-1], rel=RTOL)


def test_the_printed_velocity_ratio_4_13_is_wrong():
    m, kp, c = CASES["under-damped, general"]
    xs, vs = split_rate(m, kp, c, DT, v0=V0, max_intervals=1, until=2.0)
    a = c / (2 * m)
    b = math.sqrt(4 * m * kp - c * c) / (2 * m)
    corrected = math.exp(-a * DT) * (math.cos(b * DT) - a / b * math.sin(b * DT))
    printed = math.exp(-a * DT) * (math.cos(b * DT) - 1 / (2 * a * b) * math.sin(b * DT))
    assert vs[1] / V0 == pytest.approx(corrected, rel=1e-9)
    assert ch4.interval_map(m, kp, c, DT).phi == pytest.approx(corrected, rel=1e-12)
    assert abs(printed / (vs[1] / V0) - 1) > 0.1
    # Summed as in 4.18, the printed ratio misses the stopping distance by far.
    xs, _ = split_rate(m, kp, c, DT, v0=V0)
    g = ch4.interval_map(m, kp, c, DT).g
    assert abs(g * V0 / (1 - printed) / xs[-1] - 1) > 0.5


def test_the_reset_spring_is_a_damper_of_kp_dt_over_2():
    # 4.18 for ωΔt ≪ 1: S → 2 M V0 / (K_p Δt) (the text's 'dashpot' remark after 4.26).
    dt = 1e-5
    assert ch4.stopping_distance_underdamped(V0, M, KP, dt) == pytest.approx(2 * M * V0 / (KP * dt), rel=1e-5)


def test_wrong_case_and_undamped_loops_are_refused():
    with pytest.raises(ValueError, match="over-damped case"):
        ch4.stopping_distance_underdamped(V0, M, KP, DT, kd=KD, kc=KC)
    with pytest.raises(ValueError, match="under-damped case"):
        ch4.steady_velocity_overdamped(F, M, kd=0.1, kp=KP, dt=DT)
    with pytest.raises(ValueError, match="give dt"):
        ch4.stopping_distance_overdamped(V0, M, KD, kp=KP)
    with pytest.raises(ValueError, match="never dies out"):
        ch4.stopping_distance(V0, M, KP, 0.0, math.pi / math.sqrt(KP / M) * 2)  # ωΔt = 2π: φ = 1
    with pytest.raises(ValueError, match="never dies out"):
        ch4.stopping_distance_critical(V0, M, 0.0, DT)


# ------------------------------------------------------------------------------------------
# Steady velocity under a constant force (4.27–4.43).


@pytest.mark.parametrize("name", [n for n in CASES if "damper" not in n] + ["damper-only (4.23)"])
def test_steady_velocity_matches_the_split_rate_ode(name):
    m, kp, c = CASES[name]
    xs, vs = split_rate(m, kp, c, DT, force=F, until=1e-12)
    assert ch4.steady_velocity(F, m, kp, c - KC, DT, kc=KC) == pytest.approx(vs[-1], rel=RTOL)
    # The mean speed: the slope of the position trace over the last interval.
    assert ch4.steady_mean_velocity(F, m, kp, c - KC, DT, kc=KC) == pytest.approx((xs[-1] - xs[-2]) / DT, rel=RTOL)


def test_the_printed_steady_velocities():
    w = math.sqrt(KP / M)
    # 4.33 as corrected: F/√(M K_p) · sin ωΔt / (1 − cos ωΔt); the printed F/√(K_p/M) is off by M.
    corrected = F / math.sqrt(M * KP) * math.sin(w * DT) / (1 - math.cos(w * DT))
    printed = F / math.sqrt(KP / M) * math.sin(w * DT) / (1 - math.cos(w * DT))
    _, vs = split_rate(M, KP, 0.0, DT, force=F, until=1e-12)
    assert ch4.steady_velocity_underdamped(F, M, KP, DT) == pytest.approx(corrected, rel=1e-12)
    assert corrected == pytest.approx(vs[-1], rel=RTOL)
    assert M != 1.0 and abs(printed / vs[-1] - 1.0) > 0.5  # the printed form misses the ODE (by the factor M)
    # 4.40: F / (K_c + K_d).
    _, vs = split_rate(M, 0.0, KC + KD, DT, force=F, until=1e-12)
    assert ch4.steady_velocity_overdamped(F, M, KD, kc=KC) == pytest.approx(F / (KC + KD), rel=1e-15)
    assert pytest.approx(vs[-1], rel=RTOL) == F / (KC + KD)
    # 4.43: critical.
    c = KC + KD
    a = c / (2 * M)
    e = math.exp(-a * DT)
    printed_443 = F / M * DT * e / (1 - e + a * DT * e)
    _, vs = split_rate(M, c * c / (4 * M), c, DT, force=F, until=1e-12)
    assert ch4.steady_velocity_critical(F, M, KD, DT, kc=KC) == pytest.approx(printed_443, rel=1e-12)
    assert printed_443 == pytest.approx(vs[-1], rel=RTOL)


def test_spring_only_mean_speed_is_2f_over_kp_dt():
    assert ch4.steady_mean_velocity(F, M, KP, 0.0, DT) == pytest.approx(2 * F / (KP * DT), rel=1e-12)


# ------------------------------------------------------------------------------------------
# Limits: the critical case joins the other two; K_p → 0 gives the damper.


@pytest.mark.parametrize("eps", [1e-6, 1e-8])
def test_critical_is_the_limit_of_under_and_over_damping(eps):
    c = KC + KD
    kp = c * c / (4 * M)
    s_crit = ch4.stopping_distance_critical(V0, M, KD, DT, kc=KC)
    v_crit = ch4.steady_velocity_critical(F, M, KD, DT, kc=KC)
    s_under = ch4.stopping_distance_underdamped(V0, M, kp * (1 + eps), DT, kd=KD, kc=KC)
    s_over = ch4.stopping_distance_overdamped(V0, M, KD, kc=KC, kp=kp * (1 - eps), dt=DT)
    v_under = ch4.steady_velocity_underdamped(F, M, kp * (1 + eps), DT, kd=KD, kc=KC)
    v_over = ch4.steady_velocity_overdamped(F, M, KD, kc=KC, kp=kp * (1 - eps), dt=DT)
    for lim, val in [(s_crit, s_under), (s_crit, s_over), (v_crit, v_under), (v_crit, v_over)]:
        assert val == pytest.approx(lim, rel=10 * eps)
    assert ch4.damping_case(M, kp, c) == "critical"
    assert ch4.damping_case(M, kp * (1 + eps), c) == "under"
    assert ch4.damping_case(M, kp * (1 - eps), c) == "over"


def test_kp_to_zero_gives_the_damper_of_4_23_and_4_40():
    c = KC + KD
    for kp in [1e-3, 1e-6, 1e-9]:
        s = ch4.stopping_distance_overdamped(V0, M, KD, kc=KC, kp=kp, dt=DT)
        v = ch4.steady_velocity_overdamped(F, M, KD, kc=KC, kp=kp, dt=DT)
        assert s == pytest.approx(M * V0 / c, rel=1e-2 * kp**0.5 + 1e-12)
        assert v == pytest.approx(F / c, rel=1e-2 * kp**0.5 + 1e-12)


def test_interval_map_identities():
    # ψ = g/M, h = ∫ψ, φ = dg/dt, in every case.
    for m, kp, c in CASES.values():
        imap = ch4.interval_map(m, kp, c, DT)
        assert imap.psi == pytest.approx(imap.g / m, rel=1e-12)
        h, _ = quad(lambda t, m=m, kp=kp, c=c: ch4.interval_map(m, kp, c, t).psi if t > 0 else 0.0, 0.0, DT, epsabs=0, epsrel=1e-12)
        assert imap.h == pytest.approx(h, rel=1e-9)
        d = 1e-7
        dg = (ch4.interval_map(m, kp, c, DT + d).g - ch4.interval_map(m, kp, c, DT - d).g) / (2 * d)
        assert imap.phi == pytest.approx(dg, rel=1e-6, abs=1e-9)


# ------------------------------------------------------------------------------------------
# Dimensions: a change of units changes nothing physical.

# (length, time, mass) exponents of each quantity.
DIMS = {"v": (1, -1, 0), "m": (0, 0, 1), "k": (0, -2, 1), "c": (0, -1, 1), "t": (0, 1, 0), "f": (1, -2, 1), "x": (1, 0, 0), "w": (0, -1, 0)}
SCALES = (0.37, 3.1, 5.3)  # a new length, time and mass unit, in old units


def _to_new_units(value, dim):
    return value / math.prod(s**e for s, e in zip(SCALES, DIMS[dim], strict=True))


def _invariant(fn, args, dims, out):
    old = fn(*args)
    new = fn(*[_to_new_units(a, d) for a, d in zip(args, dims, strict=True)])
    return new == pytest.approx(_to_new_units(old, out), rel=1e-10)


def test_every_result_has_its_dimension():
    c = KC + KD
    kcrit = c * c / (4 * M)
    assert _invariant(ch4.stopping_distance, (V0, M, KP, KD, DT, KC), "vmkctc", "x")
    assert _invariant(ch4.steady_velocity, (F, M, KP, KD, DT, KC), "fmkctc", "v")
    assert _invariant(ch4.steady_mean_velocity, (F, M, KP, KD, DT, KC), "fmkctc", "v")
    assert _invariant(ch4.stopping_distance_critical, (V0, M, KD, DT, KC), "vmctc", "x")
    assert _invariant(ch4.steady_velocity_critical, (F, M, KD, DT, KC), "fmctc", "v")
    assert _invariant(ch4.stopping_distance_underdamped, (V0, M, KP, DT), "vmkt", "x")
    assert _invariant(ch4.stopping_distance_overdamped, (V0, M, KD, KC, kcrit / 2, DT), "vmcckt", "x")
    assert _invariant(ch4.zone3_steady_error, (F, KP), "fk", "x")
    assert _invariant(ch4.critical_damping_min_kd, (M, KP, KC), "mkc", "c")
    assert _invariant(ch4.resonance_max_kp, (M, 300.0), "mw", "k")
    assert _invariant(ch4.natural_frequency, (M, KP), "mk", "w")
    # … and the printed 4.33 has none: F/√(K_p/M) is N·s, so it changes with the units.
    printed = lambda f, m, kp, dt: f / math.sqrt(kp / m) * math.sin(math.sqrt(kp / m) * dt) / (1 - math.cos(math.sqrt(kp / m) * dt))  # noqa: E731
    assert not _invariant(printed, (F, M, KP, DT), "fmkt", "v")


# ------------------------------------------------------------------------------------------
# Zone III (4.44–4.46) and modified damping (4.52–4.65).


def test_zone3_steady_error_matches_the_ode():
    x2 = 0.3
    xs, _ = split_rate(M_LOADED, KP, KC + KD, DT, force=F, zone3_xd=x2, until=1e-13)
    # The loop starts at 0 with X_d = X_2 = 0.3 and settles at X_2 + F/K_p (4.45).
    assert xs[-1] - x2 == pytest.approx(ch4.zone3_steady_error(F, KP), rel=RTOL)
    # The thesis's check (4.2.3): 20 N at 120 mm under K_p = 4000 units gives about 0.0045 rad.
    assert ch4.zone3_steady_error(20.0 * ch4.LINK_M, KP) == pytest.approx(0.0045, rel=0.02)
    # 4.85: with τ_f the error lies within (τ_f + F L)/K_p; the reported 0.0045 rad does.
    bound = ch4.zone3_error_bound_with_friction(20.0, KP, ch4.TAU_F_NM, lever=ch4.LINK_M)
    assert (20.0 * ch4.LINK_M - ch4.TAU_F_NM) / KP < 0.0045 < bound


def test_modified_damping_steady_velocity_and_zone3_error_match_the_ode():
    m, kp, c = CASES["under-damped, general"]
    kd = c - KC
    kf = 0.15 / kd  # K_d K_f = c = 0.15 (4.61)
    _, vs = split_rate(m, kp, c, DT, force=F, extra_force=kd * kf * F, until=1e-12)
    vf = ch4.steady_velocity_modified_damping(F, m, kp, kd, kf, DT, kc=KC)
    assert vf == pytest.approx(vs[-1], rel=RTOL)
    # The printed 4.56 (a/2 in the denominator) does not match.
    a = c / (2 * m)
    b = math.sqrt(4 * m * kp - c * c) / (2 * m)
    num = (1 + kd * kf) * F * math.exp(-a * DT) * math.sin(b * DT)
    printed = num / (m * b * (1 - math.exp(-a / 2 * DT) * (math.cos(b * DT) - a / (2 * b) * math.sin(b * DT))))
    corrected = num / (m * b * (1 - math.exp(-a * DT) * (math.cos(b * DT) - a / b * math.sin(b * DT))))
    assert vf == pytest.approx(corrected, rel=1e-12)
    assert abs(printed / vs[-1] - 1) > 0.05
    # Over-damped (4.58) and K_p = 0 (4.59).
    kd2 = KD
    kf2 = 0.05 / kd2
    _, vs = split_rate(M, KP, KC + kd2, DT, force=F, extra_force=kd2 * kf2 * F, until=1e-12)
    assert ch4.steady_velocity_modified_damping(F, M, KP, kd2, kf2, DT, kc=KC) == pytest.approx(vs[-1], rel=RTOL)
    assert ch4.steady_velocity_modified_damping(F, M, 0.0, kd2, kf2, DT, kc=KC) == pytest.approx(1.05 * F / (KC + kd2), rel=1e-12)
    # Zone III (4.65): K_f = −0.5/K_d halves the error; K_f = −1/K_d removes it.
    x2 = 0.3
    for kdkf in (-0.5, -1.0, 0.15):
        xs, _ = split_rate(M, KP, KC + KD, DT, force=F, extra_force=kdkf * F, zone3_xd=x2, until=1e-13)
        expect = ch4.zone3_steady_error_modified_damping(F, KP, KD, kdkf / KD)
        assert expect == pytest.approx((1 + kdkf) * F / KP, rel=1e-12)
        assert xs[-1] - x2 == pytest.approx(expect, rel=RTOL, abs=1e-12)


def test_the_interpreter_and_force_gain_rules():
    assert ch4.desired_position(0.25, 0.3) == 0.25
    assert ch4.desired_position(0.31, 0.3) == 0.3
    assert ch4.desired_position(-0.4, 0.3) == -0.3
    assert ch4.zone3_force_gain(f_s=5.0, x=0.31, kd=KD, c=0.15) == pytest.approx(-1 / KD)
    assert ch4.zone3_force_gain(f_s=-5.0, x=0.31, kd=KD, c=0.15) == pytest.approx(0.15 / KD)
    assert ch4.desired_velocity(2.0, 0.15 / KD) == pytest.approx(0.3 / KD)


# ------------------------------------------------------------------------------------------
# Gain bounds (4.48–4.51).


def test_critical_damping_and_resonance_bounds():
    kd = ch4.critical_damping_min_kd(M, KP, kc=KC)
    assert ch4.damping_ratio(M, KP, KC + kd) == pytest.approx(1.0, rel=1e-14)
    assert ch4.damping_case(M, KP, KC + kd) == "critical"
    assert ch4.damping_case(M, KP, KC + kd * 1.001) == "over"
    assert ch4.damping_case(M, KP, KC + kd * 0.999) == "under"
    # 4.14(b)'s gains: K_d = 50 units is over-damped on the bare link, under-damped with the mass.
    assert ch4.damping_ratio(M, KP, KC + KD) > 1 > ch4.damping_ratio(M_LOADED, KP, KC + KD)
    w_r = 400.0
    kp = ch4.resonance_max_kp(M, w_r)
    assert ch4.natural_frequency(M, kp) == pytest.approx(w_r / 2, rel=1e-14)


def test_cutting_ratio_round_trip():
    assert ch4.cutting_force(10.0, 0.02) == pytest.approx(0.2)
    assert ch4.cutting_force_ratio(0.2, 0.02) == pytest.approx(10.0)
    with pytest.raises(ValueError, match="speed"):
        ch4.cutting_force_ratio(1.0, 0.0)


# ------------------------------------------------------------------------------------------
# The rig's identification (4.71–4.84) and the units of eq. 4.80.


def _step_ode(theta_d, j, b, kp, tau_f, kd=0.0):
    """The PD step from rest with Coulomb friction opposing θ̇ > 0, over the first half cycle."""
    xi = ch4.pd_damping_ratio(j, b, kp, kd)
    wd = math.sqrt(kp / j) * math.sqrt(1 - xi * xi)
    t_end = math.pi / wd

    def rhs(_t, y):
        return [y[1], (kp * (theta_d - y[0]) - (b + kd) * y[1] - tau_f) / j]

    sol = solve_ivp(rhs, (0.0, t_end), [0.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-15, dense_output=True)
    assert sol.success
    return sol, t_end


def test_step_response_4_78_corrected_and_overshoot_4_79_match_the_ode():
    j, b, tf = ch4.J_KG_M2, ch4.B_NM_S_PER_RAD, ch4.TAU_F_NM
    for kp_units, kd_units in [(4000, 0), (5000, 0), (4000, 10)]:
        kp, kd = ch4.si_gain(kp_units), ch4.si_gain(kd_units)
        sol, t_end = _step_ode(0.01, j, b, kp, tf, kd)
        for t in [0.0, 0.2 * t_end, 0.5 * t_end, 0.9 * t_end, t_end]:
            assert ch4.step_response_coulomb(t, 0.01, j, b, kp, tf, kd) == pytest.approx(sol.sol(t)[0], rel=1e-8, abs=1e-13)
        assert sol.sol(t_end)[1] == pytest.approx(0.0, abs=1e-9)  # θ̇ = 0 at π/ω_d: the half cycle ends
        assert ch4.step_overshoot_coulomb(0.01, j, b, kp, tf, kd) == pytest.approx(sol.sol(t_end)[0] - 0.01, rel=1e-8)
    # The printed phase tan⁻¹(ξ/√(1−ξ²)) does not start at θ = 0.
    xi = ch4.pd_damping_ratio(j, b, ch4.si_gain(4000))
    amp = 0.01 - tf / ch4.si_gain(4000)
    printed_theta0 = amp - amp * math.sin(math.atan(xi / math.sqrt(1 - xi * xi))) / math.sqrt(1 - xi * xi)
    assert printed_theta0 > 0.5 * amp


def test_eq_4_80_is_in_newton_metres_not_dac_units():
    j, b, tf = ch4.J_KG_M2, ch4.B_NM_S_PER_RAD, ch4.TAU_F_NM
    # ω_d at K_p = 4000 units: the text reports 143 ("Hz", i.e. rad/s).
    w_nm = ch4.damped_frequency(j, b, ch4.si_gain(4000))
    w_dac = ch4.damped_frequency(j, b, 4000.0)
    assert w_nm == pytest.approx(143.0, rel=0.05)
    assert w_dac > 2.5 * 143.0 and 2 * math.pi * 143.0 > 6 * w_nm  # neither DAC units nor Hz fit
    # 4.2.1.2: no overshoot for θ_d = 0.01, K_p = 4000 from K_d ≈ 23 units (measured: near 30).
    kd_nm = brentq(lambda kd: ch4.step_overshoot_coulomb(0.01, j, b, ch4.si_gain(4000), tf, ch4.si_gain(kd)), 0.0, 30.0)
    kd_dac = brentq(lambda kd: ch4.step_overshoot_coulomb(0.01, j, b, 4000.0, tf, kd), 0.0, 16.0)
    assert kd_nm == pytest.approx(23.0, rel=0.12)
    assert abs(kd_dac - 23.0) > 3 * abs(kd_nm - 23.0)
    assert ch4.pd_damping_ratio(j, b, ch4.si_gain(4000), ch4.si_gain(kd_nm)) == pytest.approx(0.67, abs=0.015)
    # 4.2.3: the link did not move before the hand's force beat the friction, "about 3.5 N".
    assert pytest.approx(3.5, rel=0.03) == ch4.TAU_S_NM / ch4.LINK_M


# ------------------------------------------------------------------------------------------
# The bookkeeping.


def _cited(doc):
    """Equation numbers a docstring cites, with ranges such as '4.7–4.13' expanded."""
    cited = set()
    for lo, hi in re.findall(r"(?<![\d.])4\.(\d{1,2})(?:–4\.(\d{1,2}))?(?!\d)", doc):
        cited.update(f"4.{n}" for n in range(int(lo), int(hi or lo) + 1))
    return cited


def _mentions(fn, eq):
    return eq in _cited(inspect.getdoc(fn) or "")


def test_corrections_name_only_equations_the_module_implements():
    assert ch4.CORRECTIONS, "the OCR'd chapter has misprints; the table must list them"
    seen = set()
    for row in ch4.CORRECTIONS:
        assert set(row) == {"eq", "printed", "corrected", "how"}, row
        assert all(isinstance(v, str) and v.strip() for v in row.values()), row
        assert row["printed"] != row["corrected"], row
        assert row["eq"] in ch4.EQUATIONS, f"CORRECTIONS names {row['eq']}, which no function implements"
        assert _mentions(ch4.EQUATIONS[row["eq"]], row["eq"]), row["eq"]
        assert row["eq"] not in seen, f"{row['eq']} is listed twice"
        seen.add(row["eq"])


def test_every_registered_equation_is_documented_where_it_is_implemented():
    for eq, fn in ch4.EQUATIONS.items():
        assert re.fullmatch(r"4\.\d{1,2}", eq), eq
        assert callable(fn) and fn.__module__ == ch4.__name__
        assert _mentions(fn, eq), f"{fn.__name__}'s docstring does not cite eq. {eq}"
    for name in [
        "stopping_distance_underdamped",
        "stopping_distance_overdamped",
        "stopping_distance_critical",
        "steady_velocity_underdamped",
        "steady_velocity_overdamped",
        "steady_velocity_critical",
        "zone3_steady_error",
        "zone3_steady_error_modified_damping",
        "critical_damping_min_kd",
        "resonance_max_kp",
        "cutting_force",
    ]:
        doc = inspect.getdoc(getattr(ch4, name))
        assert doc and re.search(r"\[(m|m/s|N|N·s/m|N/m|kg|s)[^\]]*\]", doc), f"{name} gives no SI units"
    for note in ch4.NOTES:
        assert set(note) == {"where", "note"}
