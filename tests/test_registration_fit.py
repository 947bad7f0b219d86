"""The registration's fit: Kabsch on paired landmarks, ICP of surface points on the bone
model's surface, and each refusal in one line saying why (knee_ctl/registration/fit.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from knee_ctl.registration import FitLimits, RegistrationError, Rigid, Surface, checkpoint_error, displaced, fit_landmarks, register, target_error

#: An ellipsoid of a bone's size, its three semi-axes distinct (no symmetry ICP could slide along
#: near the truth), sampled densely with its exact normals: bone frame, m.
AXES = np.array([0.037, 0.025, 0.018])


def _ellipsoid() -> Surface:
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 720, endpoint=False), np.linspace(0.01, np.pi - 0.01, 360))
    p = np.column_stack([(np.cos(u) * np.sin(v)).ravel(), (np.sin(u) * np.sin(v)).ravel(), np.cos(v).ravel()]) * AXES
    return Surface.of(p, p / AXES**2)


SURFACE = _ellipsoid()
LANDMARKS = np.array([[0.037, 0.0, 0.0], [0.0, 0.025, 0.0], [-0.026, -0.0177, 0.0], [0.0, 0.0, 0.018]])
TRUE = displaced(Rigid.from_pose([0.15, 0.157, -0.003], [0.0, 0.0, 0.2]), [3.0, -2.0, 1.0], [4.0, -2.0, 1.5])


def _sites(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(SURFACE.points_m), n, replace=False)
    return SURFACE.points_m[idx]


def _touch(true: Rigid, sites: np.ndarray, noise_m: float, seed: int) -> np.ndarray:
    return true.apply(sites) + np.random.default_rng(seed).normal(scale=noise_m, size=sites.shape)


def test_paired_landmarks_give_the_transform_exactly():
    t, rms = fit_landmarks(LANDMARKS, TRUE.apply(LANDMARKS))
    assert rms < 1e-12
    assert target_error(t, TRUE, SURFACE.points_m)[0] < 1e-12


@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(
    rot=st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) <= 5.0),
    tr=st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) <= 5.0),
    noise_mm=st.floats(0.0, 0.05),
    seed=st.integers(0, 2**16),
)
def test_a_known_transform_is_recovered_within_noise(rot, tr, noise_mm, seed):
    """Up to 5 mm and 5 degrees from the nominal, landmarks found within 1 mm by eye and 20
    surface points with the sensor's noise: the fit's error at the surface is of the noise's
    size, far under the millimetre the cut allows."""
    nominal = Rigid.from_pose([0.15, 0.157, -0.003], [0.0, 0.0, 0.2])
    true = displaced(nominal, rot, tr)
    rng = np.random.default_rng(seed)
    lm = true.apply(LANDMARKS) + rng.normal(scale=1e-3 / np.sqrt(3), size=LANDMARKS.shape)
    pts = _touch(true, _sites(20, seed), noise_mm * 1e-3, seed + 1)
    try:
        fit = register(SURFACE, LANDMARKS, lm, pts)
    except RegistrationError as e:
        # Random sites may cluster: then the fit must say it is poorly fixed, never pass wrong.
        assert "poorly fixed" in str(e), e
        return
    tre_max, _ = target_error(fit.transform, true, SURFACE.points_m)
    # The samples' planes (samples 0.01-0.3 mm apart) and the noise's share.
    assert tre_max < 0.1e-3 + 6 * noise_mm * 1e-3, (tre_max, fit)
    assert fit.fit_rms_m < 0.05e-3 + 2 * noise_mm * 1e-3


def test_a_ball_probe_centre_is_fitted_a_radius_out():
    r = 1e-3
    sites = _sites(20, 3)
    _, idx = SURFACE.tree.query(sites)
    centres = TRUE.apply(sites + r * SURFACE.normals[idx])
    lm = TRUE.apply(LANDMARKS + r * SURFACE.normals[SURFACE.tree.query(LANDMARKS)[1]])
    fit = register(SURFACE, LANDMARKS + r * SURFACE.normals[SURFACE.tree.query(LANDMARKS)[1]], lm, centres, probe_radius_m=r)
    assert target_error(fit.transform, TRUE, SURFACE.points_m)[0] < 0.1e-3


def test_the_checkpoint_is_the_touched_distance_from_where_the_fit_puts_it():
    fit = register(SURFACE, LANDMARKS, TRUE.apply(LANDMARKS), _touch(TRUE, _sites(20, 4), 0.0, 0))
    cp = SURFACE.points_m[1234]
    assert checkpoint_error(fit.transform, cp, TRUE.apply(cp)) < 0.1e-3
    # The bone knocked 2 mm after the fit (a loose clamp): the checkpoint sees it.
    knocked = displaced(TRUE, [0.0, 0.0, 0.0], [2.0, 0.0, 0.0])
    assert checkpoint_error(fit.transform, cp, knocked.apply(cp)) == pytest.approx(2e-3, abs=0.1e-3)


# Refusals: each a RegistrationError whose one line says why.


def test_coincident_landmarks_are_refused():
    lm = LANDMARKS.copy()
    lm[2] = lm[0] + [1e-4, 0.0, 0.0]
    with pytest.raises(RegistrationError, match=r"^landmarks: planned 0 and 2 are 0\.10 mm apart \(coincident"):
        fit_landmarks(lm, TRUE.apply(lm))


def test_collinear_landmarks_are_refused():
    lm = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.02, 0.0005, 0.0], [0.03, 0.0, 0.0]])
    with pytest.raises(RegistrationError, match=r"^landmarks: the planned ones lie within 0\.\d+ mm of one line \(collinear.*add a landmark off the line$"):
        fit_landmarks(lm, TRUE.apply(lm))


def test_fewer_landmarks_than_the_fit_needs_are_refused():
    with pytest.raises(RegistrationError, match=r"^landmarks: 2 given, the fit needs at least 3"):
        fit_landmarks(LANDMARKS[:2], TRUE.apply(LANDMARKS[:2]))
    with pytest.raises(RegistrationError, match=r"^landmarks: 3 touched for 4 planned"):
        fit_landmarks(LANDMARKS, TRUE.apply(LANDMARKS[:3]))


def test_fewer_surface_points_than_icp_needs_are_refused():
    with pytest.raises(RegistrationError, match=r"^surface points: 5 given, ICP needs at least 6"):
        register(SURFACE, LANDMARKS, TRUE.apply(LANDMARKS), TRUE.apply(_sites(5, 0)))


def test_a_touch_on_nothing_is_named_and_not_used():
    pts = _touch(TRUE, _sites(20, 5), 0.0, 0)
    pts[7] += np.asarray(TRUE.rotation.apply([0.0, 0.0, 0.03]))  # 30 mm above the bone, in the air
    fit = register(SURFACE, LANDMARKS, TRUE.apply(LANDMARKS), pts)
    assert 7 not in fit.used
    (_, d, why), *_ = [r for r in fit.rejected if r[0] == 7]
    assert "a touch on nothing" in why and d > 5e-3
    assert target_error(fit.transform, TRUE, SURFACE.points_m)[0] < 0.1e-3


def test_points_far_from_the_surface_are_refused():
    pts = TRUE.apply(_sites(20, 6) * 1.5)  # a bone half as large again as the model
    with pytest.raises(RegistrationError, match=r"^surface points: \d+ of 20 lie over 5 mm from the bone after the landmark fit"):
        register(SURFACE, LANDMARKS, TRUE.apply(LANDMARKS), pts)


def test_a_fit_that_does_not_converge_is_refused():
    lm = TRUE.apply(LANDMARKS) + np.array([0.002, 0.0, 0.0])  # landmarks 2 mm off: ICP must walk
    with pytest.raises(RegistrationError, match=r"^ICP: did not converge in 2 iterations"):
        register(SURFACE, LANDMARKS, lm, _touch(TRUE, _sites(20, 7), 0.0, 0), limits=FitLimits(max_iterations=2))


def test_points_that_disagree_with_the_shape_are_refused():
    rng = np.random.default_rng(8)
    pts = TRUE.apply(_sites(20, 8)) + rng.normal(scale=2e-3, size=(20, 3))  # millimetres of scatter
    with pytest.raises(RegistrationError, match=r"^ICP: \d+ inliers left of \d+, under the 6 it needs"):
        register(SURFACE, LANDMARKS, TRUE.apply(LANDMARKS), pts, limits=FitLimits(outlier_factor=0.2, outlier_floor_m=1e-5))


def test_points_that_leave_the_fit_poorly_fixed_are_refused():
    """Seed 132's 20 random sites fit the bone at a pose 0.45 mm wrong with a residual of
    microns: refused, not passed."""
    rng = np.random.default_rng(132)
    lm = TRUE.apply(LANDMARKS) + rng.normal(scale=1e-3 / np.sqrt(3), size=LANDMARKS.shape)
    with pytest.raises(RegistrationError, match=r"^ICP: the surface points leave the fit poorly fixed \(its weakest direction 0\.00\d+, under 0\.005\)"):
        register(SURFACE, LANDMARKS, lm, TRUE.apply(_sites(20, 132)))


def test_a_point_array_of_the_wrong_shape_is_refused():
    with pytest.raises(RegistrationError, match=r"^surface points: expected \(N, 3\) points"):
        register(SURFACE, LANDMARKS, TRUE.apply(LANDMARKS), np.zeros((20, 2)))


def test_transforms_compose_and_invert():
    a = Rigid(Rotation.from_rotvec([0.1, -0.2, 0.3]), (0.01, 0.02, -0.03))
    b = Rigid(Rotation.from_rotvec([-0.3, 0.1, 0.05]), (-0.02, 0.0, 0.01))
    p = SURFACE.points_m[:50]
    np.testing.assert_allclose(a.then(b).apply(p), b.apply(a.apply(p)), atol=1e-12)
    np.testing.assert_allclose(a.inverse().apply(a.apply(p)), p, atol=1e-12)
    pos, rot = a.pose()
    np.testing.assert_allclose(Rigid.from_pose(pos, rot).apply(p), a.apply(p), atol=1e-12)
