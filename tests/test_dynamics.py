"""The host's dynamics model (knee_ctl.arm.dynamics) against an independent Lagrangian and 6.16."""

import itertools
import re

import numpy as np
import pytest

from knee_ctl.arm.dynamics import ArmDynamics
from knee_ctl.config import scenario
from knee_ctl.strategies import Decoupled, build


@pytest.fixture(scope="module")
def model():
    return ArmDynamics.from_rig(scenario.load().rig)


def _grad(f, x, h=1e-6):
    g = np.zeros(3)
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        g[i] = (f(x + e) - f(x - e)) / (2 * h)
    return g


def test_mass_matrix_is_the_hessian_of_the_kinetic_energy(model):
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = rng.uniform(-2, 2, 3)
        h = 1e-3
        hess = np.zeros((3, 3))
        for i in range(3):
            for j in range(3):
                ei, ej = np.eye(3)[i] * h, np.eye(3)[j] * h
                t = lambda d, q=q: model.kinetic_energy(q, d)  # noqa: E731
                hess[i, j] = (t(ei + ej) - t(ei - ej) - t(-ei + ej) + t(-ei - ej)) / (4 * h * h)
        assert np.allclose(hess, model.mass_matrix(q), rtol=1e-6, atol=1e-9)


def test_coriolis_is_the_lagrangian_remainder(model):
    """With q̈ = 0, d/dt(∂T/∂q̇) − ∂T/∂q = (∂²T/∂q̇∂q) q̇ − ∂T/∂q = h(q, q̇) (6.11)."""
    rng = np.random.default_rng(4)
    for _ in range(10):
        q, dq = rng.uniform(-2, 2, 3), rng.uniform(-3, 3, 3)
        dtdq = lambda qq, dq=dq: _grad(lambda d: model.kinetic_energy(qq, d), dq, h=1e-2)  # noqa: E731  (T is quadratic in q̇: exact)
        h = 1e-5
        mixed = np.column_stack([(dtdq(q + np.eye(3)[k] * h) - dtdq(q - np.eye(3)[k] * h)) / (2 * h) for k in range(3)])
        lagrange = mixed @ dq - _grad(lambda qq, dq=dq: model.kinetic_energy(qq, dq), q)
        assert np.allclose(lagrange, model.coriolis(q, dq), atol=1e-6)


def test_the_numbers_of_6_16_and_7_3_2(model):
    m = model.mass_matrix([0.0, np.pi / 2, 0.0])
    assert m[0, 0] == pytest.approx(0.032, abs=5e-4) and m[0, 1] == pytest.approx(0.0132, abs=5e-4)
    _alpha, beta, _delta = model.constants
    assert 2 * beta == pytest.approx(0.0223, abs=1e-4) and beta == pytest.approx(0.0111, abs=1e-4)
    # 7.3.2: at θ2 = 90°, θ̇ = (1, 1) rad/s the velocity terms are 0.033 and 0.011 N·m.
    h = model.coriolis([0.0, np.pi / 2, 0.0], [1.0, 1.0, 0.0])
    assert abs(h[0]) == pytest.approx(0.033, abs=1e-3) and h[1] == pytest.approx(0.011, abs=1e-3)


def test_inverse_and_forward_agree(model):
    rng = np.random.default_rng(5)
    q, dq, ddq = rng.uniform(-2, 2, 3), rng.uniform(-1, 1, 3), rng.uniform(-5, 5, 3)
    assert np.allclose(model.forward(q, dq, model.inverse(q, dq, ddq)), ddq)


def test_damping_decoupled_builds_with_the_feedforward():
    r = scenario.load(None, {"strategy": {"name": "damping-decoupled", "kp_free": [0, 0, 0], "kd_free": [2.7, 2.7, 300], "kp_boundary": [1350, 1350, 40000], "kd_boundary": [13.5, 10.8, 500]}})
    s = build(r.strategy)
    assert isinstance(s, Decoupled) and s.name == "damping-decoupled"
    assert r.strategy.decoupling is True


def test_decoupling_off_for_damping_decoupled_is_refused():
    with pytest.raises(scenario.ScenarioError, match=re.escape("strategy.decoupling")):
        gains = {"kp_free": [0, 0, 0], "kd_free": [2.7, 2.7, 300], "kp_boundary": [1350, 1350, 40000], "kd_boundary": [13.5, 10.8, 500]}
        scenario.load(None, {"strategy": {"name": "damping-decoupled", "decoupling": False, **gains}})


def test_host_model_predicts_the_simulated_plants_accelerations():
    """Open loop (K_p = K_d = 0, τ_ff only) on the lockstep rig: the plant's true θ̈ over each
    1 ms host period is M⁻¹(τ − h − c sgn θ̇) of the host model, at the period's midpoint."""
    import tomllib
    from pathlib import Path

    from knee_ctl import _native
    from knee_ctl.wire.messages import CMD, COL, Command, StateView

    data = tomllib.loads(scenario.default_scenario_text())
    data["rates"] = {"ts1_ms": 1.0, "ts2_us": 100.0}
    data["target"]["velocity_window_us"] = 200.0
    data["hand"] = {"model": "none"}
    data["peripherals"] = {"can": "none"}
    r = scenario.resolve(data, Path.cwd())
    sim = _native.Lockstep(scenario.native_world(r), 1)
    model = ArmDynamics.from_rig(r.rig)
    rng = np.random.default_rng(7)
    z = np.zeros((3, 3))
    rows, tau = [], np.zeros(3)
    for i in range(120):
        if i % 20 == 0:
            tau = np.array([*rng.uniform(-0.9, 0.9, 2), 0.0])
        st = StateView(sim.state())
        flags = CMD["SERVO_ENABLE"] | CMD["DEADMAN"] | (CMD["REARM"] if i < 3 else 0)
        sim.step(Command(seq=i + 1, state_tick=st.tick, host_time_s=st.time_s, flags=flags, q_d=st.q.copy(), kp=z, kd=z, tau_ff=tau, effort_limit=np.array([8.0, 8.0, 60.0])).to_vector())
        tr = sim.truth()
        assert tr is not None
        rows.append((tr["time_s"], np.array(tr["q"]), np.array(tr["dq"])))
    tel = sim.drain()
    checked = 0
    for (t0, q0, d0), (t1, q1, d1) in itertools.pairwise(rows):
        span = tel[(tel[:, COL["time_s"]] >= t0 - 1e-9) & (tel[:, COL["time_s"]] <= t1 + 1e-9)]
        efforts = span[:, COL["effort0"] : COL["effort0"] + 3]
        if len(span) < 10 or np.any(d0[:2] * d1[:2] <= 0) or not np.all(efforts == efforts[0]) or np.any(span[:, COL["flags"]] != span[0, COL["flags"]]):
            continue  # a joint stops or starts (stick–slip), the torque or the mode changes in the interval
        effort = efforts[0]
        qm, dm = (q0 + q1) / 2, (d0 + d1) / 2
        pred = np.linalg.solve(model.mass_matrix(qm), effort - model.coriolis(qm, dm) - np.array(model.coulomb) * np.sign(dm))
        measured = (d1 - d0) / (t1 - t0)
        assert measured[:2] == pytest.approx(pred[:2], rel=2e-3, abs=0.05)
        checked += 1
    assert checked > 50


@pytest.mark.parametrize("field, value", [("friction_compensation", 1.5), ("cutting_compensation_n_s_per_m", -1.0), ("decoupling", "yes")])
def test_bad_decoupling_fields_are_refused_by_name(field, value):
    s = {"name": "damping", "kp_free": [0, 0, 0], "kd_free": [2.7, 2.7, 300], "kp_boundary": [1350, 1350, 40000], "kd_boundary": [13.5, 10.8, 500], field: value}
    with pytest.raises(scenario.ScenarioError, match=f"strategy.{field}"):
        scenario.load(None, {"strategy": s})
