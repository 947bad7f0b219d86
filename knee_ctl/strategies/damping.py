"""Modified damping control (4.1.2, 5.4, eqs. 5.34–5.42; Fig. 7.20).

The hand force, measured by the force sensor, becomes a velocity command: θ̇_d = J⁻¹ K_f F_s
(5.35), so the robot follows the hand instead of only yielding to it. The force passes a dead
zone (sensor noise) and a saturation (the largest command) first (Fig. 7.20). When the cutter is
in zone III and the hand pushes outward, the force is split along the boundary (5.36): the
tangential part still drives the robot (5.38), and the normal part is cancelled by
θ̇_d2 = −K_d⁻¹ Jᵀ F_n (5.41) — or, with `normal_feedforward = false`, left to the position
control, which the thesis suggests because θ̇_d2 can shake with sensor error. Gains K_p, K_d
follow the same zone profile as the implicit-joint strategy; K_f has a zone I and a zone
II–III value (6.2.2: 0.02 and 0.01 in the thesis's units).
"""

from __future__ import annotations

import numpy as np

from knee_ctl.config.resolved import DampingConfig
from knee_ctl.strategies.base import LawParameters, Situation
from knee_ctl.strategies.implicit_joint import ImplicitJoint


def dead_zone_saturation(f: np.ndarray, dead_n: float, saturation_n: float) -> np.ndarray:
    """Fig. 7.20 on the force's magnitude: 0 below `dead_n`, then |F| − dead_n, at most
    `saturation_n` − dead_n; the direction is kept."""
    mag = float(np.linalg.norm(f))
    if mag <= dead_n:
        return np.zeros_like(f)
    return f * (min(mag, saturation_n) - dead_n) / mag


class Damping:
    name = "damping"

    @classmethod
    def from_config(cls, s: DampingConfig) -> Damping:
        return cls(s)

    def __init__(self, s: DampingConfig):
        self.joint = ImplicitJoint.from_config(s)
        self.kf_free, self.kf_boundary = s.kf_free, s.kf_boundary
        self.dead_n, self.saturation_n = s.force_dead_zone_n, s.force_saturation_n
        self.normal_feedforward = s.normal_feedforward

    def parameters(self, s: Situation) -> LawParameters:
        law = self.joint.parameters(s)
        q = s.query
        kf = self.kf_free if q.zone == 1 else self.kf_boundary
        f = dead_zone_saturation(np.asarray(s.force_n, dtype=float), self.dead_n, self.saturation_n)
        j = s.jacobian
        if abs(np.linalg.det(j)) < 1e-6:
            return law  # near the singular arm: no velocity command
        n = np.array(q.normal)
        if q.zone == 3 and float(f @ n) > 0.0:
            # 5.36: split the hand force along the boundary; follow only its tangential part.
            f_n = (f @ n) * n
            f_t = f - f_n
            dq_d = np.linalg.solve(j, kf * f_t)  # 5.38
            if self.normal_feedforward:
                kd_diag = np.maximum(np.diag(law.kd), 1e-9)
                dq_d = dq_d - (j.T @ f_n) / kd_diag  # 5.41
        else:
            dq_d = np.linalg.solve(j, kf * f)  # 5.35
        law.dq_d = dq_d
        return law
