"""The wall strategy (beyond the thesis, docs/wall.md): the free zone's gains in every zone.

The boundary is held by the wall the target renders at the inner rate against the local model
the interpreter sends every cycle ([wall] is always on with this strategy), so the host's law
only has to let the hand move: no stiffness that waits for the host, along the boundary or
across it.
"""

from __future__ import annotations

import numpy as np

from knee_ctl.config.resolved import StrategyConfig
from knee_ctl.strategies.base import LawParameters, Situation


class FreeWithWall:
    name = "wall"

    def __init__(self, kp_free: np.ndarray, kd_free: np.ndarray):
        self.kp = np.diag(kp_free)
        self.kd = np.diag(kd_free)

    @classmethod
    def from_config(cls, s: StrategyConfig) -> FreeWithWall:
        return cls(np.array(s.kp_free, dtype=float), np.array(s.kd_free, dtype=float))

    def parameters(self, s: Situation) -> LawParameters:
        return LawParameters(kp=self.kp.copy(), kd=self.kd.copy())
