"""Simulated touches: a ball probe lowered onto the bone where it truly is, as the scripted
probing hand does, for studies that run the fit on many seeds without a full run each.

The world's side only: it reads the true surface (the rig's voxels at the true pose). A touch
is captured with the probe at rest against the stiff contact (docs/bone.md: K_E1), so the
captured centre lies inside the offset surface by the hand's push over K_E1; the encoders
quantise it (a count is 31.4 µrad on each arm joint, 2.5 µm on Z: docs/registration.md), and
`noise_m` adds a Gaussian error per axis for studies of a noisier sensor."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from knee_ctl.registration.surface import Surface
from knee_ctl.registration.transform import Points, Rigid


@dataclass(frozen=True)
class ProbeModel:
    """The probe and the capture's error sources, SI."""

    radius_m: float = 1.0e-3
    push_n: float = 5.0
    contact_stiffness_n_per_m: float = 5e5
    #: Half a count of the encoders, mapped to the tip (arm joints at ~0.16 m, Z's screw).
    quantum_m: tuple[float, float, float] = (5.0e-6, 5.0e-6, 2.5e-6)
    noise_m: float = 0.0
    #: A landmark is found by eye on the bone: its touch lies this far (σ, tangential) from it.
    landmark_sigma_m: float = 1.0e-3


def spread(surface: Surface, count: int, rng: np.random.Generator, eligible: np.ndarray) -> Points:
    """`count` sites spread over the eligible samples (farthest-point sampling from a seeded
    start): bone frame."""
    idx = np.flatnonzero(eligible)
    if count > len(idx):
        raise ValueError(f"{count} sites asked of {len(idx)} eligible surface samples")
    pts = surface.points_m[idx]
    chosen = [int(rng.integers(len(pts)))]
    d = np.linalg.norm(pts - pts[chosen[0]], axis=1)
    for _ in range(count - 1):
        chosen.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(pts - pts[chosen[-1]], axis=1))
    return pts[chosen]


def reachable(surface: Surface, min_up: float = -0.2) -> np.ndarray:
    """Samples a probe can reach from above or the side: their normal's z at least `min_up`."""
    return np.asarray(surface.normals[:, 2] >= min_up)


def approach(true_surface_base: Surface, aims_m: Points, directions: Points, radius_m: float, clearance_m: float = 10e-3) -> tuple[Points, np.ndarray, np.ndarray]:
    """Each probe's centre brought from `clearance_m` outside its aim along its (unit) direction
    of approach until the ball meets the surface (base frame): steps under the radius until
    the signed distance is the radius, then bisection. The clearance exceeds the bone's
    largest displacement (5 mm and 5 degrees at 60 mm) along the surface's normal. A probe
    that travels twice the clearance past its aim without meeting the bone touched nothing:
    its row is NaN and its `met` False. So is one whose start lies inside the bone where it
    truly is (its `blocked` True): a site under an overhang, approached along a voxel's
    normal tilted toward it, whose way in the displacement has moved the overhang across;
    the probe would meet the overhang, not the site."""

    def gap(p: Points) -> float:
        return float(true_surface_base.closest(p.reshape(1, 3), radius_m)[1][0])

    out = np.full((len(aims_m), 3), np.nan)
    met = np.zeros(len(aims_m), dtype=bool)
    blocked = np.zeros(len(aims_m), dtype=bool)
    travel = radius_m + 3 * clearance_m
    for i, (aim, u) in enumerate(zip(aims_m, directions, strict=True)):
        start = aim - (radius_m + clearance_m) * u
        if gap(start) <= 0:
            blocked[i] = True
            continue
        hi, lo, s = 0.0, None, 0.0
        while s < travel:
            s += 0.5 * radius_m
            if gap(start + s * u) <= 0:
                lo = s
                break
            hi = s
        if lo is None:
            continue
        for _ in range(30):
            mid = 0.5 * (hi + lo)
            hi, lo = (mid, lo) if gap(start + mid * u) > 0 else (hi, mid)
        out[i] = start + 0.5 * (hi + lo) * u
        met[i] = True
    return out, met, blocked


def capture(centres_m: Points, true_surface_base: Surface, probe: ProbeModel, rng: np.random.Generator) -> Points:
    """What the encoders report of probes at rest against the bone: pressed in by push / K_E1
    along the contact's normal, quantised, plus the study's noise."""
    _, idx = true_surface_base.tree.query(centres_m)
    v = centres_m - true_surface_base.points_m[idx]
    n = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
    p = centres_m - n * (probe.push_n / probe.contact_stiffness_n_per_m)
    q = np.asarray(probe.quantum_m)
    p = np.floor(p / (2 * q)) * (2 * q) + q  # a whole count, read at its middle
    if probe.noise_m > 0:
        p = p + rng.normal(scale=probe.noise_m, size=p.shape)
    return np.asarray(p)


def landmark_sites(planned_bone: Points, model: Surface, probe: ProbeModel, rng: np.random.Generator) -> tuple[Points, Points]:
    """Where the eye finds each landmark: off by `landmark_sigma_m` along the surface, then onto
    the model's nearest sample; its point and outward normal, bone frame."""
    _, idx = model.tree.query(planned_bone)
    n = model.normals[idx]
    e = rng.normal(scale=probe.landmark_sigma_m, size=planned_bone.shape)
    e -= np.einsum("ij,ij->i", e, n)[:, None] * n
    _, j = model.tree.query(planned_bone + e)
    return model.points_m[j], model.normals[j]


def landmark_touches(true: Rigid, planned_bone: Points, model: Surface, probe: ProbeModel, rng: np.random.Generator) -> Points:
    """Landmarks touched where the eye finds them (`landmark_sites`), the probe's centre
    `radius_m` out along its normal, base frame."""
    p, n = landmark_sites(planned_bone, model, probe, rng)
    return true.apply(p + probe.radius_m * n)
