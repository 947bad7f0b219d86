"""Touches made by the arm (docs/registration.md, "Touches made by the arm"): in a lockstep run,
before the first cut, the rig's probing hand (firmware_sim/src/probe.rs) carries the cutter,
spindle stopped, to each aim and comes in slowly until the bone's stiff contact stops it; the
host captures the point when its contact rule fires on what it sees, and the fit runs on
those points.

Two sides, kept apart. The world's: the touch list the scripted hand is given (where the plan,
or the eye on the bone, puts each point, and its approach direction). The host's: the
constraint-free law while it probes (before the fit the plan has no place; the cutter stays
off), and the capture from the state it reads: the encoders' joint positions through forward
kinematics (the ball's centre), the target's velocity estimate through the Jacobian, and the
force sensor's reading through its A/D."""

from __future__ import annotations

import json
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from knee_ctl.constraint.base import Query, region
from knee_ctl.registration.transform import Points

#: The cutter is carried over the bone this far above its top.
SAFE_HEIGHT_M = 15e-3


@dataclass(frozen=True)
class ContactRule:
    """A point is captured when the force sensor's reading along the touch's approach (the
    hand pushing in) has risen by at least `rise_n` over the last `rise_s` to at least
    `force_n`, while the tip's speed along the approach is under `speed_m_per_s`, all for
    `hold_s` (whole host periods): the force rises as the approach's speed falls against the
    stiff contact. Along the approach: the contact has no friction, so on a slope the ball
    slides along the bone under the push, on it all the while. Force at rest alone is not
    contact: the joints' stiction (0.45 N·m each, several newtons at the tip in some poses;
    the screw's 3.5 N) holds a cutter short of where the hand pulls it, in free air, at a
    steady or falling force; and where the hand turns back the cutter stops while its pull
    rises, outward. In free air the hand's push balances the law's damping and the friction
    (about 5 N on Z at the approach's 5 mm/s: 3 N of Coulomb friction, 300 N·s/m of damping);
    against the bone it reaches the hand's 12 N."""

    force_n: float = 8.0
    rise_n: float = 2.0
    rise_s: float = 0.25
    speed_m_per_s: float = 2e-3
    hold_s: float = 0.02

    def to_json(self) -> dict[str, float]:
        return {"force_n": self.force_n, "rise_n": self.rise_n, "rise_s": self.rise_s, "speed_mm_per_s": self.speed_m_per_s * 1e3, "hold_s": self.hold_s}


@dataclass(frozen=True)
class ProbingHand:
    """The scripted probing hand's settings (SI), sent with each touch."""

    clearance_m: float = 10e-3  # beyond the bone's largest displacement (5 mm and 5° at 60 mm)
    beyond_m: float = 20e-3
    approach_m_per_s: float = 5e-3
    carry_m_per_s: float = 20e-3
    push_n: float = 12.0
    carry_force_n: float = 15.0
    stiffness_n_per_m: float = 5000.0
    damping_n_s_per_m: float = 10.0
    settle_s: float = 0.2
    dwell_s: float = 0.3
    noise_n: float = 0.2
    resample_s: float = 0.005

    def touch_json(self, aim_m: Any, direction: Any, safe_z_m: float) -> str:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        return json.dumps({**d, "aim_m": [float(v) for v in aim_m], "direction": [float(v) for v in direction], "safe_z_m": float(safe_z_m)})

    def time_cap_s(self, from_m: Any, aim_m: Any, safe_z_m: float) -> float:
        """Longer than the touch can take: carried up, over and down, in and beyond, back out."""
        a, b = np.asarray(from_m, dtype=float), np.asarray(aim_m, dtype=float)
        carry = 2 * (max(safe_z_m, a[2], b[2]) - min(a[2], b[2])) + float(np.linalg.norm(a[:2] - b[:2])) + self.clearance_m
        return (
            2.0 * (carry / self.carry_m_per_s + (self.clearance_m + self.beyond_m) / self.approach_m_per_s + (self.clearance_m + self.beyond_m) / self.carry_m_per_s)
            + self.settle_s
            + self.dwell_s
            + 2.0
        )


@dataclass
class Capture:
    """The host's contact rule over one touch: fed each period's state, it keeps the first
    point at which the rule held for its `hold_s`."""

    rule: ContactRule
    arm: Any
    #: The approach direction as the host has it (the plan's inward normal at the site).
    direction: Any = (0.0, 0.0, -1.0)
    held_s: float = 0.0
    point_m: Points | None = None
    force_n: float = 0.0
    speed_m_per_s: float = 0.0
    #: The largest force along the approach seen while the tip moved faster than the rule's speed.
    moving_force_max_n: float = 0.0
    #: (time, force) over the last `rise_s`.
    recent: deque[tuple[float, float]] = field(default_factory=deque)
    t_s: float = 0.0

    def feed(self, q: Any, dq: Any, force_n: Any, period_s: float) -> None:
        if self.point_m is not None:
            return
        self.t_s += period_s
        f = float(np.dot(force_n, self.direction))
        speed = abs(float(np.dot(self.arm.jacobian(q) @ np.asarray(dq), self.direction)))
        self.recent.append((self.t_s, f))
        while self.recent[0][0] < self.t_s - self.rule.rise_s:
            self.recent.popleft()
        if speed >= self.rule.speed_m_per_s:
            self.moving_force_max_n = max(self.moving_force_max_n, f)
        rose = f - min(v for _, v in self.recent) >= self.rule.rise_n
        if f >= self.rule.force_n and speed < self.rule.speed_m_per_s and (rose or self.held_s > 0):
            self.held_s += period_s
            if self.held_s >= self.rule.hold_s - 1e-9:
                self.point_m = np.asarray(self.arm.forward(q), dtype=float)
                self.force_n, self.speed_m_per_s = f, speed
        else:
            self.held_s = 0.0


class Free:
    """No constraint: zone I everywhere. The law while the bone is probed, before the fit has
    placed the plan (the cutter is off meanwhile)."""

    zone2_width_m = 1.0

    def query(self, x: float, y: float, z: float) -> Query:
        p = (float(x), float(y), float(z))
        return Query(1, -1.0, 1.0, (0.0, 0.0, 1.0), p, p)

    def penetration_many(self, xyz: np.ndarray) -> np.ndarray:
        return np.full(len(xyz), -1.0)

    def zones_many(self, xyz: np.ndarray) -> np.ndarray:
        return np.ones(len(xyz), dtype=int)

    def outline(self, z: float) -> list[tuple[str, np.ndarray]]:
        return []

    def monitor_region(self) -> dict[str, Any]:
        return region((0.0, 0.0), 1.0, -1.0, 1.0)


@dataclass(frozen=True)
class Touched:
    """What the arm's touches gave: each aim's captured centre (NaN where the rule never
    fired), and the figures for the summary."""

    centres_m: Points
    met: np.ndarray
    seconds: float
    figures: dict[str, Any]
    #: The ticks' states while probing (STATE_COLUMNS rows), apart from the cut's telemetry.
    states: np.ndarray


def touch_by_arm(
    world: Any, interp: Any, ts1: float, aims_m: Points, directions: Points, host_directions: Points, safe_z_m: float, hand: ProbingHand | None = None, rule: ContactRule | None = None
) -> Touched:
    """Each aim touched in turn by the rig's probing hand, in the run's own host periods (the
    interpreter's cycle with no constraint and the cutter off); the host captures by `rule`,
    along `host_directions` (the plan's, which may differ from the hand's true `directions`).
    Returns the captured centres (base frame) and whether each touch captured one."""
    hand, rule = hand or ProbingHand(), rule or ContactRule()
    saved = interp.constraint, interp.config
    interp.constraint, interp.config = Free(), replace(interp.config, cutter=False)
    t0, chunks = world.state.time_s, []
    home = np.asarray(interp.arm.forward(world.state.q), dtype=float)
    out = np.full((len(aims_m), 3), np.nan)
    met = np.zeros(len(aims_m), dtype=bool)
    caps = []

    def one(h: ProbingHand, aim: Any, u: Any, cap: Capture) -> None:
        """One touch, to its end (or its time cap), each period's state fed to `cap`."""
        world.sim.set_probe(h.touch_json(aim, u, safe_z_m))
        cap_s = h.time_cap_s(interp.arm.forward(world.state.q), aim, safe_z_m)
        start, n = world.state.time_s, 0
        while True:
            world.cycle(interp)
            s = world.state
            cap.feed(s.q, s.dq, s.force_n, ts1)
            done = world.sim.probe_state()
            if (done is not None and done[0]) or s.time_s - start > cap_s:
                return
            n += 1
            if n % 2000 == 0:  # the ticks' states, kept apart from the cut's telemetry
                chunks.append(world.sim.drain())

    try:
        for i, (aim, u, hu) in enumerate(zip(aims_m, directions, host_directions, strict=True)):
            cap = Capture(rule, interp.arm, np.asarray(hu, dtype=float))
            one(hand, aim, u, cap)
            if cap.point_m is not None:
                out[i], met[i] = cap.point_m, True
            caps.append(cap)
        # Then back to where the cutter was, for the cut: a touch whose start point is there,
        # coming in 1 mm upward through the air, and back down.
        up = np.array([0.0, 0.0, 1.0])
        one(replace(hand, clearance_m=1e-3, beyond_m=1e-3), home + 1e-3 * up, up, Capture(rule, interp.arm, up))
    finally:
        interp.constraint, interp.config = saved
        chunks.append(world.sim.drain())
    got = [c for c in caps if c.point_m is not None]
    figures = {
        "touches": "arm",
        "touch_s": round(world.state.time_s - t0, 3),
        "capture_rule": rule.to_json(),
        "captured": len(got),
        "capture_force_n": [round(min(c.force_n for c in got), 3), round(max(c.force_n for c in got), 3)] if got else None,
        "moving_force_max_n": round(max(c.moving_force_max_n for c in caps), 3) if caps else None,
        "probe": {"approach_mm_per_s": hand.approach_m_per_s * 1e3, "push_n": hand.push_n, "dwell_s": hand.dwell_s, "clearance_mm": hand.clearance_m * 1e3},
    }
    return Touched(out, met, world.state.time_s - t0, figures, np.vstack(chunks))
