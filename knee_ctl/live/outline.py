"""The constraint's zone boundaries in the slice at a height, for drawing."""

from __future__ import annotations

import numpy as np

from knee_ctl.constraint import Constraint


def zone_outlines(constraint: Constraint, z_m: float) -> list[tuple[str, np.ndarray]]:
    """(label, (n, 2) points in m) of each zone boundary of the slice at `z_m`."""
    return constraint.outline(z_m)
