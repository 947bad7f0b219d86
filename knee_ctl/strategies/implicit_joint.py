"""Implicit force control with independent joint gains (5.3.1.1, eq. 5.23; Figs. 4.3, 5.7).

No force sensor: the robot is a spring–damper whose gains depend on where the cutter is and
which way it moves. Per joint, diagonal gains:

- zone I: the free gains (little or no stiffness, light damping), so the hand moves freely;
- zone II: rising linearly with the depth d/D through the zone, from the free gains to the
  boundary gains; moving inward they rise only `inward_factor` as much, so the way back in is
  easier than the way out (Fig. 5.7);
- zone III: the boundary gains, pulling the cutter back to the desired position that the
  interpreter put on the boundary; optional integral action beyond a set distance, clamped
  (5.3.1.2 note).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from knee_ctl.config.resolved import StrategyConfig
from knee_ctl.strategies.base import LawParameters, Situation


@dataclass(frozen=True)
class ImplicitJointGains:
    """Gains per joint (N·m/rad and N·m·s/rad for joints 1–2; N/m and N·s/m for Z)."""

    kp_free: np.ndarray
    kd_free: np.ndarray
    kp_boundary: np.ndarray
    kd_boundary: np.ndarray
    inward_factor: float
    ki: np.ndarray
    integral_limit: np.ndarray
    integral_distance_m: float
    #: "target": the law's integrator every Ts2 (INTEGRAL_ENABLE); "host": summed here every
    #: `host_period_s` from the state the interpreter saw, and sent as feed-forward.
    integral_at: str
    host_period_s: float


class ImplicitJoint:
    name = "implicit-joint"

    @classmethod
    def from_config(cls, s: StrategyConfig) -> ImplicitJoint:
        """From the resolved scenario's [strategy] (SI units)."""

        def arr(k: str) -> np.ndarray:
            return np.array(getattr(s, k), dtype=float)

        return cls(
            ImplicitJointGains(
                kp_free=arr("kp_free"),
                kd_free=arr("kd_free"),
                kp_boundary=arr("kp_boundary"),
                kd_boundary=arr("kd_boundary"),
                inward_factor=s.inward_factor,
                ki=arr("ki"),
                integral_limit=arr("integral_limit"),
                integral_distance_m=s.integral_distance_m,
                integral_at=s.integral_at,
                host_period_s=s.ts1_s,
            )
        )

    def __init__(self, gains: ImplicitJointGains):
        self.g = gains
        self._ki = np.diag(gains.ki)
        self._integral = bool(np.any(gains.ki > 0))
        self._host_sum = np.zeros(3)  # ∫ e dt of the host-rate integral, rad·s (m·s for Z)

    def profile(self, zone: int, depth: float, outward: bool) -> tuple[np.ndarray, np.ndarray]:
        """Fig. 5.7: the diagonal gains at a depth through zone II and a direction."""
        g = self.g
        if zone == 1:
            return g.kp_free, g.kd_free
        if zone == 3:
            return g.kp_boundary, g.kd_boundary
        s = self.blend(depth, outward)
        return g.kp_free + s * (g.kp_boundary - g.kp_free), g.kd_free + s * (g.kd_boundary - g.kd_free)

    def blend(self, depth: float, outward: bool) -> float:
        """How far zone II's gains have risen from zone I's toward the boundary's (0–1): with
        the depth, and only `inward_factor` as much moving back in (Fig. 5.7)."""
        return min(max(depth, 0.0), 1.0) * (1.0 if outward else self.g.inward_factor)

    def parameters(self, s: Situation) -> LawParameters:
        q = s.query
        kp, kd = self.profile(q.zone, q.depth, s.outward_speed > 0.0)
        integral = self._integral and q.zone == 3 and -q.distance_m > self.g.integral_distance_m
        if self.g.integral_at == "host":
            return LawParameters(kp=np.diag(kp), kd=np.diag(kd), tau_ff=self.host_integral(s, integral))
        return LawParameters(
            kp=np.diag(kp),
            kd=np.diag(kd),
            ki=self._ki,
            integral_limit=self.g.integral_limit,
            integral_enable=integral,
        )

    def host_integral(self, s: Situation, on: bool) -> np.ndarray:
        """The integral of 5.3.1.2's note summed at the host's rate (Fig. 6.9: "if the updating
        rate of the control gains is slow, adding of integral gain … will not improve the
        performance"): e = θ_d − θ from the state this cycle saw (θ_d the boundary point, the
        joint error by J⁻¹ of the Cartesian one), Σ e·Ts1, K_i times it clamped as the target's
        integrator (the sum holds while the output is at its clamp), reset when off. Held for
        the whole host period as feed-forward torque."""
        if not on:
            self._host_sum = np.zeros(3)
            return np.zeros(3)
        e_x = np.array(s.query.boundary_point) - np.array(s.x)
        try:
            e = np.linalg.solve(s.jacobian, e_x)
        except np.linalg.LinAlgError:
            return self._ki @ self._host_sum
        limit = np.asarray(self.g.integral_limit, dtype=float)
        candidate = self._host_sum + e * self.g.host_period_s
        u = self._ki @ candidate
        if np.all(np.abs(u) <= limit):
            self._host_sum = candidate
        else:
            u = self._ki @ self._host_sum
        out: np.ndarray = np.clip(u, -limit, limit)
        return out
