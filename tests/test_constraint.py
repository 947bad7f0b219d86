"""The polar look-up table (5.6–5.9), zones and desired positions (5.2.1), bad geometry."""

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from knee_ctl.config.resolve_constraint import circle_points as _circle_points
from knee_ctl.constraint import ClosedVolume, GeometryError, PolarTable

R, D = 0.020, 0.010


@functools.cache
def circle_volume(centre=(0.0, 0.0)):
    pts = _circle_points(R) + np.array(centre)
    return ClosedVolume.prism(pts, centre, D, (-0.05, 0.05))


def test_the_table_of_a_circle_gives_its_radii():
    t = circle_volume().slices[0][1]
    assert t.r_outer == pytest.approx(np.full(360, R), abs=1e-6)
    assert t.r_inner == pytest.approx(np.full(360, R - D), abs=1e-6)
    # The tangent of a counter-clockwise circle is 90° ahead of the ray.
    assert t.beta == pytest.approx(np.full(360, math.pi / 2), abs=1e-3)


@given(st.floats(0, 2 * math.pi))
def test_interpolation_between_rows_stays_on_the_circle(theta):
    ri, ro, _beta = circle_volume().slices[0][1].lookup(theta)
    assert ro == pytest.approx(R, abs=1e-6)
    assert ri == pytest.approx(R - D, abs=1e-6)


@pytest.mark.parametrize(
    "r_mm, zone, depth",
    [(0.0, 1, -1.0), (5.0, 1, -0.5), (10.5, 2, 0.05), (15.0, 2, 0.5), (19.9, 2, 0.99), (20.0, 3, 1.0), (23.0, 3, 1.3)],
)
def test_zones_at_chosen_points(r_mm, zone, depth):
    v = circle_volume(centre=(0.1, 0.1))
    a = math.radians(40)
    q = v.query(0.1 + r_mm * 1e-3 * math.cos(a), 0.1 + r_mm * 1e-3 * math.sin(a), 0.0)
    assert q.zone == zone
    assert q.depth == pytest.approx(depth, abs=2e-4)
    assert q.distance_m == pytest.approx(R - r_mm * 1e-3, abs=1e-6)
    if r_mm > 0:  # at the centre every direction is as good
        assert q.normal[0] == pytest.approx(math.cos(a), abs=1e-3)
        assert q.normal[1] == pytest.approx(math.sin(a), abs=1e-3)


def test_zone_three_desired_position_is_the_boundary_point():
    v = circle_volume()
    q = v.query(0.0, -0.023, 0.0)
    assert q.zone == 3
    assert q.boundary_point[0] == pytest.approx(0.0, abs=1e-6)
    assert q.boundary_point[1] == pytest.approx(-R, abs=1e-6)
    # The query's radial point is the boundary on the ray through the point (5.2.1 i).
    assert q.radial_point[:2] == pytest.approx(v.radial_point(0.0, -0.023, 0.0)[:2], abs=1e-12)
    assert q.radial_point[:2] == pytest.approx((0.0, -R), abs=1e-6)
    # Inside the volume the point is its own.
    assert v.query(0.001, 0.002, 0.0).boundary_point == (0.001, 0.002, 0.0)


def test_floor_and_ceiling_bound_the_volume():
    v = circle_volume()
    assert v.query(0.0, 0.0, 0.0).zone == 1
    q = v.query(0.0, 0.0, 0.045)
    assert (q.zone, q.normal) == (2, (0.0, 0.0, 1.0))
    q = v.query(0.0, 0.0, -0.051)
    assert q.zone == 3 and q.boundary_point[2] == pytest.approx(-0.05)


def test_projection_5_15_corrected_lands_at_the_foot_of_the_perpendicular():
    # A wide rectangle: along its long straight side the nearest boundary point is straight
    # below/above, not on the ray from the centre. The printed sign of 5.15 would move it the
    # other way; the corrected one lands within the curve's approximation of the foot.
    pts = np.array([[x, -0.015] for x in np.linspace(-0.06, 0.06, 13)] + [[0.06, 0.0]] + [[x, 0.015] for x in np.linspace(0.06, -0.06, 13)] + [[-0.06, 0.0]])
    v = ClosedVolume.prism(pts, (0.0, 0.0), 0.005, (-0.05, 0.05))
    y_edge = v.radial_point(0.0, -1.0, 0.0)[1]
    q = v.query(0.02, y_edge - 0.003, 0.0)
    assert q.zone == 3
    radial = v.radial_point(0.02, y_edge - 0.003, 0.0)
    assert abs(q.boundary_point[0] - 0.02) < 0.2e-3, q.boundary_point
    assert abs(radial[0] - 0.02) > 1e-3, "the radial point is a worse answer, which is why 5.10–5.16 exist"


def test_penetration_is_the_distance_to_the_curve():
    v = circle_volume()
    p = v.penetration_many(np.array([[0.0, 0.0205, 0.0], [0.0, 0.019, 0.0], [0.0, 0.0, 0.06]]))
    assert p[0] == pytest.approx(0.0005, abs=2e-6)
    assert p[1] == pytest.approx(-0.001, abs=2e-6)
    assert p[2] == pytest.approx(0.01, abs=1e-9)


def test_bad_geometry_is_refused_with_the_reason():
    square = np.array([[-0.02, -0.02], [0.02, -0.02], [0.02, 0.02], [-0.02, 0.02]])
    with pytest.raises(GeometryError, match="at least 4"):
        PolarTable.from_points(square[:3], (0, 0), 0.005)
    with pytest.raises(GeometryError, match="does not enclose its centre"):
        PolarTable.from_points(square, (0.1, 0.1), 0.005)
    with pytest.raises(GeometryError, match="wider than the region"):
        PolarTable.from_points(square, (0, 0), 0.03)
    bow_tie = np.array([[-0.02, -0.02], [0.02, 0.02], [0.02, -0.02], [-0.02, 0.02], [-0.03, 0.0]])
    with pytest.raises(GeometryError):
        PolarTable.from_points(bow_tie, (0.0, 0.0), 0.002)
    with pytest.raises(GeometryError, match="finite"):
        PolarTable.from_points([[0, 0], [1, float("nan")], [1, 1], [0, 1]], (0.5, 0.5), 0.1)


@functools.cache
def both_ways():
    pts = _circle_points(R)
    return PolarTable.from_points(pts, (0, 0), D), PolarTable.from_points(pts[::-1], (0, 0), D)


@settings(max_examples=50)
@given(st.floats(-0.03, 0.03), st.floats(-0.03, 0.03))
def test_clockwise_points_give_the_same_table(dx, dy):
    a, b = both_ways()
    theta = math.atan2(dy, dx)
    assert a.lookup(theta) == pytest.approx(b.lookup(theta), abs=1e-9)


def test_slices_are_interpolated_in_z():
    small = PolarTable.from_points(_circle_points(0.020), (0, 0), 0.005)
    large = PolarTable.from_points(_circle_points(0.030), (0, 0), 0.005)
    v = ClosedVolume([(0.0, small), (0.01, large), (0.02, large)], 0.005)
    assert v.radii(0.3, 0.005)[1] == pytest.approx(0.025, abs=1e-6)
    assert v.radii(0.3, 0.015)[1] == pytest.approx(0.030, abs=1e-6)
    assert v.query(0.0, 0.027, 0.002).zone == 3
    assert v.query(0.0, 0.027, 0.012).zone == 2
    with pytest.raises(GeometryError, match="equally spaced"):
        ClosedVolume([(0.0, small), (0.01, large), (0.05, large)], 0.005)


@pytest.mark.parametrize("multi", [False, True])
def test_near_the_floor_the_snap_is_onto_the_floor_not_the_side_wall(multi):
    """5.2.1 (i) with the floor as the nearest wall: within Δr of it the desired position is
    the point on the floor below the cutter; a side-wall point would be a jump across the region."""
    pts = _circle_points(0.030)
    if multi:  # a notch whose rays cross the curve three times takes the multi-intersection path
        pts = np.array([[-20, -6], [0, -8], [20, -6], [24, 8], [20, 22], [10, 26], [2, 24], [5, 12], [0, 10], [-5, 12], [-2, 24], [-10, 26], [-20, 22], [-24, 8]]) * 1e-3
    v = ClosedVolume.prism(pts, (0.0, 0.0), 0.004, (0.0, 0.05))
    assert v.multi == multi
    q = v.query(0.001, 0.0, 0.0001)
    assert q.zone == 2 and q.distance_m == pytest.approx(0.0001, abs=1e-9) and q.normal == (0.0, 0.0, -1.0)
    assert q.radial_point == pytest.approx((0.001, 0.0, 0.0), abs=1e-12)
    top = v.query(0.001, 0.0, 0.0499)
    assert top.radial_point == pytest.approx((0.001, 0.0, 0.05), abs=1e-12)
