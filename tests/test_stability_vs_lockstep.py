"""knee-ctl stability's map agrees with the lockstep simulation at sampled points."""

import numpy as np
import pytest

from knee_ctl.thesis.one_dof import OneDofCase, run, theta
from knee_ctl.tools.stability_map import stability_map


@pytest.mark.parametrize("ts2_s", [2.0e-3, 3.0e-3])
def test_the_map_predicts_whether_the_lockstep_loop_settles(ts2_s):
    # The one-link rig (J = 0.023 kg·m², B = 1.86 N·m·s/rad) held in zone III at the boundary by
    # K_p = 540, K_d = 20; the lockstep target applies each tick's torque in that tick (no
    # delay) and filters the one-tick velocity at 0.45/Ts2 Hz, so the map is asked the same.
    rho = stability_map(0.023, 1.86, [ts2_s], [540.0], [20.0], delay_samples=0, velocity_filter_hz=0.45 / ts2_s)[0, 0, 0]
    case = OneDofCase(kp=540.0, kd=20.0, ts2_s=ts2_s, dt_s=10 * ts2_s, q0_rad=0.05, x2_rad=0.0, duration_s=0.6)
    _, th = theta(run(case))
    settled = np.max(np.abs(th[-20:])) < 1e-4 * 0.05
    assert (rho < 1.0) == settled, f"Ts2 {ts2_s * 1e3:g} ms: spectral radius {rho:.3f}, final error {np.max(np.abs(th[-20:])):.3g} rad"
