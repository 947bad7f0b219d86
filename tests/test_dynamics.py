"""The host's dynamics model (knee_ctl.dynamics) against an independent Lagrangian and 6.16."""

import numpy as np
import pytest

from knee_ctl import scenario
from knee_ctl.dynamics import ArmDynamics
from knee_ctl.strategies import Decoupled, build


@pytest.fixture(scope="module")
def model():
    return ArmDynamics.from_rig(scenario.load()["rig"])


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
                t = lambda d: model.kinetic_energy(q, d)  # noqa: E731
                hess[i, j] = (t(ei + ej) - t(ei - ej) - t(-ei + ej) + t(-ei - ej)) / (4 * h * h)
        assert np.allclose(hess, model.mass_matrix(q), rtol=1e-6, atol=1e-9)


def test_coriolis_is_the_lagrangian_remainder(model):
    """With q̈ = 0, d/dt(∂T/∂q̇) − ∂T/∂q = (∂²T/∂q̇∂q) q̇ − ∂T/∂q = h(q, q̇) (6.11)."""
    rng = np.random.default_rng(4)
    for _ in range(10):
        q, dq = rng.uniform(-2, 2, 3), rng.uniform(-3, 3, 3)
        dtdq = lambda qq: _grad(lambda d: model.kinetic_energy(qq, d), dq, h=1e-2)  # noqa: E731  (T is quadratic in q̇: exact)
        h = 1e-5
        mixed = np.column_stack([(dtdq(q + np.eye(3)[k] * h) - dtdq(q - np.eye(3)[k] * h)) / (2 * h) for k in range(3)])
        lagrange = mixed @ dq - _grad(lambda qq: model.kinetic_energy(qq, dq), q)
        assert np.allclose(lagrange, model.coriolis(q, dq), atol=1e-6)


def test_the_numbers_of_6_16_and_7_3_2(model):
    m = model.mass_matrix([0.0, np.pi / 2, 0.0])
    assert m[0, 0] == pytest.approx(0.032, abs=5e-4) and m[0, 1] == pytest.approx(0.0132, abs=5e-4)
    alpha, beta, delta = model.constants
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
    s = build(r["strategy"])
    assert isinstance(s, Decoupled) and s.name == "damping-decoupled"
    assert r["strategy"]["decoupling"] is True


def test_decoupling_off_for_damping_decoupled_is_refused():
    with pytest.raises(scenario.ScenarioError, match="strategy.decoupling"):
        scenario.load(None, {"strategy": {"name": "damping-decoupled", "decoupling": False, "kp_free": [0, 0, 0], "kd_free": [2.7, 2.7, 300], "kp_boundary": [1350, 1350, 40000], "kd_boundary": [13.5, 10.8, 500]}})
