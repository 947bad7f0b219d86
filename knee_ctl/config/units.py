"""The scenario file's own units and shapes into SI: the thesis's controller units and
grams-weight, millimetre vectors and ranges, and the bound checks between fields."""

from __future__ import annotations

from typing import Any

import numpy as np

from knee_ctl.config import resolved as r
from knee_ctl.config.errors import ScenarioError

#: Controller units per DAC volt: the thesis's DAC input ±100 spans ±10 V.
UNITS_PER_VOLT = 10.0


#: Grams-weight in newtons: the thesis's force unit (6.2.2, Fig. 7.20).
GW_N = 9.80665e-3


def vec3(a: Any) -> r.Vec3:
    v = [float(x) for x in a]
    return (v[0], v[1], v[2])


def vec2(a: Any) -> r.Vec2:
    v = [float(x) for x in a]
    return (v[0], v[1])


def z_range(z_mm: tuple[float, float], name: str) -> list[float]:
    if not z_mm[1] > z_mm[0]:
        raise ScenarioError(f"{name} = {[float(z_mm[0]), float(z_mm[1])]}: must go from low to high")
    return [z_mm[0] * 1e-3, z_mm[1] * 1e-3]


def points_m(points_mm: tuple[tuple[float, ...], ...]) -> np.ndarray:
    m: np.ndarray = np.array(points_mm, dtype=float) * 1e-3
    return m


def at_most(name: str, v: float, hi: float) -> float:
    if v > hi:
        raise ScenarioError(f"strategy.{name} = {v}: must be at most {hi:g}")
    return v
