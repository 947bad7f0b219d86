"""Implicit force control with a Cartesian stiffness (5.3.1.2, eq. 5.31; 7.3.2).

The stiffness and damping are designed in the boundary's frame — normal and tangent — and
mapped into joint space, K_pθ = Jᵀ K_pc J and K_dθ = Jᵀ K_dc J, so the inner law needs full
3×3 gains and nothing else. Zone I: the free Cartesian gains; zone II: isotropic, rising with
the depth d/D, less moving back in; zone III: stiff along the normal, soft along the tangent,
so the hand slides along the boundary but not across it.

7.3.2's lessons are built in: the tangential damping is kept within `damping_ratio_min` of
the normal one (a large difference makes the stiffness along the boundary drop), and no joint
is left with both gains tiny (the "slippery" movement at B in Fig. 7.16): its K_d is raised to
its floor.
"""

from __future__ import annotations

import numpy as np

from knee_ctl.config.resolved import ImplicitCartesianConfig
from knee_ctl.strategies.base import LawParameters, Situation
from knee_ctl.strategies.implicit_joint import ImplicitJoint


class ImplicitCartesian:
    name = "implicit-cartesian"

    @classmethod
    def from_config(cls, s: ImplicitCartesianConfig) -> ImplicitCartesian:
        return cls(s)

    def __init__(self, s: ImplicitCartesianConfig):
        self.joint = ImplicitJoint.from_config(s)  # Z, the integral, and the zone II direction rule
        self.kpc_free, self.kdc_free = s.kpc_free, s.kdc_free
        self.kpc_boundary, self.kdc_boundary = np.array(s.kpc_boundary), np.array(s.kdc_boundary)
        self.kp_floor, self.kd_floor = np.array(s.kp_floor), np.array(s.kd_floor)
        self.damping_ratio_min = s.damping_ratio_min

    def cartesian_gains(self, zone: int, depth: float, outward: bool) -> tuple[float, float, float, float]:
        """(K_p normal, K_p tangent, K_d normal, K_d tangent), N/m and N·s/m."""
        if zone == 1:
            return self.kpc_free, self.kpc_free, self.kdc_free, self.kdc_free
        if zone == 2:
            f = self.joint.blend(depth, outward)
            kp = self.kpc_free + f * (self.kpc_boundary[0] - self.kpc_free)
            kd = self.kdc_free + f * (self.kdc_boundary[0] - self.kdc_free)
            return kp, kp, kd, kd
        kdn, kdt = self.kdc_boundary
        return self.kpc_boundary[0], self.kpc_boundary[1], kdn, max(kdt, self.damping_ratio_min * kdn)

    def parameters(self, s: Situation) -> LawParameters:
        q = s.query
        outward = s.outward_speed > 0.0
        kpn, kpt, kdn, kdt = self.cartesian_gains(q.zone, q.depth, outward)
        n = np.array(q.normal[:2])
        norm = np.linalg.norm(n)
        n = n / norm if norm > 1e-9 else np.array([1.0, 0.0])
        t = np.array([-n[1], n[0]])
        frame = np.column_stack((n, t))
        j = s.jacobian[:2, :2]
        kp_xy = j.T @ (frame @ np.diag([kpn, kpt]) @ frame.T) @ j  # eq. 5.31
        kd_xy = j.T @ (frame @ np.diag([kdn, kdt]) @ frame.T) @ j
        base = self.joint.parameters(s)
        kp, kd = base.kp.copy(), base.kd.copy()
        kp[:2, :2], kd[:2, :2] = kp_xy, kd_xy
        for i in range(2):
            if kp[i, i] < self.kp_floor[i] and kd[i, i] < self.kd_floor[i]:
                kd[i, i] = self.kd_floor[i]
        base.kp, base.kd = kp, kd
        return base
