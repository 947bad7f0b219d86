"""Constraint geometry (5.1, 2.5): every type meets the protocol of base.py.

- ClosedVolume: z-slices of polar tables (5.1.1, 5.2.1), multi-intersection rows (note 1);
- Trajectory: a groove along a path (5.1.2, 5.2.2);
- PointConstraint: position control near a point (2.5);
- SolidConstraint: columns, cones, hemispheres and their unions, intersections and
  differences, the dome of Figs. 7.29–7.30 (shapes.py);
- Placed: any of them in its own frame, placed by an origin and a rotation (note 3).
"""

from knee_ctl.constraint.base import Constraint, Query
from knee_ctl.constraint.closed_volume import ClosedVolume
from knee_ctl.constraint.frame import Placed
from knee_ctl.constraint.point import PointConstraint
from knee_ctl.constraint.polar_table import GeometryError, PolarTable
from knee_ctl.constraint.solid import SolidConstraint
from knee_ctl.constraint.trajectory import Trajectory

__all__ = ["ClosedVolume", "Constraint", "GeometryError", "Placed", "PointConstraint", "PolarTable", "Query", "SolidConstraint", "Trajectory"]
