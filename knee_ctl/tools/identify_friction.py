"""``knee-ctl identify --friction``: each joint's break-away (stiction) and sliding (Coulomb)
friction and its viscous damping, measured on the scenario's rig in lockstep, for the target's
friction compensation ([friction_compensation], docs/wall.md "The free zone").

Two experiments per joint, the other joints held where they are by a PD loop, through the same
target and rig as every run (the effort is what the DAC applied, as a real rig's log gives it):

- **Break-away.** The joint's own gains are zero and its feed-forward effort ramps from zero,
  once each way; the break-away level is the effort when the encoder has moved a few counts.
- **Sliding.** The joint tracks θ_d = θ_0 ± v t with a stiff PD loop at two speeds. At constant
  speed the mean effort is τ(±v) = g ± (c + B v), g a constant load; half the difference of the
  two directions, c + B v at two speeds, gives c and B.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from msgspec.structs import replace

from knee_ctl.arm.rig_model import RigModel
from knee_ctl.config import resolved as r
from knee_ctl.config.scenario import Resolved, with_bare_hand
from knee_ctl.processes.lockstep import LockstepWorld
from knee_ctl.wire.messages import CMD, COL, Command, HandpieceView, StateView

#: The PD loop that holds the other joints, and tracks the tested one while it slides
#: (the default scenario's zone III gains: N·m/rad, N·m·s/rad; N/m, N·s/m for Z).
HOLD_KP = (1350.0, 1350.0, 40000.0)
HOLD_KD = (13.5, 10.8, 500.0)
#: The break-away ramp of the feed-forward effort, per s (N·m/s; N/s for Z).
RAMP_PER_S = (0.2, 0.2, 2.0)
#: The ramp gives up beyond this effort (N·m; N): the joint is held by something else.
RAMP_MAX = (3.0, 3.0, 30.0)
#: A joint has broken away once its encoder has moved this many counts.
MOVED_COUNTS = 5
#: The two sliding speeds (rad/s; m/s for Z), each held for SLIDE_S, the first half discarded.
SPEEDS = ((0.05, 0.15), (0.05, 0.15), (0.005, 0.015))
SLIDE_S = 0.3
#: The joint settles this long between experiments, s.
SETTLE_S = 0.2


@dataclass(frozen=True)
class JointFriction:
    #: The break-away level, N·m (N for Z): the mean of the two directions.
    stiction_effort: float
    #: The sliding friction c, N·m (N).
    coulomb_effort: float
    #: The viscous damping B, N·m·s/rad (N·s/m).
    viscous: float


@dataclass(frozen=True)
class FrictionIdentified:
    joints: tuple[JointFriction, JointFriction, JointFriction]
    #: The rig file's values, for the comparison (the same three per joint).
    truth: tuple[JointFriction, JointFriction, JointFriction]

    def table(self, share: float = 0.85) -> str:
        """The [friction_compensation] table for a scenario file."""
        c = ", ".join(f"{j.coulomb_effort:.4g}" for j in self.joints)
        s = ", ".join(f"{j.stiction_effort:.4g}" for j in self.joints)
        return f"[friction_compensation]\nenabled = true\nshare = {share:g}\ncoulomb_effort = [{c}]   # N·m, N·m, N\nstiction_effort = [{s}]  # N·m, N·m, N\n"


class IdentifyFrictionError(ValueError):
    """An experiment that cannot give its figure (a joint that never broke away, or never slid)."""


class _Experiment:
    """What the host cycle runs while identifying: each cycle, the current phase's command.
    A phase maps the newest state to (θ_d, θ̇_d, K_p diagonal, K_d diagonal, τ_ff)."""

    Phase = Callable[[StateView], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]

    def __init__(self, resolved: Resolved):
        self.seq = 0
        self.effort_limit = np.array(resolved.interpreter.effort_limit)
        self.watchdog_s = resolved.interpreter.watchdog_s
        self.phase: _Experiment.Phase | None = None

    def update(self, state: StateView, host_time_s: float, handpiece: HandpieceView | None = None) -> Command:
        assert self.phase is not None
        q_d, dq_d, kp, kd, tau_ff = self.phase(state)
        flags = CMD["SERVO_ENABLE"] | CMD["DEADMAN"]
        if state.safe:
            flags |= CMD["REARM"]
            q_d = state.q.copy()  # arm where the joints are
        self.seq += 1
        return Command(
            seq=self.seq,
            state_tick=state.tick,
            host_time_s=host_time_s,
            flags=flags,
            q_d=q_d,
            dq_d=dq_d,
            kp=np.diag(kp),
            kd=np.diag(kd),
            tau_ff=tau_ff,
            effort_limit=self.effort_limit,
            watchdog_s=self.watchdog_s,
        )


def _rig_truth(rig: RigModel) -> tuple[JointFriction, JointFriction, JointFriction]:
    a, z = rig.arm, rig.z_axis
    arm = tuple(JointFriction(a.stiction_nm[j], a.coulomb_nm[j], a.viscous_nm_s_per_rad[j]) for j in range(2))
    return (arm[0], arm[1], JointFriction(z.stiction_n, z.coulomb_n, z.viscous_n_s_per_m))


def identify_friction(resolved: Resolved, progress: Callable[[str], None] | None = None) -> FrictionIdentified:
    """Runs both experiments on every joint of `resolved`'s rig, without a hand or a handpiece."""
    say = progress or (lambda _: None)
    bare = with_bare_hand(resolved, r.NoHandConfig())
    res = replace(bare, target=replace(bare.target, friction=None))
    world = LockstepWorld(res)
    exp = _Experiment(res)
    ts1 = res.rates.ts1_s
    zero = np.zeros(3)
    hold_kp, hold_kd = np.array(HOLD_KP), np.array(HOLD_KD)

    def cycles(duration_s: float) -> int:
        return max(1, round(duration_s / ts1))

    def hold(at: np.ndarray, duration_s: float) -> None:
        exp.phase = lambda s: (at, zero, hold_kp, hold_kd, zero)
        for _ in range(cycles(duration_s)):
            world.cycle(exp)

    def break_away(j: int, sign: float, at: np.ndarray) -> float:
        """The effort on the first tick the encoder has moved MOVED_COUNTS from rest."""
        kp, kd = hold_kp.copy(), hold_kd.copy()
        kp[j] = kd[j] = 0.0
        t0 = world.state.time_s
        ramp = np.zeros(3)

        def phase(s: StateView):
            ramp[j] = sign * RAMP_PER_S[j] * (s.time_s - t0)
            return at, zero, kp, kd, ramp.copy()

        exp.phase = phase
        world.sim.drain()
        rest = None
        while abs(ramp[j]) <= RAMP_MAX[j]:
            world.cycle(exp)
            ticks = world.sim.drain()
            counts = ticks[:, COL[f"counts{j}"]]
            rest = counts[0] if rest is None else rest
            moved = np.nonzero(np.abs(counts - rest) >= MOVED_COUNTS)[0]
            if len(moved):
                return abs(float(ticks[moved[0], COL[f"effort{j}"]]))
        raise IdentifyFrictionError(f"joint {j} did not break away up to {RAMP_MAX[j]:g} (its brake, or a joint limit?)")

    def slide(j: int, v: float, at: np.ndarray) -> tuple[float, float]:
        """The mean effort sliding at +v, then at −v back to where it started."""
        means = []
        for sign in (1.0, -1.0):
            t0 = world.state.time_s
            start = at[j] if sign > 0 else at[j] + v * SLIDE_S

            def phase(s: StateView, sign=sign, t0=t0, start=start):
                q_d, dq_d = at.copy(), np.zeros(3)
                q_d[j] = start + sign * v * (s.time_s - t0)
                dq_d[j] = sign * v
                return q_d, dq_d, hold_kp, hold_kd, zero

            exp.phase = phase
            world.sim.drain()
            for _ in range(cycles(SLIDE_S)):
                world.cycle(exp)
            ticks = world.sim.drain()
            steady = ticks[len(ticks) // 2 :]  # every tick of the second half: the DAC's effort jitters tick to tick
            speed = float(np.mean(steady[:, COL[f"dq{j}"]]))
            if abs(speed - sign * v) > 0.2 * v:
                raise IdentifyFrictionError(f"joint {j} did not follow θ_d at {sign * v:g}: its mean speed was {speed:.3g}")
            means.append(float(np.mean(steady[:, COL[f"effort{j}"]])))
        return means[0], means[1]

    try:
        hold(world.state.q.copy(), SETTLE_S)  # armed, at rest
        out = []
        for j in range(3):
            at = world.state.q.copy()
            levels = []
            for sign in (1.0, -1.0):
                say(f"joint {j}: break-away, ramping its effort {'up' if sign > 0 else 'down'} at {RAMP_PER_S[j]:g}/s")
                levels.append(break_away(j, sign, at))
                hold(at, SETTLE_S)
            half = []
            for v in SPEEDS[j]:
                say(f"joint {j}: sliding at ±{v:g}")
                up, down = slide(j, v, at)
                half.append((up - down) / 2)
                hold(at, SETTLE_S)
            (v1, v2), (d1, d2) = SPEEDS[j], half
            b = (d2 - d1) / (v2 - v1)
            c = d1 - b * v1
            if c < 0:
                raise IdentifyFrictionError(f"joint {j}: the fit gives a negative sliding friction ({c:.3g}); the efforts do not follow c + B v")
            out.append(JointFriction(float(np.mean(levels)), float(c), float(b)))
    finally:
        world.close()
    return FrictionIdentified((out[0], out[1], out[2]), _rig_truth(res.rig))
