"""knee-ctl stability's map agrees with the lockstep simulation at sampled points, with the
target's computation delay as a fraction of a tick on both sides."""

import numpy as np
import pytest

from knee_ctl.arm.rig_model import decode_rig
from knee_ctl.thesis.one_dof import OneDofCase, run, theta
from knee_ctl.tools.stability_map import stability_map


def _settles(ts2_s: float, delay: float) -> tuple[bool, float]:
    case = OneDofCase(kp=540.0, kd=20.0, ts2_s=ts2_s, dt_s=10 * ts2_s, q0_rad=0.05, x2_rad=0.0, duration_s=0.6, compute_delay_ticks=delay)
    _, th = theta(run(case))
    last = float(np.max(np.abs(th[-20:])))
    return last < 1e-4 * 0.05, last


@pytest.mark.parametrize(
    "ts2_s, delay",
    # 2 and 3 ms without delay: stable and not; 1.5 ms: stable at 0.3 of a tick, not at 0.5
    # (ρ 0.970 and 1.041); 1 ms: stable at 0.5, not at one whole tick (0.975 and 1.007). The
    # rig's plant runs 10 sub-steps a tick, so these fractions fall on its steps.
    [(2.0e-3, 0.0), (3.0e-3, 0.0), (1.5e-3, 0.3), (1.5e-3, 0.5), (1.0e-3, 0.5), (1.0e-3, 1.0)],
)
def test_the_map_predicts_whether_the_lockstep_loop_settles(ts2_s, delay):
    # The one-link rig (J = 0.023 kg·m², B = 1.86 N·m·s/rad) held in zone III at the boundary by
    # K_p = 540, K_d = 20; the lockstep target applies each tick's torque `delay` of a tick after
    # its read and filters the one-tick velocity at 0.45/Ts2 Hz, so the map is asked the same.
    rho = stability_map(0.023, 1.86, [ts2_s], [540.0], [20.0], delay_samples=delay, velocity_filter_hz=0.45 / ts2_s)[0, 0, 0]
    settled, last = _settles(ts2_s, delay)
    assert (rho < 1.0) == settled, f"Ts2 {ts2_s * 1e3:g} ms, delay {delay:g}: spectral radius {rho:.3f}, final error {last:.3g} rad"


# The coupled arm (knee_stability::coupled) against the nonlinear two-link lockstep: the
# built-in rig with its joints' Coulomb friction and stiction off, held by a constant command
# (the zone logic held: zone III's gains on both joints, K_p 1350 N·m/rad and K_d 10.8 N·m·s/rad,
# about the start at θ2 = 90°), started 0.3 mrad (ten encoder counts) off it; no computation delay, the reproductions'
# 150 Hz velocity filter. Per joint (the thesis's analysis) every case is stable; the arm is not.


def _arm_error_growth(ts2_s: float, kp: float, kd: float, duration_s: float = 0.4) -> tuple[float, float]:
    """The frictionless arm held by one command (knee_ctl.thesis.held): max |q − q_d| over the
    run's last 20 ticks against the offset it started with, and the largest |effort| (N·m)."""
    from knee_ctl.thesis import held

    h = held.two_link(ts2_s, np.diag([kp, kp]), np.diag([kd, kd]), fc=150.0, duration_s=duration_s)
    return h.growth, h.effort_nm


@pytest.mark.parametrize("ts2_s", [1e-3, 625e-6, 2e-3])
def test_the_coupled_radius_predicts_the_arm_lockstep_and_the_per_joint_one_does_not(ts2_s):
    import math

    from knee_ctl import _native
    from knee_ctl.arm.dynamics import ArmDynamics
    from knee_ctl.control import coupled_stability as sc
    from knee_ctl.thesis import held

    kp, kd = 1350.0, 10.8
    arm = ArmDynamics.from_rig(decode_rig(_native.parse_rig(held.frictionless_arm_toml())))
    m = sc.mass_matrices(arm, [math.pi / 2])
    coupled = float(sc.joint_space_radii(arm, [math.pi / 2], (kp, kp), (kd, kd), ts2_s, 0.0, 150.0)[0])
    per_joint = max(float(_native.stability_map(float(m[0, j, j]), 0.0, np.array([ts2_s]), np.array([kp]), np.array([kd]), 0.0, 150.0)[0, 0, 0]) for j in (0, 1))
    growth, effort = _arm_error_growth(ts2_s, kp, kd)
    # Growing: the error ends well past where it started and the effort saturates at its
    # 13 N·m limit; decaying: it ends well inside it (within an encoder count of 31 µrad).
    grew, decayed = growth > 3.0 and effort > 12.9, growth < 0.1 and effort < 12.9
    assert grew or decayed, f"Ts2 {ts2_s * 1e3:g} ms: neither grew nor decayed (error ×{growth:.3g}, effort {effort:.3g} N·m)"
    assert (coupled > 1.0) == grew, f"Ts2 {ts2_s * 1e3:g} ms: coupled ρ {coupled:.3f}, lockstep error ×{growth:.3g}, effort {effort:.3g} N·m"
    if ts2_s == 1e-3:
        assert per_joint < 1.0 < coupled, f"per joint ρ {per_joint:.3f}, coupled {coupled:.3f}"
