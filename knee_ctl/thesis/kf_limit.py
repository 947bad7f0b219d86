"""7.4's K_f limit: modified damping vibrates when the cutter is held firmly and K_f is too large
(5.4: a larger K_f lowers the loop's damping). The thesis found vibration "when K_f is given
over 0.94 and the upper limit of the force signal f_2 equals 1500" ((mm/s)/gw, gw).

A firm grip is eq. 5.49's spring–damper hand with its anchor held still 1 mm from the resting
cutter (a 5 N push at 5 kN/m): a stable loop lets the cutter follow until the spring relaxes;
a vibrating one keeps the force swinging. Vibration: over the last 0.5 s of a 1.5 s run the
sensed force swings by more than VIBRATION_N peak to peak (the sensor's noise alone gives about
0.4 N), or the robot goes to the safe state. The limit is the least K_f that vibrates, bisected
on a log scale between KF_RANGE's ends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from knee_ctl.config import resolved as r
from knee_ctl.config.scenario import with_bare_hand
from knee_ctl.control.build import build_interpreter
from knee_ctl.processes.lockstep import LockstepWorld
from knee_ctl.thesis.two_link import DAMPING_GAINS, Case, resolve
from knee_ctl.wire.messages import StateView

#: The force's swing, peak to peak over the run's last 0.5 s, that is vibration, N.
VIBRATION_N = 1.0
#: K_f searched, (mm/s)/gw: from well below the thesis's 0.94 to the schema's bound (9.8).
KF_RANGE = (0.05, 9.8)
#: The grip's push: the anchor this far from the resting cutter, m.
PUSH_M = 1e-3
DURATION_S, SETTLE_S = 1.5, 0.2


@dataclass(frozen=True)
class Grip:
    """The hand holding the cutter: eq. 5.49's spring and damper."""

    stiffness_n_per_m: float
    damping_n_s_per_m: float


def swing_n(kf_units: float, f2_gw: float, grip: Grip) -> tuple[float, bool]:
    """The sensed force's peak-to-peak swing over the last 0.5 s (N) and whether the robot went
    to the safe state, for modified damping at K_f (both zones) and force saturation f_2."""
    case = Case(strategy={**DAMPING_GAINS, "kf_free": kf_units, "kf_boundary": kf_units, "force_saturation": f2_gw, "normal_feedforward": False}, duration_s=DURATION_S)
    res = with_bare_hand(resolve(case), r.SpringHandConfig(stiffness_n_per_m=grip.stiffness_n_per_m, damping_n_s_per_m=grip.damping_n_s_per_m, force_limit_n=50.0))
    world = LockstepWorld(res)
    interp = build_interpreter(res)
    rest: np.ndarray | None = None
    late: list[float] = []
    safe = False
    try:
        while True:
            s = StateView(world.sim.state())
            x = np.array(interp.arm.forward(s.q))
            if rest is None and s.time_s >= SETTLE_S:
                rest = x
            anchor = x if rest is None else rest + np.array([PUSH_M, 0.0, 0.0])
            world.sim.set_hand(tuple(anchor), True)
            if s.time_s > DURATION_S:
                break
            if s.time_s > DURATION_S - 0.5:
                late.append(float(np.linalg.norm(s.force_n[:2])))
            safe |= bool(s.safe) and s.time_s > SETTLE_S + 0.1
            world.cycle(interp)
    finally:
        world.close()
    return float(max(late) - min(late)), safe


def vibrates(kf_units: float, f2_gw: float, grip: Grip) -> bool:
    swing, safe = swing_n(kf_units, f2_gw, grip)
    return safe or swing > VIBRATION_N


def limit(f2_gw: float, grip: Grip, iterations: int = 5) -> float | None:
    """The least K_f ((mm/s)/gw) that vibrates, within a factor (9.8/0.05)^(1/2^iterations); None
    if even KF_RANGE's top does not, 0 if its bottom does."""
    lo, hi = KF_RANGE
    if not vibrates(hi, f2_gw, grip):
        return None
    if vibrates(lo, f2_gw, grip):
        return 0.0
    for _ in range(iterations):
        mid = math.sqrt(lo * hi)
        if vibrates(mid, f2_gw, grip):
            hi = mid
        else:
            lo = mid
    return math.sqrt(lo * hi)
