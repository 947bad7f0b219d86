"""The fit: the bone's frame in the base frame from touched points.

First the landmarks, paired with the plan's (least squares, Kabsch: scipy's
``Rotation.align_vectors``), then ICP of the surface points against the bone model's surface
(closest points from a KD-tree, each taken on the nearest sample's tangent plane, i.e. a
point-to-plane step solved as point-to-point), rejecting outliers in every iteration. Every
refusal is a :class:`RegistrationError` with one line that says why and what to do."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from knee_ctl.registration.surface import Surface
from knee_ctl.registration.transform import Points, Rigid

#: Kabsch needs three points that span a plane.
MIN_LANDMARKS = 3
#: Six surface points fix six degrees of freedom; fewer cannot constrain the fit.
MIN_SURFACE = 6


class RegistrationError(ValueError):
    """A refused registration: one line saying why."""


@dataclass(frozen=True)
class FitLimits:
    """The fit's tolerances, SI."""

    #: Landmarks closer than this to one another are one point touched twice.
    coincident_m: float = 2e-3
    #: Landmarks all within this of one line do not fix the rotation about it.
    collinear_m: float = 2e-3
    #: A surface point farther than this from the bone after the landmark fit touched nothing.
    far_m: float = 5e-3
    #: In ICP, a pair farther than this times the median distance (and the floor) is an outlier.
    outlier_factor: float = 3.0
    outlier_floor_m: float = 0.3e-3
    #: Converged when an iteration moves no touched point by more than this, or ten of them
    #: together by no more than `jitter_m` (the closest samples of a voxelised surface jump
    #: between neighbours, so the last steps circle within a few µm).
    converged_m: float = 1e-6
    jitter_m: float = 1e-5
    max_iterations: int = 1000
    #: From this iteration on the inliers stay as they are: a point on the outlier threshold
    #: would otherwise drop in and out each iteration and keep the fit circling.
    settle_inliers_after: int = 100
    #: The weakest direction the surface points fix, against their normals' rotations and
    #: translations (the smallest eigenvalue of the point-to-plane normal matrix, lengths in
    #: their RMS radius; 1 fixes every direction fully): under this, points that fit well may
    #: still sit at a wrong pose.
    min_constraint: float = 0.005


@dataclass(frozen=True)
class Fit:
    """The fitted bone → base transform and how well the points agree with it."""

    transform: Rigid
    landmark_rms_m: float
    fit_rms_m: float
    iterations: int
    used: tuple[int, ...]
    #: (index, distance m, why) of each surface point left out.
    rejected: tuple[tuple[int, float, str], ...]


def _as_points(name: str, a: Any) -> Points:
    p = np.asarray(a, dtype=float)
    if p.ndim != 2 or (len(p) and p.shape[1] != 3):
        raise RegistrationError(f"{name}: expected (N, 3) points, got an array of shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise RegistrationError(f"{name}: a point is not finite")
    return p.reshape(-1, 3)


def check_landmarks(planned: Points, touched: Points, limits: FitLimits) -> None:
    """Refuses a landmark set that cannot fix a rigid transform."""
    if len(planned) != len(touched):
        raise RegistrationError(f"landmarks: {len(touched)} touched for {len(planned)} planned; touch each planned landmark once")
    if len(planned) < MIN_LANDMARKS:
        raise RegistrationError(f"landmarks: {len(planned)} given, the fit needs at least {MIN_LANDMARKS}; touch more landmarks")
    for name, p in (("planned", planned), ("touched", touched)):
        d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
        i, j = np.triu_indices(len(p), 1)
        k = int(np.argmin(d[i, j]))
        if d[i[k], j[k]] < limits.coincident_m:
            raise RegistrationError(f"landmarks: {name} {i[k]} and {j[k]} are {d[i[k], j[k]] * 1e3:.2f} mm apart (coincident, under {limits.coincident_m * 1e3:g} mm); touch distinct landmarks")
        # The farthest point from the line through the two farthest apart.
        a, b = p[i[np.argmax(d[i, j])]], p[j[np.argmax(d[i, j])]]
        u = (b - a) / np.linalg.norm(b - a)
        off = np.linalg.norm(np.cross(p - a, u), axis=1).max()
        if off < limits.collinear_m:
            raise RegistrationError(
                f"landmarks: the {name} ones lie within {off * 1e3:.2f} mm of one line (collinear, under {limits.collinear_m * 1e3:g} mm): the rotation about it is free; add a landmark off the line"
            )


def fit_landmarks(planned: Any, touched: Any, limits: FitLimits | None = None) -> tuple[Rigid, float]:
    """Kabsch: the transform taking the planned landmarks (bone frame) onto the touched ones
    (base frame), and its RMS residual (m)."""
    lim = limits or FitLimits()
    p, q = _as_points("planned landmarks", planned), _as_points("touched landmarks", touched)
    check_landmarks(p, q, lim)
    t = _paired(p, q, None)
    return t, float(np.sqrt(np.mean(np.sum((t.apply(p) - q) ** 2, axis=1))))


def _paired(model: Points, measured: Points, weights: Points | None) -> Rigid:
    """The least-squares rigid transform of paired points (Kabsch), model → measured."""
    cm, cq = np.average(model, axis=0, weights=weights), np.average(measured, axis=0, weights=weights)
    r, _ = Rotation.align_vectors(measured - cq, model - cm, weights=weights)
    t = cq - r.apply(cm)
    return Rigid(r, (float(t[0]), float(t[1]), float(t[2])))


def register(
    surface: Surface,
    planned_landmarks: Any,
    touched_landmarks: Any,
    touched_surface: Any,
    probe_radius_m: float = 0.0,
    limits: FitLimits | None = None,
) -> Fit:
    """The landmark fit, refined by ICP of the surface points (base frame: a ball probe's
    centres, `probe_radius_m` outside the bone) on `surface` (bone frame). The landmarks are
    paired as touched: the plan's are where the probe's centre touches them."""
    lim = limits or FitLimits()
    t0, lm_rms = fit_landmarks(planned_landmarks, touched_landmarks, lim)
    pts = _as_points("surface points", touched_surface)
    if len(pts) < MIN_SURFACE:
        raise RegistrationError(f"surface points: {len(pts)} given, ICP needs at least {MIN_SURFACE}; touch more of the surface")

    # A touch on nothing: farther from the bone, after the landmark fit, than landmarks can err.
    _, signed0 = surface.closest(t0.inverse().apply(pts), probe_radius_m)
    dist = np.abs(signed0)
    rejected = [(int(i), float(dist[i]), f"{dist[i] * 1e3:.1f} mm from the bone after the landmark fit: a touch on nothing") for i in np.flatnonzero(dist > lim.far_m)]
    keep = np.flatnonzero(dist <= lim.far_m)
    if len(keep) < MIN_SURFACE:
        raise RegistrationError(
            f"surface points: {len(pts) - len(keep)} of {len(pts)} lie over {lim.far_m * 1e3:g} mm from the bone after the landmark fit, "
            f"leaving {len(keep)}, under the {MIN_SURFACE} ICP needs; check the landmarks, then touch the bone again"
        )

    t, sub = t0, pts[keep]
    inliers = np.ones(len(sub), dtype=bool)
    history = [t]
    for it in range(lim.max_iterations):
        local = t.inverse().apply(sub)
        foot, signed = surface.closest(local, probe_radius_m)
        dev = np.abs(signed)
        if it < lim.settle_inliers_after:
            inliers = dev <= max(lim.outlier_factor * float(np.median(dev)), lim.outlier_floor_m)
        if inliers.sum() < MIN_SURFACE:
            raise RegistrationError(f"ICP: {int(inliers.sum())} inliers left of {len(sub)}, under the {MIN_SURFACE} it needs; the points disagree with the bone's shape: touch them again")
        # The correction in the bone's frame: the local points onto their feet.
        step = _paired(local[inliers], foot[inliers], None)
        t = step.inverse().then(t)
        history.append(t)
        moved = _moved(history[-2], t, sub)
        if moved < lim.converged_m or (len(history) > 10 and _moved(history[-11], t, sub) < lim.jitter_m):
            break
    else:
        raise RegistrationError(f"ICP: did not converge in {lim.max_iterations} iterations (the last moved {moved * 1e3:.4f} mm); touch more points spread over the bone")

    local = t.inverse().apply(sub)
    _, signed = surface.closest(local, probe_radius_m)
    weakest = _weakest_direction(surface, local[inliers])
    if weakest < lim.min_constraint:
        raise RegistrationError(
            f"ICP: the surface points leave the fit poorly fixed (its weakest direction {weakest:.4f}, under {lim.min_constraint:g}): "
            "they fit well at more than one pose; touch points spread over more of the bone"
        )
    rejected += [(int(keep[i]), float(abs(signed[i])), f"{abs(signed[i]) * 1e3:.2f} mm off the fitted surface: an outlier") for i in np.flatnonzero(~inliers)]
    return Fit(
        transform=t,
        landmark_rms_m=lm_rms,
        fit_rms_m=float(np.sqrt(np.mean(signed[inliers] ** 2))),
        iterations=len(history) - 1,
        used=tuple(int(keep[i]) for i in np.flatnonzero(inliers)),
        rejected=tuple(sorted(rejected)),
    )


def _weakest_direction(surface: Surface, local: Points) -> float:
    """How well points on a surface fix a rigid pose: the smallest eigenvalue of the normal
    matrix of the point-to-plane residual, rows ((p - c) x n / L, n), over the point count."""
    _, idx = surface.tree.query(local)
    n = surface.normals[idx]
    d = local - local.mean(axis=0)
    rows = np.hstack([np.cross(d, n) / np.sqrt(np.mean(np.sum(d**2, axis=1))), n])
    return float(np.linalg.eigvalsh(rows.T @ rows / len(rows))[0])


def _moved(a: Rigid, b: Rigid, points: Points) -> float:
    """The most any of `points` (base frame) moves between two fits."""
    return float(np.linalg.norm(a.inverse().apply(points) - b.inverse().apply(points), axis=1).max())


def target_error(fitted: Rigid, true: Rigid, targets_bone: Any) -> tuple[float, float]:
    """TRE over points of the bone's frame (the planned cut surface): (max, rms), m."""
    p = np.asarray(targets_bone, dtype=float)
    e = np.linalg.norm(fitted.apply(p) - true.apply(p), axis=1)
    return float(e.max()), float(np.sqrt(np.mean(e**2)))


def checkpoint_error(fitted: Rigid, planned_bone: Any, touched: Any) -> float:
    """The distance (m) between a touched checkpoint and where the fit puts the planned one."""
    return float(np.linalg.norm(fitted.apply(np.asarray(planned_bone, dtype=float).reshape(1, 3)) - np.asarray(touched, dtype=float).reshape(1, 3)))
