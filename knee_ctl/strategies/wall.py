"""The wall strategy (beyond the thesis, docs/wall.md): the free zone's gains in every zone, and
damping along the boundary's normal only.

The boundary is held by the wall the target renders at the inner rate against the local model
the interpreter sends every cycle ([wall] is always on with this strategy), so the host's law
only has to let the hand move: no stiffness that waits for the host, along the boundary or
across it. What it keeps of zone II (5.2) is the slowing: moving out, a damping b along the
normal n rises with the depth through zone II to its full value at the boundary, K_d += Jᵀ b n nᵀ J
(eq. 5.31's mapping), so the cutter meets the wall slowly while it slides along it freely.
"""

from __future__ import annotations

import numpy as np

from knee_ctl.config.resolved import WallStrategyConfig
from knee_ctl.strategies.base import LawParameters, Situation


class FreeWithWall:
    name = "wall"

    def __init__(self, kp_free: np.ndarray, kd_free: np.ndarray, normal_damping_n_s_per_m: float):
        self.kp = np.diag(kp_free)
        self.kd = np.diag(kd_free)
        self.normal_damping = normal_damping_n_s_per_m

    @classmethod
    def from_config(cls, s: WallStrategyConfig) -> FreeWithWall:
        return cls(np.array(s.kp_free, dtype=float), np.array(s.kd_free, dtype=float), s.normal_damping_n_s_per_m)

    def normal_damping_at(self, zone: int, depth: float, outward: bool) -> float:
        """b along the normal, N·s/m: none in zone I or moving in; rising through zone II."""
        if zone == 1 or not outward:
            return 0.0
        return self.normal_damping * (1.0 if zone == 3 else min(max(depth, 0.0), 1.0))

    def parameters(self, s: Situation) -> LawParameters:
        kd = self.kd.copy()
        b = self.normal_damping_at(s.query.zone, s.query.depth, s.outward_speed > 0.0)
        if b > 0.0:
            n = np.asarray(s.query.normal, dtype=float)
            jn = n @ s.jacobian  # nᵀ J: the normal speed per joint speed
            kd += b * np.outer(jn, jn)
        return LawParameters(kp=self.kp.copy(), kd=kd)
