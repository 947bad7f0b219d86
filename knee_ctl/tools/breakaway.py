"""The breakaway force in the free zone (beyond the thesis, docs/wall.md): the hand force it
takes to start the cutter moving in zone I, measured in lockstep by ramping the hand.

The thesis got 3.5 N with implicit control and 0.5 N with modified damping (7.3). Here the
hand is eq. 5.49's spring, its anchor moved away from the resting cutter so that its force
ramps at `rate_n_per_s`; the breakaway force is the calibrated force sensor's reading (eqs.
7.2, 7.5, B.4, B.6, what the thesis's rig would measure) on the first host cycle the cutter has
moved `moved_m` from where it rested. The same interpreter, target and rig as every run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from knee_ctl.config import resolved as r
from knee_ctl.config.scenario import Resolved, with_bare_hand
from knee_ctl.control.build import build_interpreter
from knee_ctl.processes.lockstep import LockstepWorld
from knee_ctl.wire.messages import StateView

#: The cutter has broken away once it has moved this far from its rest, m.
MOVED_M = 1e-4
#: The spring of the ramped hand, N/m (stiff enough that its anchor leads the cutter by mm only).
SPRING_N_PER_M = 2000.0
#: The cutter settles this long in the hand's grip before the ramp starts, s.
SETTLE_S = 0.3


@dataclass(frozen=True)
class Breakaway:
    strategy: str
    #: The force sensor's reading when the cutter broke away, N (None: it never moved).
    force_n: float | None
    #: The hand's spring force then (K × anchor lead), N.
    spring_n: float | None
    time_s: float | None
    #: The ramp's direction in the base frame, degrees.
    direction_deg: float = 0.0


def breakaway(resolved: Resolved, direction: tuple[float, float] = (1.0, 0.0), rate_n_per_s: float = 2.0, max_n: float = 10.0) -> Breakaway:
    """Ramps the hand's force along `direction` (base frame, unit) from rest in zone I."""
    hand = r.SpringHandConfig(stiffness_n_per_m=SPRING_N_PER_M, damping_n_s_per_m=0.0, force_limit_n=max_n + 1.0)
    res = with_bare_hand(resolved, hand)
    world = LockstepWorld(res)
    interp = build_interpreter(res)
    d = np.array([direction[0], direction[1], 0.0]) / math.hypot(*direction)
    rest = None
    try:
        while True:
            state = StateView(world.sim.state())  # the newest, after the last period's ticks
            x = np.array(interp.arm.forward(state.q))
            if state.time_s >= SETTLE_S and rest is None:
                rest = x
            ramp = 0.0 if rest is None else rate_n_per_s * (state.time_s - SETTLE_S)
            if ramp > max_n:
                return Breakaway(interp.strategy.name, None, None, None, _deg(d))
            anchor = (rest if rest is not None else x) + d * ramp / SPRING_N_PER_M
            world.sim.set_hand(tuple(anchor), True)
            if rest is not None and np.linalg.norm(x - rest) >= MOVED_M:
                return Breakaway(interp.strategy.name, float(np.linalg.norm(state.force_n)), float(SPRING_N_PER_M * np.linalg.norm(anchor - x)), state.time_s, _deg(d))
            world.cycle(interp)
    finally:
        world.close()


#: The directions of :func:`every_direction`, degrees in the base frame: six, 60° apart (each
#: joint's stiction is met with both signs and at both of the arm's lever arms).
DIRECTIONS_DEG = (0.0, 60.0, 120.0, 180.0, 240.0, 300.0)


def _deg(d: np.ndarray) -> float:
    return round(math.degrees(math.atan2(d[1], d[0])) % 360.0, 6)


def every_direction(resolved: Resolved, directions_deg: tuple[float, ...] = DIRECTIONS_DEG, rate_n_per_s: float = 2.0, max_n: float = 10.0) -> list[Breakaway]:
    """:func:`breakaway` along each direction, in order."""
    return [breakaway(resolved, (math.cos(math.radians(a)), math.sin(math.radians(a))), rate_n_per_s, max_n) for a in directions_deg]


def worst(found: list[Breakaway]) -> Breakaway:
    """The direction that takes the most force (one that never moved is the worst)."""
    return max(found, key=lambda b: math.inf if b.force_n is None else b.force_n)
