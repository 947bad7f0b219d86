"""Eqs. 6.1, 6.2, 6.4: FK, IK and the Jacobian of the Table 6.1 arm."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from knee_ctl.arm.kinematics import Arm, UnreachableError

ARM = Arm(0.13, 0.157)


@given(st.floats(-math.pi, math.pi), st.floats(0.05, math.pi - 0.05), st.floats(-0.06, 0.06))
def test_ik_of_fk_is_the_identity_over_the_workspace(t1, t2, z):
    for elbow in (t2, -t2):
        q = (t1, elbow, z)
        back = ARM.inverse(ARM.forward(q), elbow=elbow)
        assert math.remainder(back[0] - t1, 2 * math.pi) == pytest.approx(0.0, abs=1e-7)
        assert back[1] == pytest.approx(elbow, abs=1e-7)
        assert back[2] == z


@given(st.floats(-math.pi, math.pi), st.floats(-3.0, 3.0))
def test_jacobian_is_the_derivative_of_fk(t1, t2):
    q = np.array([t1, t2, 0.01])
    eps = 1e-7
    num = np.column_stack([(np.array(ARM.forward(q + e)) - np.array(ARM.forward(q - e))) / (2 * eps) for e in np.eye(3) * eps])
    assert ARM.jacobian(q) == pytest.approx(num, abs=1e-6)


def test_thesis_configuration():
    # θ1 = 0, θ2 = 90°: the cutter at (L1, L2).
    assert ARM.forward((0.0, math.pi / 2, 0.0)) == pytest.approx((0.13, 0.157, 0.0))


def test_unreachable_points_are_named():
    with pytest.raises(UnreachableError, match="outside the arm's reach"):
        ARM.inverse((0.5, 0.0, 0.0))
