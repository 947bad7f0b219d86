"""Nonlinear decoupling feed-forward (eq. 5.32; Figs. 6.14, 6.17), around any strategy.

    τ = K_p(θ_d − θ) + K_d(θ̇_d − θ̇) + M*(θ) θ̈_d + h*(θ, θ̇) + f*(θ, θ̇) + c*(θ)      (5.32)

The inner law already has the first two terms; the host computes the rest every Ts1 from its
model of the arm (knee_ctl.arm.dynamics) and sends it as τ_ff, held by the target for the cycle.
With a perfect model the error obeys M ë + K_d ė + K_p e = Jᵀ F_s (5.33): the joints no longer
drag each other (h), and friction no longer resists the hand (f). θ̈_d is the change of the
wrapped strategy's θ̇_d over one cycle, clamped, so a step in θ̇_d (a zone change) does not
become a torque spike. Optionally the mean cutting resistance (6.14, 6.18: B·RAND·Ẋ, mean B/2)
is compensated too: τ_c* = b Jᵀ J θ̇.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from knee_ctl.arm.dynamics import ArmDynamics
from knee_ctl.strategies.base import LawParameters, Situation, Strategy

#: θ̈_d is clamped to this (rad/s², rad/s², m/s²), so a step in θ̇_d is not a torque spike.
DDQ_D_LIMIT = np.array([50.0, 50.0, 5.0])


class Decoupled:
    """`inner`'s law plus the decoupling feed-forward of eq. 5.32."""

    def __init__(
        self,
        inner: Strategy,
        model: ArmDynamics,
        ts1_s: float,
        effort_limit: Sequence[float] | np.ndarray,
        *,
        friction_fraction: float = 1.0,
        cutting_b_n_s_per_m: float = 0.0,
        ddq_d_filter_s: float = 0.02,
    ):
        self.inner, self.model, self.ts1_s = inner, model, ts1_s
        self.name = inner.name
        self.friction_fraction = friction_fraction
        self.cutting_b = cutting_b_n_s_per_m
        self.ddq_d_limit = DDQ_D_LIMIT
        #: τ_ff is kept within half the effort limit, so the feedback keeps authority.
        self.tau_ff_max = 0.5 * np.asarray(effort_limit, dtype=float)
        #: Time constant of the low-pass on θ̇_d before it is differenced, s.
        self.ddq_d_filter_s = ddq_d_filter_s
        self._dq_d_prev: np.ndarray | None = None

    def feedforward(self, s: Situation, dq_d: np.ndarray) -> np.ndarray:
        m = self.model
        # θ̈_d from a low-passed θ̇_d: modified damping's θ̇_d follows the measured force, and a
        # one-cycle difference of its noise would be mostly noise torque through M*.
        prev = self._dq_d_prev if self._dq_d_prev is not None else dq_d
        a = self.ts1_s / (self.ts1_s + self.ddq_d_filter_s)
        smooth = prev + a * (dq_d - prev)
        ddq_d = np.clip((smooth - prev) / self.ts1_s, -self.ddq_d_limit, self.ddq_d_limit)
        self._dq_d_prev = smooth
        tau = m.mass_matrix(s.q) @ ddq_d + m.coriolis(s.q, s.dq)  # M* θ̈_d + h* (c* = 0: a horizontal arm, Z counterbalanced)
        tau = tau + self.friction_fraction * m.friction(s.dq)  # f*
        if self.cutting_b > 0.0:
            j = s.jacobian
            tau = tau + self.cutting_b * (j.T @ (j @ s.dq))  # 6.14's τ_c
        clipped: np.ndarray = np.clip(tau, -self.tau_ff_max, self.tau_ff_max)
        return clipped

    def parameters(self, s: Situation) -> LawParameters:
        law = self.inner.parameters(s)
        dq_d = np.asarray(law.dq_d, dtype=float)
        law.tau_ff = np.asarray(law.tau_ff, dtype=float) + self.feedforward(s, dq_d)
        return law
