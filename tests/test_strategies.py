"""The Cartesian-stiffness and modified-damping strategies: their equations and their runs."""

import copy
import math

import numpy as np
import pytest
from msgspec.structs import replace

from knee_ctl.config import scenario
from knee_ctl.constraint import Query
from knee_ctl.control.build import build_interpreter
from knee_ctl.processes.lockstep import run_sim
from knee_ctl.strategies import Damping, ImplicitCartesian, Situation
from knee_ctl.strategies.damping import dead_zone_saturation


def resolved_with(name: str, **strategy) -> scenario.Resolved:
    text = scenario.default_scenario_text().replace('name = "implicit-joint"', f'name = "{name}"')
    r = scenario.resolve(__import__("tomllib").loads(text), __import__("pathlib").Path.cwd())
    return replace(r, strategy=replace(r.strategy, **strategy))


def situation(interp, zone: int, normal=(1.0, 0.0, 0.0), force=(0.0, 0.0, 0.0), depth=1.2, dq=(0.0, 0.0, 0.0)) -> Situation:
    q = np.array(interp.arm.inverse((0.15, 0.15, 0.0), elbow=1.0))
    j = interp.arm.jacobian(q)
    query = Query(zone, depth, -0.001 if zone == 3 else 0.005, tuple(normal), (0.15, 0.15, 0.0), (0.15, 0.15, 0.0))
    return Situation(q=q, dq=np.array(dq), x=(0.15, 0.15, 0.0), v=j @ np.array(dq), jacobian=j, force_n=np.array(force), query=query)


def test_cartesian_gains_are_jt_k_j_in_the_boundary_frame():
    r = resolved_with("implicit-cartesian")
    interp = build_interpreter(r)
    strat = ImplicitCartesian.from_config(r.strategy)
    a = math.radians(30)
    s = situation(interp, 3, normal=(math.cos(a), math.sin(a), 0.0))
    law = strat.parameters(s)
    n, t = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    kn, kt = r.strategy.kpc_boundary
    k_xy = kn * np.outer(n, n) + kt * np.outer(t, t)
    j = s.jacobian[:2, :2]
    assert law.kp[:2, :2] == pytest.approx(j.T @ k_xy @ j)  # eq. 5.31
    # The stiffness felt at the cutter along the normal is K_pc's normal value.
    k_cart = np.linalg.inv(j.T) @ law.kp[:2, :2] @ np.linalg.inv(j)
    assert n @ k_cart @ n == pytest.approx(kn)
    assert t @ k_cart @ t == pytest.approx(kt)


def test_cartesian_safeguards_of_7_3_2():
    r = resolved_with("implicit-cartesian", kdc_boundary=[675.0, 1.0], kp_floor=[1e6, 1e6], kd_floor=[3.0, 3.0])
    strat = ImplicitCartesian.from_config(r.strategy)
    _, _, kdn, kdt = strat.cartesian_gains(3, 1.2, True)
    assert kdt >= 0.5 * kdn, "the tangential damping is kept close to the normal one"
    interp = build_interpreter(r)
    law = strat.parameters(situation(interp, 1))
    assert np.all(np.diag(law.kd)[:2] >= 3.0), "no joint with both gains tiny"


def test_dead_zone_and_saturation_of_fig_7_20():
    assert np.all(dead_zone_saturation(np.array([0.2, 0.0, 0.0]), 0.3, 15.0) == 0.0)
    assert dead_zone_saturation(np.array([3.0, 4.0, 0.0]), 0.3, 15.0) == pytest.approx(np.array([3.0, 4.0, 0.0]) * 4.7 / 5.0)
    assert np.linalg.norm(dead_zone_saturation(np.array([100.0, 0.0, 0.0]), 0.3, 15.0)) == pytest.approx(14.7)


def test_damping_follows_the_hand_and_only_along_the_boundary_in_zone_three():
    r = resolved_with("damping", normal_feedforward=False)
    interp = build_interpreter(r)
    strat = Damping.from_config(r.strategy)
    f = np.array([5.0, 5.0, 0.0])
    free = strat.parameters(situation(interp, 1, force=f))
    v = situation(interp, 1).jacobian @ free.dq_d
    kf = r.strategy.kf_free
    assert v == pytest.approx(kf * dead_zone_saturation(f, r.strategy.force_dead_zone_n, r.strategy.force_saturation_n))  # 5.35
    s3 = situation(interp, 3, normal=(1.0, 0.0, 0.0), force=f)
    v3 = s3.jacobian @ strat.parameters(s3).dq_d
    assert v3[0] == pytest.approx(0.0, abs=1e-12), "no velocity command across the boundary (5.38)"
    assert v3[1] > 0.0
    # Pulling back inward: the whole force is followed.
    s_in = situation(interp, 3, normal=(1.0, 0.0, 0.0), force=-f)
    assert (s_in.jacobian @ strat.parameters(s_in).dq_d)[0] < 0.0


@pytest.mark.parametrize("name", ["implicit-cartesian", "damping"])
def test_every_strategy_keeps_the_cutter_inside(name, tmp_path):
    s = run_sim(resolved_with(name), 4.0, tmp_path)
    assert s["strategy"] == name
    assert s["max_penetration_mm"] < 1.0
    assert s["commands_rejected"] == 0, "the target accepts the strategy's full gain matrices"
    assert [e["cause"] for e in s["safe_state_entries"]] == ["stop"]


@pytest.mark.slow
def test_modified_damping_is_more_accurate_than_implicit_control(tmp_path):
    """6.2.2 / 7.4: modified damping keeps the cutter nearer the boundary than implicit control."""
    implicit = run_sim(copy.deepcopy(scenario.load()), 4.0, tmp_path / "implicit")
    damping = run_sim(resolved_with("damping"), 4.0, tmp_path / "damping")
    assert damping["max_penetration_mm"] < implicit["max_penetration_mm"]


def test_the_checking_rule_of_4_65_in_three_dof():
    """After eq. 4.65: in zone III with the hand pushing out, K_f = −1/K_d on the normal force.
    In 3 DOF that is θ̇_d2 = −K_d⁻¹ Jᵀ F_n (5.41): K_d θ̇_d2 cancels the hand's normal torque."""
    r = resolved_with("damping", normal_feedforward=True)
    interp = build_interpreter(r)
    strat = Damping.from_config(r.strategy)
    f = np.array([6.0, 3.0, 0.0])
    s3 = situation(interp, 3, normal=(1.0, 0.0, 0.0), force=f)
    law = strat.parameters(s3)
    fs = dead_zone_saturation(f, r.strategy.force_dead_zone_n, r.strategy.force_saturation_n)
    f_n, f_t = np.array([fs[0], 0.0, 0.0]), np.array([0.0, fs[1], 0.0])
    dq_d1 = np.linalg.solve(s3.jacobian, r.strategy.kf_boundary * f_t)  # 5.38
    assert law.kd @ (law.dq_d - dq_d1) == pytest.approx(-(s3.jacobian.T @ f_n))  # 5.41
    # Moving back in (F_s·n < 0): the whole force is followed with K_f (5.35), no cancelling term.
    s_in = situation(interp, 3, normal=(1.0, 0.0, 0.0), force=-f)
    assert strat.parameters(s_in).dq_d == pytest.approx(np.linalg.solve(s_in.jacobian, r.strategy.kf_boundary * -fs))


@pytest.mark.parametrize("name", ["implicit-joint", "implicit-cartesian", "damping", "damping-decoupled"])
def test_integral_only_in_zone_three_beyond_its_distance_and_clamped(name):
    from knee_ctl.strategies import build

    r = resolved_with(name, ki=[100.0, 100.0, 0.0], integral_distance_m=0.0005, integral_limit=[0.3, 0.3, 1.0])
    strat = build(r.strategy)
    interp = build_interpreter(r)

    def law(zone, distance):
        s = situation(interp, zone)
        s = Situation(**{**s.__dict__, "query": Query(zone, 1.2, distance, (1.0, 0.0, 0.0), (0.15, 0.15, 0.0), (0.15, 0.15, 0.0))})
        return strat.parameters(s)

    assert law(3, -0.001).integral_enable, "deep in zone III"
    assert not law(3, -0.0002).integral_enable, "in zone III, but not beyond the set distance"
    assert not law(2, 0.002).integral_enable and not law(1, 0.008).integral_enable
    deep = law(3, -0.001)
    assert deep.ki == pytest.approx(np.diag([100.0, 100.0, 0.0])) and deep.integral_limit == pytest.approx([0.3, 0.3, 1.0])


def test_the_host_rate_integral_sums_the_seen_error_every_host_period_and_clamps():
    """integral_at = "host" (Fig. 6.9's slow-rate integral): no INTEGRAL_ENABLE; τ_ff = K_i Σ e·Ts1
    with e = J⁻¹(boundary point − x), held at its clamp, reset outside its zone."""
    from knee_ctl.strategies import build

    r = resolved_with("implicit-joint", ki=[100.0, 100.0, 0.0], integral_distance_m=0.0005, integral_limit=[0.3, 0.3, 1.0], integral_at="host")
    strat = build(r.strategy)
    interp = build_interpreter(r)
    base = situation(interp, 3)
    x = np.array(base.x)
    bp = x + np.array([-0.001, 0.0005, 0.0])  # the boundary point, 1 mm back in x
    s = Situation(**{**base.__dict__, "query": Query(3, 1.2, -0.001, (1.0, 0.0, 0.0), tuple(bp), tuple(bp))})
    e = np.linalg.solve(s.jacobian, bp - x)
    ts1 = r.strategy.ts1_s
    first, second = strat.parameters(s), strat.parameters(s)
    assert not first.integral_enable and first.ki == pytest.approx(np.zeros((3, 3)))
    assert first.tau_ff == pytest.approx(np.diag([100.0, 100.0, 0.0]) @ e * ts1)
    assert second.tau_ff == pytest.approx(2 * first.tau_ff)
    prev = first.tau_ff
    for _ in range(100_000):
        held = strat.parameters(s).tau_ff
        if np.array_equal(held, prev):
            break
        prev = held
    assert np.array_equal(held, prev), "the sum holds once the next step would pass the clamp"
    assert np.any(np.abs(held[:2]) >= 0.29), "it got there: within a step of the 0.3 N·m clamp"
    assert np.all(np.abs(held) <= np.array([0.3, 0.3, 1.0]) + 1e-12)
    out = Situation(**{**base.__dict__, "query": Query(2, 0.5, 0.002, (1.0, 0.0, 0.0), tuple(x), tuple(x))})
    assert strat.parameters(out).tau_ff == pytest.approx(np.zeros(3))
    assert strat.parameters(s).tau_ff == pytest.approx(first.tau_ff), "reset outside zone III: it starts again"


def test_decoupling_feedforward_is_h_plus_f_at_steady_desired_velocity():
    from knee_ctl.arm.dynamics import ArmDynamics
    from knee_ctl.strategies import Decoupled, build

    r = resolved_with("damping-decoupled")
    strat = build(r.strategy)
    assert isinstance(strat, Decoupled)
    interp = build_interpreter(r)
    model = ArmDynamics.from_rig(r.rig)
    dq = np.array([0.3, -0.2, 0.0])
    s = situation(interp, 1, dq=dq)
    strat.parameters(s)  # the first cycle sets θ̇_d's previous value
    law = strat.parameters(s)
    assert law.tau_ff == pytest.approx(model.coriolis(s.q, dq) + model.friction(dq))  # θ̈_d = 0
    # A step in θ̇_d becomes a bounded M θ̈_d, and τ_ff stays within half the effort limit.
    s2 = situation(interp, 1, dq=dq, force=(15.0, 0.0, 0.0))
    assert np.all(np.abs(strat.parameters(s2).tau_ff) <= 0.5 * np.array(r.strategy.effort_limit) + 1e-12)


def test_the_wall_strategy_damps_only_the_normal_and_only_moving_out():
    """FreeWithWall: the free gains, plus Jᵀ b n nᵀ J moving out (b rising through zone II,
    none in zone I or moving in); the damping's force J K_d q̇ for a tangential velocity is zero."""
    interp = build_interpreter(resolved_with("wall"))
    st = interp.strategy
    free = np.diag(st.kd)
    n = np.array([1.0, 0.0, 0.0])
    out = situation(interp, 3, normal=n, dq=(0.0, 0.0, 0.0))
    j = out.jacobian
    dq_out = np.linalg.solve(j, np.array([0.01, 0.0, 0.0]))
    law = st.parameters(situation(interp, 3, normal=n, dq=tuple(dq_out)))
    extra = law.kd - np.diag(free)
    assert np.allclose(extra, st.normal_damping * np.outer(n @ j, n @ j))
    tangential = np.linalg.solve(j, np.array([0.0, 0.01, 0.0]))
    assert np.allclose(np.linalg.solve(j.T, extra @ tangential), 0.0, atol=1e-12), "no damping along the boundary"
    assert np.allclose(st.parameters(situation(interp, 1, normal=n, dq=tuple(dq_out))).kd, np.diag(free))
    assert np.allclose(st.parameters(situation(interp, 3, normal=n, dq=tuple(-dq_out))).kd, np.diag(free)), "moving in: free"
    half = st.parameters(situation(interp, 2, normal=n, depth=0.5, dq=tuple(dq_out))).kd - np.diag(free)
    assert np.allclose(half, 0.5 * extra)


def test_with_the_wall_the_desired_velocity_loses_its_outward_part_past_zone_one():
    """Modified damping with [wall]: in zones II–III the interpreter drops the outward part
    of J θ̇_d (the wall holds the boundary), keeping the tangential part; without [wall] the
    command is the strategy's own."""
    damping = resolved_with("damping")
    wall = scenario.load(None, {"wall": {"enabled": True}}).interpreter.wall
    walled = build_interpreter(replace(damping, interpreter=replace(damping.interpreter, wall=wall)))
    jac = walled.arm.jacobian(np.array(walled.arm.inverse((0.15, 0.15, 0.0), elbow=1.0)))
    n = (1.0, 0.0, 0.0)
    query = Query(2, 0.9, 0.001, n, (0.151, 0.15, 0.0), (0.151, 0.15, 0.0))
    dq_d = np.linalg.solve(jac, np.array([0.02, 0.01, 0.0]))
    kept = walled._along_the_wall(jac, dq_d, query)
    assert np.allclose(jac @ kept, [0.0, 0.01, 0.0])
    inward = np.linalg.solve(jac, np.array([-0.02, 0.01, 0.0]))
    assert np.allclose(walled._along_the_wall(jac, inward, query), inward)
