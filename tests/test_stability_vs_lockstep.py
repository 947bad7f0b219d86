"""knee-ctl stability's map agrees with the lockstep simulation at sampled points, with the
target's computation delay as a fraction of a tick on both sides."""

import numpy as np
import pytest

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
