"""The interpreter: the host's cycle (docs/architecture.md §7), from the newest state to one command.

Every Ts1: forward kinematics and Jacobian (6.1, 6.4) of the measured position; where the
cutter is relative to the constraint (5.1, 5.7–5.9); the desired position (5.2.1) and its
inverse kinematics (6.2); the strategy's gains; the command. It reads no clock: time comes
in with the state, so the real-time host and the lockstep simulation run the same code.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from knee_ctl.arm.kinematics import Arm, UnreachableError
from knee_ctl.config import target_limits
from knee_ctl.config.resolved import WallSettings
from knee_ctl.constraint import Constraint, Query
from knee_ctl.constraint.base import Vec3
from knee_ctl.strategies import Situation, Strategy
from knee_ctl.wire.messages import CMD, SAFE_CAUSES, Command, HandpieceView, StateView

#: Safe-state causes the host clears by itself once the handpiece is safe to move again: its
#: own liveness (start-up, the watchdog) and a released dead-man, pressed again.
AUTO_REARM = ("startup", "watchdog", "deadman")
#: A fault of the device that carries the dead-man and the e-stop (the handpiece service gone
#: quiet, a device's heartbeat lost) does not clear itself: the host re-arms only once the
#: devices are alive again and the surgeon has released the dead-man and pressed it again
#: after the fault, a deliberate act (recovery by the operator, as IEC 80601-2-77 asks of a
#: surgical robot). Every other cause (e-stop, force, position, a host fault, the rig's
#: faults, the law's effort) stays latched for the rest of the run.
REARM_ON_A_NEW_PRESS = ("handpiece", "heartbeat")
HEARTBEAT = SAFE_CAUSES.index("heartbeat")


@dataclass(frozen=True)
class InterpreterConfig:
    #: Within this distance inside the boundary the desired position snaps onto it (5.2.1 i), m.
    delta_r_m: float
    watchdog_s: float
    #: Per-joint saturation of the law's effort (N·m, N·m, N).
    effort_limit: np.ndarray
    #: Power the cutter while armed.
    cutter: bool
    #: The wall at the inner rate ([wall]), or None.
    wall: WallSettings | None = None
    #: Ask the target to cancel part of the joints' friction in zone I ([friction_compensation]).
    friction: bool = False


@dataclass(frozen=True)
class CycleRecord:
    """What one cycle decided, for the host-cycle log."""

    zone: int
    distance_m: float
    rearm: bool


class Interpreter:
    def __init__(self, arm: Arm, constraint: Constraint, strategy: Strategy, config: InterpreterConfig):
        self.arm = arm
        self.constraint = constraint
        self.strategy = strategy
        self.config = config
        self.seq = 0
        self.last: CycleRecord | None = None
        #: Since the safe state began, the dead-man was seen released on a live handle.
        self._released_while_safe = False

    def _sample(self, x: float, y: float, z: float) -> tuple[float, Vec3]:
        """The boundary's distance and normal at a point (the bend's ends need no more): the
        constraint's own short form where it has one (looked up each time: a drawn constraint
        is swapped in between cycles), else its query's."""
        short = getattr(self.constraint, "boundary_sample", None)
        if short is not None:
            return short(x, y, z)  # type: ignore[no-any-return]
        q = self.constraint.query(x, y, z)
        return q.distance_m, q.normal

    def desired_position(self, q: np.ndarray, x: tuple[float, float, float], query: Query) -> np.ndarray:
        """5.2: θ_d for the cutter at x (joint position q). A constraint that prescribes its own
        desired position (a trajectory's nearest path point clamped to its ends, 5.2.2; a point
        constraint's point within its capture radius, 2.5) has it in query.desired_point;
        otherwise 5.2.1: the boundary point in zone III, snapped to the boundary within Δr."""
        if query.desired_point is not None:
            target = query.desired_point
        elif query.zone == 3:
            target = query.boundary_point
        elif query.distance_m <= self.config.delta_r_m:
            target = query.radial_point
        else:
            # Zones I–II: stay where the hand left the cutter (q as seen, with the wall too).
            return q.copy()
        try:
            return np.array(self.arm.inverse(target, elbow=q[1]))
        except UnreachableError:
            return q.copy()

    def update(self, state: StateView, host_time_s: float, handpiece: HandpieceView | None = None) -> Command:
        """One cycle. `handpiece` is the newest ``handpiece`` sample, or None for a
        run without peripherals (then the dead-man counts as held)."""
        q, dq = state.q, state.dq
        x = self.arm.forward(q)
        jac = self.arm.jacobian(q)
        query = self.constraint.query(*x)
        v = jac @ dq
        situation = Situation(q=q, dq=dq, x=x, v=v, jacobian=jac, force_n=state.force_n, query=self._on_the_wall(query, state))
        law = self.strategy.parameters(situation)
        # The normal of the cycle's own query, taken once for the slide and the desired velocity.
        n = _unit_normal(query) if self.config.wall is not None else None
        x_ahead, query_ahead, step = self._ahead(x, v, query, n)
        if self.config.wall is not None and query.zone >= 2:
            law.dq_d = self._along_the_wall(jac, law.dq_d, query, n)
        q_d = self.desired_position(q, x_ahead, query_ahead)

        flags = CMD["SERVO_ENABLE"]
        fault = 0
        if law.integral_enable:
            flags |= CMD["INTEGRAL_ENABLE"]
        if handpiece is None:
            flags |= CMD["DEADMAN"] | (CMD["CUTTER"] if self.config.cutter else 0)
            safe_to_move = True
        else:
            # 2.4 layer 2: the target acts on these bits in the tick that receives them.
            if handpiece.deadman_pressed and handpiece.handle_alive:
                flags |= CMD["DEADMAN"]
            if handpiece.estop_pressed:
                flags |= CMD["ESTOP"]
            if not (handpiece.handle_alive and handpiece.estop_alive):
                flags |= CMD["FAULT"]
                fault = HEARTBEAT
            if self.config.cutter and handpiece.safe_to_cut:
                flags |= CMD["CUTTER"]
            safe_to_move = handpiece.safe_to_move
        if not state.safe:
            self._released_while_safe = False
        elif handpiece is not None and handpiece.handle_alive and not handpiece.deadman_pressed:
            self._released_while_safe = True
        cause = state.safe_cause
        rearm = state.safe and safe_to_move and (cause in AUTO_REARM or (cause in REARM_ON_A_NEW_PRESS and self._released_while_safe))
        if rearm:
            flags |= CMD["REARM"]
            q_d = q.copy()  # resume without a jump
        wall = self._wall(x_ahead, query_ahead, step)
        if wall:
            flags |= CMD["WALL"]
        if self.config.friction and (query.zone == 1 or wall):
            # Without the wall, the free zone only: near the boundary friction helps hold it.
            # With it the target holds the boundary, and the joints' friction would only slow
            # the slide along the wall (docs/wall.md, "Friction on the wall").
            flags |= CMD["FRICTION"]
        self.seq += 1
        self.last = CycleRecord(query.zone, query.distance_m, rearm)
        return Command(
            **wall,
            seq=self.seq,
            state_tick=state.tick,
            host_time_s=host_time_s,
            flags=flags,
            q_d=q_d,
            dq_d=law.dq_d,
            kp=law.kp,
            kd=law.kd,
            ki=law.ki,
            integral_limit=law.integral_limit,
            tau_ff=law.tau_ff,
            effort_limit=self.config.effort_limit,
            watchdog_s=self.config.watchdog_s,
            fault_code=fault,
        )

    def _on_the_wall(self, query: Query, state: StateView) -> Query:
        """The query as the strategy's law sees it. With the wall, where it holds the cutter
        within 5.2.1's Δr inside the boundary (it pushed in the state seen, and θ_d already
        snaps onto the boundary there), zone II counts as the boundary: the wall holds the
        cutter on its plane, not past it, and the law must apply its boundary design (the
        Cartesian strategy's soft tangent, modified damping's split of the hand force) where the
        cutter slides. Without this a wall-held cutter flickers between zone II's isotropic
        gains and zone III's, and slides slower than without the wall. Off the wall, zone II's
        direction rule (Fig. 5.7) stands, so the way back in stays easy; without the wall the
        thesis's zones stand as printed. The distance stays the geometric one (≥ 0)."""
        if self.config.wall is None or query.zone != 2 or query.distance_m > self.config.delta_r_m or not state.wall_force_n < 0.0:
            return query
        return replace(query, zone=3, depth=1.0, boundary_point=query.radial_point)

    @staticmethod
    def _along_the_wall(jac: np.ndarray, dq_d: np.ndarray, query: Query, n: Vec3 | None = None) -> np.ndarray:
        """With the wall, past the zone I/II surface: the desired velocity without its outward
        part along the boundary's normal. The wall holds the boundary; a law that still asks
        to move out into it (modified damping's eq. 5.35 in zone II) only loads the joints
        against the wall, and their efforts saturate with the tangential motion lost. `n`: the
        query's unit normal, where the caller has it already."""
        if n is None:
            n = _unit_normal(query)
        # det J of eq. 6.4's block form (the z row and column are the identity's): the planar
        # 2×2 block's, without the LU factorisation a general 3×3 determinant takes.
        if n is None or abs(float(jac[0, 0] * jac[1, 1] - jac[0, 1] * jac[1, 0])) < 1e-6:
            return dq_d
        v = jac @ dq_d
        outward = _dot(v.tolist(), n)
        return dq_d if outward <= 0.0 else np.linalg.solve(jac, v - outward * np.array(n))

    def _ahead(self, x: Vec3, v: np.ndarray, query: Query, n: Vec3 | None = None) -> tuple[Vec3, Query, np.ndarray]:
        """With the wall: where the cutter will be half a host period on sliding along the
        boundary (x + v_t Ts1/2, v_t the velocity's tangential part), and its query. The command
        holds for the whole period while the cutter slides on, so the wall's model (its point
        and the bend measured either side of it) and, where θ_d lies on the boundary, θ_d are
        taken there: a set-point taken where the cycle saw the cutter drags a sliding cutter
        back by K_p times the distance slid since (at 20 mm/s and Ts1 = 5 ms,
        0.05 mm against zone III's stiffness: about 2 N of a 10 N push). The normal part is
        left out: it would lead the set-point out into the wall. Also the step v_t Ts1/2, the
        slide from the period's start to its middle. Without the wall, the thesis's strategies
        run as printed: (x, query) as seen, and no step. `n`: the query's unit normal, where
        the caller has it already. In plain floats: numpy's per-call cost on 3-vectors is most
        of the cycle's, and the sums below are the same, term for term, as its dot products."""
        w = self.config.wall
        if w is None or w.lead_s <= 0.0:
            return x, query, np.zeros(3)
        if n is None:
            n = _unit_normal(query)
        v0, v1, v2 = v.tolist()
        if n is not None:
            vn = v0 * n[0] + v1 * n[1] + v2 * n[2]
            v0, v1, v2 = v0 - vn * n[0], v1 - vn * n[1], v2 - vn * n[2]
        lead = w.lead_s
        s0, s1, s2 = v0 * lead, v1 * lead, v2 * lead
        ahead = (float(x[0]) + s0, float(x[1]) + s1, float(x[2]) + s2)
        return ahead, self.constraint.query(*ahead), np.array((s0, s1, s2))

    def _wall(self, x: Vec3, query: Query, step: np.ndarray) -> dict[str, Any]:
        """The local boundary model for the target's wall: the boundary point nearest the
        cutter, p = x + d·n (d the distance inside the boundary, < 0 past it), its outward
        normal n, and how the boundary bends along the slide: the tangent t and curvature κ of
        the circle through p (normal n there) nearest the boundary points at the period's two
        ends, those nearest p ∓ step (:func:`_bend`). The target renders that circle until the
        next cycle, so on a boundary of constant curvature the model stays on it however far
        the cutter slides in the period (elsewhere its error is the change of curvature over
        the slide); a plane's error grew with the square of the slide (on the 20 mm circle,
        0.12 mm at 220 mm/s over Ts1 = 20 ms). `x` is where the cutter will be half a host period on
        (:meth:`_ahead`) and `step` the slide to there. No slide, or one too short to measure
        a bend over, gives the tangent plane."""
        w = self.config.wall
        if w is None:
            return {}
        n = _unit_normal(query)
        if n is None:
            return {}  # no normal here (the centre of a circle): no wall this cycle
        point = _along(x, query.distance_m, n)
        ends = []
        s = step.tolist()
        if math.sqrt(_dot(s, s)) * 2.0 >= BEND_CHORD_M_MIN:
            for end in (_along(point, -1.0, s), _along(point, 1.0, s)):
                distance, normal = self._sample(*end)
                n_e = _unit(normal)
                if n_e is not None:
                    ends.append(_along(end, distance, n_e))
        tangent, curvature = _bend(point, n, ends) if len(ends) == 2 else ((0.0, 0.0, 0.0), 0.0)
        model = np.array((point, n, tangent))  # one array, its rows the three vectors
        return {
            "wall_point_m": model[0],
            "wall_normal": model[1],
            "wall_tangent": model[2],
            "wall_curvature_per_m": curvature,
            "wall_stiffness_n_per_m": w.stiffness_n_per_m,
            "wall_damping_n_s_per_m": w.damping_n_s_per_m,
        }

    def stop_command(self, state: StateView, host_time_s: float) -> Command:
        """The end of the run: the target goes safe and stops."""
        self.seq += 1
        z = np.zeros((3, 3))
        return Command(
            seq=self.seq,
            state_tick=state.tick,
            host_time_s=host_time_s,
            flags=CMD["STOP"],
            q_d=state.q.copy(),
            kp=z,
            kd=z,
            watchdog_s=self.config.watchdog_s,
        )


#: The shortest chord over which the host measures the boundary's bend, m: over a shorter one
#: the boundary points' own error (the look-up table's, the projection's) is most of the sagitta,
#: and a plane is within (chord/2)²/2R of the boundary anyway (0.06 µm on the 20 mm circle).
BEND_CHORD_M_MIN = 1e-4


def _bend(point: Vec3, n: Vec3, ends: list[Vec3]) -> tuple[Vec3, float]:
    """The unit tangent t along the chord between the boundary points `ends` and the curvature
    κ (1/m, > 0 where the boundary bends toward the cutter's side) of the circle through
    `point` with normal `n` there that passes nearest them: with a = t·(e − p), w = n·(e − p),
    such a circle is κ (a² + w²) + 2w = 0, so κ = −2 Σ w (a² + w²) / Σ (a² + w²)² (least
    squares), clamped to ±LIMITS["wall_curvature_per_m_max"]. Ends it cannot measure a bend
    between (too close, or not finite) give the plane: no tangent and κ = 0."""
    (e0, e1), (n0, n1, n2) = ends, n
    c0, c1, c2 = e1[0] - e0[0], e1[1] - e0[1], e1[2] - e0[2]
    cn = c0 * n0 + c1 * n1 + c2 * n2
    a0, a1, a2 = c0 - cn * n0, c1 - cn * n1, c2 - cn * n2  # the chord along the boundary
    length = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    if not length >= BEND_CHORD_M_MIN:  # also a non-finite end (a bad table entry): the plane
        return (0.0, 0.0, 0.0), 0.0
    t0, t1, t2 = a0 / length, a1 / length, a2 / length
    den = num = 0.0  # each sum from 0.0, as sum() runs (so a −0.0 comes out as it did)
    for e in ends:
        d0, d1, d2 = e[0] - point[0], e[1] - point[1], e[2] - point[2]
        a, w = t0 * d0 + t1 * d1 + t2 * d2, n0 * d0 + n1 * d1 + n2 * d2
        den += (a * a + w * w) ** 2
        num += w * (a * a + w * w)
    kappa = -2.0 * num / den
    if not math.isfinite(kappa):
        return (0.0, 0.0, 0.0), 0.0
    limit = target_limits.WALL_CURVATURE_PER_M_MAX
    return (t0, t1, t2), min(max(kappa, -limit), limit)


# 3-vectors as plain floats: on three numbers numpy's per-call cost is several times the
# arithmetic. Each sum runs left to right, as numpy's dot product of three does, so the
# results are the same to the bit (tests/test_host_cycle_identity.py).


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _along(p: Sequence[float], d: float, n: Sequence[float]) -> Vec3:
    """p + d·n."""
    return (p[0] + d * n[0], p[1] + d * n[1], p[2] + d * n[2])


def _unit_normal(query: Query) -> Vec3 | None:
    """The query's outward normal as a unit vector, or None where it has none (the centre of a
    circle, a non-finite table entry)."""
    return _unit(query.normal)


def _unit(normal: Sequence[float]) -> Vec3 | None:
    nx, ny, nz = normal
    nx, ny, nz = float(nx), float(ny), float(nz)
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    return (nx / norm, ny / norm, nz / norm) if math.isfinite(norm) and norm > 0.0 else None
