"""The closed uniform cubic B-spline of eqs. 5.1–5.2, used to densify a curve given by points.

Corrections to the printed equations (checked against the B-spline basis
(1−t)³/6, (3t³−6t²+4)/6, (−3t³+3t²+3t+1)/6, t³/6):
- 5.2's a2 is printed (x_{i−1} − 2x_{i+1} + x_{i+2})/2; the basis gives (x_{i−1} − 2x_i + x_{i+1})/2.
- 5.4's slope is printed (a3t² + a2t + a1)/(b3t² + b2t + b1); the derivative of 5.1 is
  3a3t² + 2a2t + a1, and dy/dx is the b-polynomial over the a-polynomial. We use
  atan2(dy/dt, dx/dt), which also keeps the tangent's direction.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt


def coefficients(p: np.ndarray, i: int) -> np.ndarray:
    """Eq. 5.2 for segment i of closed control polygon p (n, d): rows a3, a2, a1, a0."""
    n = len(p)
    pm, p0, p1, p2 = p[(i - 1) % n], p[i % n], p[(i + 1) % n], p[(i + 2) % n]
    return np.array(
        [
            (-pm + 3 * p0 - 3 * p1 + p2) / 6.0,
            (pm - 2 * p0 + p1) / 2.0,
            (-pm + p1) / 2.0,
            (pm + 4 * p0 + p1) / 6.0,
        ]
    )


def densify(points: npt.ArrayLike, per_segment: int) -> tuple[np.ndarray, np.ndarray]:
    """Points and unit tangents of the closed B-spline, `per_segment` per control segment.

    Eq. 5.1 with t = k/per_segment, k = 0 … per_segment−1, for every segment i (so segment i
    starts at its knot (x_{i−1} + 4x_i + x_{i+1})/6). Returns (N, 2) points and (N, 2) tangents.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError("constraint points: give a list of [x, y] pairs")
    n = len(p)
    t = np.arange(per_segment) / per_segment
    basis = np.column_stack((t**3, t**2, t, np.ones_like(t)))
    dbasis = np.column_stack((3 * t**2, 2 * t, np.ones_like(t), np.zeros_like(t)))
    # Eq. 5.2 for every segment at once (rows a3, a2, a1, a0 of each): (n, 4, 2).
    pm, p0, p1, p2 = np.roll(p, 1, axis=0), p, np.roll(p, -1, axis=0), np.roll(p, -2, axis=0)
    c = np.stack(((-pm + 3 * p0 - 3 * p1 + p2) / 6.0, (pm - 2 * p0 + p1) / 2.0, (-pm + p1) / 2.0, (pm + 4 * p0 + p1) / 6.0), axis=1)
    pts_a = np.einsum("tk,nkd->ntd", basis, c).reshape(n * per_segment, 2)
    tan_a = np.einsum("tk,nkd->ntd", dbasis, c).reshape(n * per_segment, 2)
    norm = np.linalg.norm(tan_a, axis=1, keepdims=True)
    if np.any(norm < 1e-12):
        raise ValueError("constraint points: repeated points make the curve's tangent vanish; remove duplicates")
    return pts_a, tan_a / norm


def densify_open(points: npt.ArrayLike, per_segment: int) -> np.ndarray:
    """Points of the open uniform cubic B-spline through the path's end points (5.1.2).

    The end control points are tripled, which makes the curve start at the first point and
    end at the last (the knot (P + 4P + P)/6 = P); between them it is eq. 5.1 as above, in any
    dimension. Returns (N, d) points, the last one the path's end.
    """
    p = np.asarray(points, dtype=float)
    q = np.vstack((p[:1], p[:1], p, p[-1:], p[-1:]))
    t = np.arange(per_segment) / per_segment
    basis = np.column_stack((t**3, t**2, t, np.ones_like(t)))
    pts = []
    for i in range(1, len(q) - 2):
        pm, p0, p1, p2 = q[i - 1], q[i], q[i + 1], q[i + 2]
        c = np.array([(-pm + 3 * p0 - 3 * p1 + p2) / 6.0, (pm - 2 * p0 + p1) / 2.0, (-pm + p1) / 2.0, (pm + 4 * p0 + p1) / 6.0])
        pts.append(basis @ c)
    return np.vstack([*pts, p[-1:]])
