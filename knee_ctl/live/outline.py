"""The constraint's zone boundaries in the slice at a height, for drawing."""

from __future__ import annotations

import numpy as np


def zone_outlines(constraint, z_m: float) -> list[tuple[str, np.ndarray]]:
    """(label, (n, 2) points in m) of each zone boundary of the slice at `z_m`."""
    if hasattr(constraint, "outline"):
        return constraint.outline(z_m)
    zs = np.array([z for z, _ in constraint.slices])
    table = constraint.slices[int(np.argmin(np.abs(zs - z_m)))][1]
    return [("zone I/II", table.inner_curve), ("zone II/III", table.outer_curve)]
