"""Every constraint type against hand-computed answers: solids and their set operations
(Figs. 7.28–7.30), multi-intersection rows (5.1.1 note 1) against brute force, the trajectory
(5.1.2, 5.2.2), the point (2.5), the frame (note 3), slices along z (note 2), refusals."""

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.path import Path

from knee_ctl.config.resolve_constraint import circle_points as _circle_points
from knee_ctl.constraint import ClosedVolume, GeometryError, Placed, PointConstraint, PolarTable, SolidConstraint, Trajectory, shapes
from knee_ctl.constraint.base import rotation_matrix
from knee_ctl.constraint.polar_table import distance_to_polyline
from knee_ctl.constraint.spec import dome_parts, solid_shape

MM = 1e-3


def mm(*v):
    return tuple(x * MM for x in v)


def close(a, b, tol=5e-6):
    return np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), atol=tol)


# Primitives (hand-computed).


def column():
    return SolidConstraint(shapes.column((0, 0), 20 * MM, -20 * MM, 20 * MM), 5 * MM)


@pytest.mark.parametrize(
    "p, zone, distance, normal, boundary",
    [
        (mm(16, 0, 0), 2, 4.0, (1, 0, 0), mm(20, 0, 0)),
        (mm(23, 0, 0), 3, -3.0, (1, 0, 0), mm(20, 0, 0)),
        (mm(0, -21, 5), 3, -1.0, (0, -1, 0), mm(0, -20, 5)),
        (mm(0, 0, 21), 3, -1.0, (0, 0, 1), mm(0, 0, 20)),
        (mm(0, 0, -17), 2, 3.0, (0, 0, -1), mm(0, 0, -20)),
        (mm(24, 0, 23), 3, -5.0, (0.8, 0, 0.6), mm(20, 0, 20)),  # past the rim: 3-4-5
    ],
)
def test_column(p, zone, distance, normal, boundary):
    q = column().query(*p)
    assert q.zone == zone
    assert q.distance_m == pytest.approx(distance * MM, abs=1e-9)
    assert q.depth == pytest.approx(1 - distance / 5.0, abs=1e-6)
    assert close(q.normal, normal, 1e-9)
    assert close(q.radial_point, boundary, 1e-9)
    assert close(q.boundary_point, boundary if zone == 3 else p, 1e-9)
    assert q.desired_point is None


def test_cone_of_fig_7_28():
    # Tip down at z = 0, radius 20 mm at z = 20 mm: the wall is the line r = z in (r, z).
    c = SolidConstraint(shapes.cone((0, 0), 0.0, 20 * MM, 0.0, 20 * MM), 5 * MM)
    q = c.query(*mm(15, 0, 10))
    s = 5 / math.sqrt(2)
    assert (q.zone, q.distance_m) == (3, pytest.approx(-s * MM, abs=1e-9))
    assert close(q.normal, (1 / math.sqrt(2), 0, -1 / math.sqrt(2)), 1e-9)
    assert close(q.boundary_point, mm(12.5, 0, 12.5), 1e-9)
    q = c.query(*mm(0, 5, 10))
    assert (q.zone, q.distance_m) == (2, pytest.approx(s * MM, abs=1e-9))
    assert close(q.normal, (0, 1 / math.sqrt(2), -1 / math.sqrt(2)), 1e-9)


def test_hemisphere():
    h = SolidConstraint(shapes.hemisphere((0, 0, 0), 10 * MM, up=True), 2 * MM)
    q = h.query(*mm(0, 0, 12))
    assert (q.zone, q.distance_m) == (3, pytest.approx(-2 * MM, abs=1e-12))
    assert close(q.normal, (0, 0, 1), 1e-12) and close(q.boundary_point, mm(0, 0, 10), 1e-12)
    q = h.query(*mm(3, 4, -1))  # under the flat face
    assert (q.zone, q.distance_m) == (3, pytest.approx(-1 * MM, abs=1e-9))
    assert close(q.normal, (0, 0, -1), 1e-9) and close(q.boundary_point, mm(3, 4, 0), 1e-9)
    q = h.query(*mm(6, 0, 6))  # 8.49 mm from the centre: 1.51 mm inside the sphere
    assert q.zone == 2 and q.distance_m == pytest.approx((10 - math.hypot(6, 6)) * MM, abs=1e-12)
    assert close(q.normal, (1 / math.sqrt(2), 0, 1 / math.sqrt(2)), 1e-12)
    q = h.query(*mm(13, 0, -4))  # beside and under the rim: the rim is nearest (3-4-5)
    assert (q.zone, q.distance_m) == (3, pytest.approx(-5 * MM, abs=1e-12))
    assert close(q.normal, (0.6, 0, -0.8), 1e-12) and close(q.boundary_point, mm(10, 0, 0), 1e-12)


# Set operations: two columns 10 mm in radius whose axes are 15 mm apart.


def pair():
    return shapes.column((0, 0), 10 * MM, -20 * MM, 20 * MM), shapes.column((15 * MM, 0), 10 * MM, -20 * MM, 20 * MM)


def test_union_is_outside_only_outside_both():
    u = SolidConstraint(shapes.Union(*pair()), 3 * MM)
    assert u.query(*mm(-11, 0, 0)).zone == 3
    assert u.query(*mm(26, 0, 0)).zone == 3
    assert u.query(*mm(12, 0, 0)).zone == 1  # outside A, 7 mm inside B
    q = u.query(*mm(0, 12, 0))
    assert (q.zone, q.distance_m) == (3, pytest.approx(-2 * MM, abs=1e-9))
    assert close(q.boundary_point, mm(0, 10, 0), 1e-9)


def test_intersection_is_inside_only_inside_both():
    i = SolidConstraint(shapes.Intersection(*pair()), 2.4 * MM)
    q = i.query(0.0, 0.0, 0.0)  # inside A, 5 mm outside B: the lens's nearest point is (5, 0)
    assert (q.zone, q.distance_m) == (3, pytest.approx(-5 * MM, abs=1e-9))
    assert close(q.boundary_point, mm(5, 0, 0), 1e-9) and close(q.normal, (-1, 0, 0), 1e-9)
    assert i.query(*mm(7.5, 0, 0)).zone == 1  # the lens's middle, 2.5 mm from both walls
    q = i.query(*mm(8.5, 0, 0))  # 1.5 mm from A's wall, 3.5 mm from B's
    assert (q.zone, q.distance_m) == (2, pytest.approx(1.5 * MM, abs=1e-9))
    assert close(q.normal, (1, 0, 0), 1e-9)
    # Past the lens's corner the projection goes onto A, then B, and so on: it ends on the lens's
    # edge near the corner (alternating projections, not the exact nearest point).
    q = i.query(*mm(7.5, 12, 0))
    assert q.zone == 3
    corner = (7.5, math.sqrt(100 - 7.5**2))
    assert close(q.boundary_point[:2], mm(*corner), 1e-4)
    assert abs(i.penetration_many(np.array([q.boundary_point]))[0]) < 1e-7
    assert -q.distance_m >= math.dist(mm(7.5, 12), mm(*corner)) - 1e-9  # never an underestimate here


def test_difference_makes_the_second_part_zone_three():
    d = SolidConstraint(shapes.difference(*pair()), 2 * MM)
    q = d.query(*mm(7.5, 0, 0))  # inside A and 2.5 mm inside B
    assert (q.zone, q.distance_m) == (3, pytest.approx(-2.5 * MM, abs=1e-9))
    assert close(q.boundary_point, mm(5, 0, 0), 1e-9) and close(q.normal, (1, 0, 0), 1e-9)
    assert d.query(*mm(-5, 0, 0)).zone == 1


def test_the_dome_of_figs_7_29_and_7_30():
    # A column of 20 mm radius, z 0–20 mm, less a hemisphere of 12 mm on its floor.
    d = SolidConstraint(solid_shape("difference", dome_parts(20 * MM, (0.0, 20 * MM), 12 * MM)), 2 * MM)
    q = d.query(*mm(0, 0, 11))  # 1 mm into the dome's top
    assert (q.zone, q.distance_m) == (3, pytest.approx(-1 * MM, abs=2e-6))
    assert close(q.normal, (0, 0, -1), 1e-12) and close(q.boundary_point, mm(0, 0, 12), 1e-12)
    q = d.query(*mm(0, 0, 13))
    assert (q.zone, q.distance_m) == (2, pytest.approx(1 * MM, abs=1e-12))
    q = d.query(*mm(15, 0, 1))  # 1 mm over the floor, 3 mm from the dome, 5 from the wall
    assert (q.zone, q.distance_m) == (2, pytest.approx(1 * MM, abs=1e-9))
    assert close(q.normal, (0, 0, -1), 1e-9)
    assert d.query(*mm(16, 0, 10)).zone == 1
    # In the slice 4 mm over the floor: the wall at 20 mm, the dome at √(144 − 16) mm.
    lines = {}
    for label, line in d.outline(4 * MM):
        lines.setdefault(label, []).append(np.hypot(line[:, 0], line[:, 1]) / MM)
    radii = sorted(float(np.mean(r)) for r in lines["zone II/III"])
    assert radii == pytest.approx([math.sqrt(128), 20.0], abs=1e-6)
    assert sorted(float(np.mean(r)) for r in lines["zone I/II"]) == pytest.approx([math.sqrt(14**2 - 16), 18.0], abs=1e-6)


@settings(max_examples=60, deadline=None)
@given(st.floats(-25, 25), st.floats(-25, 25), st.floats(-5, 25))
def test_a_solid_is_consistent_with_itself(x, y, z):
    """query, penetration_many and zones_many agree; the nearest point is on the boundary."""
    d = dome_solid()
    p = mm(x, y, z)
    q = d.query(*p)
    assert d.penetration_many(np.array([p]))[0] == pytest.approx(-q.distance_m, abs=1e-12)
    assert d.zones_many(np.array([p]))[0] == q.zone
    assert abs(d.penetration_many(np.array([q.radial_point]))[0]) < 1e-6
    assert abs(float(np.linalg.norm(q.normal)) - 1.0) < 1e-9
    if q.zone == 3:
        assert np.linalg.norm(np.subtract(p, q.boundary_point)) == pytest.approx(-q.distance_m, abs=1e-6)


SHAPES = {
    "column": shapes.column((0.001, 0.002), 0.015, -0.01, 0.01),
    "cone": shapes.cone((0, 0), -0.01, 0.01, 0.0, 0.02),
    "hemisphere down": shapes.hemisphere((0, 0, 0.002), 0.012, up=False),
    "ball": shapes.ball((0.003, 0, 0), 0.01),
    "union": shapes.Union(*pair()),
    "dome": solid_shape("difference", dome_parts(0.02, (0.0, 0.02), 0.012)),
}


@pytest.mark.parametrize("name", list(SHAPES))
@settings(max_examples=40, deadline=None)
@given(st.floats(-30, 30), st.floats(-30, 30), st.floats(-30, 30))
def test_the_one_point_path_agrees_with_the_vector_one(name, x, y, z):
    shape = SHAPES[name]
    phi, b, n = shape.evaluate(np.array([mm(x, y, z)]))
    one = shape.evaluate_one(*mm(x, y, z))
    assert one[0] == pytest.approx(float(phi[0]), abs=1e-12)
    assert close(one[1], b[0], 1e-9)  # at a rim either neighbouring edge may give the corner
    # Where two walls are equally near the paths may name different ones; either is right if φ
    # grows at unit rate along it.
    for normal in (one[2], n[0]):
        ahead = shape.evaluate(np.array([np.add(mm(x, y, z), 1e-7 * np.asarray(normal))]))[0][0]
        assert ahead - one[0] == pytest.approx(1e-7, abs=2e-8)


@functools.cache
def dome_solid():
    return SolidConstraint(solid_shape("difference", dome_parts(20 * MM, (0.0, 20 * MM), 12 * MM)), 2 * MM)


# Multi-intersection rows (5.1.1 note 1): a kidney whose notch's walls overhang its floor.

KIDNEY_MM = np.array([[-20, -6], [0, -8], [20, -6], [24, 8], [20, 22], [10, 26], [2, 24], [5, 12], [0, 10], [-5, 12], [-2, 24], [-10, 26], [-20, 22], [-24, 8]], dtype=float)


@functools.cache
def kidney():
    return ClosedVolume.prism(KIDNEY_MM * MM, (0.0, 0.0), 3 * MM, (-0.05, 0.05))


def test_rays_through_the_notch_get_three_crossings():
    t = kidney().slices[0][1]
    counts = [len(r) for r, _ in t.multi]
    assert set(counts) == {1, 3}
    assert counts[77] == 3 and counts[103] == 3 and counts[0] == 1 and counts[90] == 1
    # The ray at 77° leaves at the notch's floor, comes back in at its wall, leaves at the lobe.
    r, _ = t.crossings(math.radians(77))
    floor = distance_to_polyline(np.array([[r[0] * math.cos(math.radians(77)), r[0] * math.sin(math.radians(77))]]), t.outer_curve)
    assert floor[0] < 1e-6 and 0.009 < r[0] < 0.012 and r[1] < r[2] < 0.03


@settings(max_examples=150, deadline=None)
@given(st.floats(-28, 28), st.floats(-10, 30))
def test_multi_intersection_queries_match_brute_force(x, y):
    v = kidney()
    curve = v.slices[0][1].outer_curve
    p = np.array([[x * MM, y * MM]])
    d = float(distance_to_polyline(p, curve)[0])
    inside = bool(Path(curve).contains_point(p[0]))
    q = v.query(x * MM, y * MM, 0.0)
    if d > 5e-5:  # the table's rows are interpolated: within 50 µm of the curve either may do
        assert q.zone == (3 if not inside else (1 if d >= 3 * MM else 2))
        assert q.distance_m == pytest.approx(d if inside else -d, abs=1e-9)
    # The nearest boundary point is on the curve and as far as the brute-force distance.
    b = np.array(q.radial_point[:2])
    assert distance_to_polyline(b[None], curve)[0] < 1e-9
    assert float(np.hypot(*(p[0] - b))) == pytest.approx(d, abs=1e-9)
    if q.zone == 3:
        assert q.boundary_point[:2] == pytest.approx(tuple(b), abs=1e-12)
    assert v.zones_many(np.array([[x * MM, y * MM, 0.0]]))[0] == q.zone


def test_in_the_notch_the_nearest_point_is_not_on_the_ray():
    v = kidney()
    q = v.query(0.0, 0.0115, 0.0)  # in the notch, just above its floor: nearer the floor than the walls
    assert q.zone == 3
    assert q.boundary_point[0] == pytest.approx(0.0, abs=1e-4) and 0.009 < q.boundary_point[1] < 0.0115
    assert close(q.normal, (0, 1, 0), 0.05)
    q = v.query(0.0025, 0.02, 0.0)  # in the notch near its right wall: pushed back toward +x
    assert q.zone == 3 and q.normal[0] < -0.5 and q.boundary_point[0] > 0.0025


# The trajectory (5.1.2, 5.2.2, Fig. 7.24): a 40 mm straight groove, 4 mm wide.


def groove(**kw):
    return Trajectory([mm(-20, 0, 0), mm(20, 0, 0)], 4 * MM, 1.5 * MM, **kw)


@pytest.mark.parametrize(
    "p, zone, distance, desired, normal",
    [
        (mm(0, 0.3, 0), 1, 1.7, mm(0, 0, 0), (0, 1, 0)),
        (mm(5, -1, 0), 2, 1.0, mm(5, 0, 0), (0, -1, 0)),
        (mm(3, 2.5, 0), 3, -0.5, mm(3, 0, 0), (0, 1, 0)),
        (mm(25, 0, 0), 3, -3.0, mm(20, 0, 0), (1, 0, 0)),  # past the end: clamped to it
        (mm(-23, 4, 0), 3, -3.0, mm(-20, 0, 0), (-0.6, 0.8, 0)),  # past the start
    ],
)
def test_trajectory(p, zone, distance, desired, normal):
    q = groove().query(*p)
    assert q.zone == zone
    assert q.distance_m == pytest.approx(distance * MM, abs=1e-12)
    assert close(q.desired_point, desired, 1e-12)
    assert close(q.normal, normal, 1e-12)
    b = np.add(desired, 2 * MM * np.array(normal))
    assert close(q.radial_point, b, 1e-12)
    assert close(q.boundary_point, b if zone == 3 else p, 1e-12)


def test_the_length_limit_cuts_the_path():
    g = groove(length_limit_m=30 * MM)
    assert g.length_m == pytest.approx(30 * MM)
    assert close(g.query(*mm(15, 0, 0)).desired_point, mm(10, 0, 0), 1e-12)
    assert g.query(*mm(12.5, 0, 0)).zone == 3


def test_a_smooth_path_runs_through_its_ends():
    pts = [mm(0, 0, 0), mm(10, 10, 0), mm(20, 0, 0), mm(30, 5, 0)]
    t = Trajectory(pts, 4 * MM, 1 * MM)
    assert close(t.path[0], pts[0], 1e-15) and close(t.path[-1], pts[-1], 1e-15)
    assert len(t.path) > 20
    assert close(t.query(*mm(-3, 0, 0)).desired_point, pts[0], 1e-12)
    assert close(t.query(*mm(33, 5, 0)).desired_point, pts[-1], 1e-12)
    assert Trajectory(pts, 4 * MM, 1 * MM, smooth=False).path.shape == (4, 3)


def test_the_groove_outline_is_a_stadium():
    lines = dict(groove().outline(0.0))
    wall = lines["zone II/III"]
    d = distance_to_polyline(wall, np.array([mm(-20, 0), mm(20, 0)]))
    assert close(d, 2 * MM, 1e-9)
    assert close(wall[0], wall[-1], 0.0)
    assert groove().outline(3 * MM) == []  # above the groove


# The point constraint (2.5): position control within a capture radius.


def test_point_capture():
    c = PointConstraint(mm(10, 20, 0), 1 * MM, 2 * MM, 30 * MM)
    q = c.query(*mm(10.5, 20, 0))
    assert q.zone == 3 and q.desired_point == pytest.approx(mm(10, 20, 0))
    assert q.distance_m == pytest.approx(-0.5 * MM) and close(q.normal, (-1, 0, 0))
    q = c.query(*mm(10, 22, 0))
    assert (q.zone, q.desired_point) == (2, None) and q.depth == pytest.approx(0.5)
    q = c.query(*mm(10, 30, 0))
    assert (q.zone, q.desired_point) == (1, None) and q.radial_point == pytest.approx(mm(10, 30, 0))


# The frame (note 3): a rigid placement round-trips.


@settings(max_examples=40, deadline=None)
@given(st.floats(-30, 30), st.floats(-30, 30), st.floats(-30, 30))
def test_a_placed_constraint_answers_in_the_base_frame(x, y, z):
    inner = SolidConstraint(shapes.cone((0, 0), -10 * MM, 10 * MM, 5 * MM, 15 * MM), 2 * MM)
    r = rotation_matrix(math.radians(10), math.radians(-20), math.radians(35))
    o = np.array(mm(130, 157, 5))
    placed = Placed(inner, o, r)
    local = np.array(mm(x, y, z))
    world = r @ local + o
    back = placed.to_local(world)[0]
    assert close(back, local, 1e-15)
    a, b = inner.query(*back), placed.query(*world)
    assert (b.zone, b.distance_m) == (a.zone, pytest.approx(a.distance_m, abs=1e-12))
    assert close(b.normal, r @ np.array(a.normal), 1e-12)
    assert close(b.radial_point, r @ np.array(a.radial_point) + o, 1e-12)
    assert placed.penetration_many(world[None])[0] == pytest.approx(-a.distance_m, abs=1e-12)


def test_an_upright_placement_turns_the_outline():
    inner = groove()
    placed = Placed(inner, mm(100, 50, 3), rotation_matrix(0, 0, math.pi / 2))
    (label, line), _ = placed.outline(3 * MM)
    assert label == "zone II/III"
    assert np.ptp(line[:, 1]) == pytest.approx(44 * MM, abs=1e-9)  # the groove now runs along y
    assert np.ptp(line[:, 0]) == pytest.approx(4 * MM, abs=1e-9)
    assert placed.monitor_region()["centre_m"] == pytest.approx(mm(100, 50))


def test_a_tilted_placement_still_has_an_outline():
    inner = SolidConstraint(shapes.column((0, 0), 10 * MM, -10 * MM, 10 * MM), 2 * MM)
    placed = Placed(inner, (0, 0, 0), rotation_matrix(math.radians(30), 0, 0))
    walls = [line for label, line in placed.outline(0.0) if label == "zone II/III"]
    assert walls
    for line in walls:
        pen = placed.penetration_many(np.column_stack((line, np.zeros(len(line)))))
        assert np.max(np.abs(pen)) < 1e-4  # marching squares, linear in each cell


# Slices along z (note 2).


def test_penetration_and_outline_follow_the_slices():
    small = PolarTable.from_points(_circle_points(0.020), (0, 0), 0.005)
    large = PolarTable.from_points(_circle_points(0.030), (0, 0), 0.005)
    v = ClosedVolume([(-0.01, small), (0.01, large)], 0.005)
    # Half-way up the signed distances blend: 0.5 × 6 mm + 0.5 × (−4 mm).
    assert v.penetration_many(np.array([[0.026, 0.0, 0.0]]))[0] == pytest.approx(0.001, abs=2e-6)
    assert v.zones_many(np.array([[0.024, 0.0, 0.0], [0.026, 0.0, 0.0]])).tolist() == [2, 3]
    lines = dict(v.outline(0.0))
    assert np.hypot(*lines["zone II/III"].T) == pytest.approx(0.025, abs=1e-5)
    assert np.hypot(*lines["zone I/II"].T) == pytest.approx(0.020, abs=1e-5)
    assert "zone I/II" not in dict(v.outline(-0.008))  # within D of the floor: all zone II
    assert v.outline(0.02) == []
    assert v.monitor_region() == {"centre_m": [0.0, 0.0], "radius_m": pytest.approx(0.030, abs=1e-6), "z_min_m": -0.01, "z_max_m": 0.01}


# Refusals: each names the problem and the fix.


def test_a_curve_that_crosses_itself_is_refused():
    figure_eight = np.array([[-20, -10], [0, 0], [20, 10], [20, -10], [0, 0], [-20, 10], [-25, 0]], dtype=float) * MM
    with pytest.raises(GeometryError, match=r"crosses itself near .* mm; reorder the points"):
        PolarTable.from_points(figure_eight, (-0.015, 0.0), 0.002)


def test_a_multi_intersection_curve_too_thin_for_zone_two_is_refused():
    with pytest.raises(GeometryError, match="wider than the region allows; make zone II narrower"):
        PolarTable.from_points(KIDNEY_MM * MM, (0.0, 0.0), 0.02)


@pytest.mark.parametrize(
    "build, message",
    [
        (lambda: SolidConstraint(shapes.column((0, 0), 3 * MM, -0.01, 0.01), 5 * MM), "wider than the region allows"),
        (lambda: SolidConstraint(shapes.Intersection(shapes.column((0, 0), 0.01, -0.01, 0.01), shapes.column((0.05, 0), 0.01, -0.01, 0.01)), 1 * MM), "region is empty"),
        (lambda: SolidConstraint(shapes.Complement(shapes.column((0, 0), 0.01, -0.01, 0.01)), 1 * MM), "unbounded"),
        (lambda: Trajectory([mm(0, 0, 0)], 4 * MM, 1 * MM), "at least 2"),
        (lambda: Trajectory([mm(0, 0, 0), mm(0, 0, 0)], 4 * MM, 1 * MM), "all coincide"),
        (lambda: Trajectory([mm(0, 0, 0), mm(9, 0, 0)], 4 * MM, 3 * MM), "wider than half the groove"),
        (lambda: Trajectory([mm(0, 0, 0), mm(9, 0, 0)], 4 * MM, 1 * MM, length_limit_m=-1.0), "length limit"),
        (lambda: PointConstraint(mm(0, 0, 0), 1 * MM, 2 * MM, 2 * MM), "free radius"),
        (lambda: ClosedVolume.prism(_circle_points(0.02), (0, 0), 0.005, (0.0, 0.008)), "two zone II widths"),
    ],
)
def test_bad_geometry_is_refused_by_name(build, message):
    with pytest.raises(GeometryError, match=message):
        build()


# The protocol, for every type.


def every_type():
    return {
        "closed-volume": ClosedVolume.prism(_circle_points(0.02), (0, 0), 0.005, (-0.02, 0.02)),
        "multi": kidney(),
        "solid": dome_solid(),
        "trajectory": groove(),
        "point": PointConstraint((0, 0, 0), 1 * MM, 2 * MM, 30 * MM),
        "placed": Placed(groove(), mm(1, 2, 0), rotation_matrix(0, 0, 0.3)),
    }


@pytest.mark.parametrize("name", list(every_type()))
def test_every_type_meets_the_protocol(name):
    c = every_type()[name]
    reg = c.monitor_region()
    assert set(reg) == {"centre_m", "radius_m", "z_min_m", "z_max_m"} and reg["radius_m"] > 0 and reg["z_max_m"] > reg["z_min_m"]
    z = 0.5 * (reg["z_min_m"] + reg["z_max_m"]) if name != "solid" else 0.004
    lines = c.outline(z)
    assert lines and {label for label, _ in lines} <= {"zone II/III", "zone I/II"}
    for label, line in lines:
        assert isinstance(line, np.ndarray) and line.ndim == 2 and line.shape[1] == 2 and line.dtype == float
        pen = c.penetration_many(np.column_stack((line, np.full(len(line), z))))
        target = 0.0 if label == "zone II/III" else -c.zone2_width_m
        assert np.max(np.abs(pen - target)) < 5e-5, label
        assert np.all(np.hypot(line[:, 0] - reg["centre_m"][0], line[:, 1] - reg["centre_m"][1]) <= reg["radius_m"] + 1e-9)
    rng = np.random.default_rng(3)
    pts = np.column_stack((rng.uniform(-1, 1, (40, 2)) * reg["radius_m"] * 1.2 + reg["centre_m"], np.full(40, z)))
    zones = c.zones_many(pts)
    assert zones.tolist() == [c.query(*p).zone for p in pts]
    assert set(zones.tolist()) <= {1, 2, 3}


@functools.cache
def curved_groove():
    return Trajectory([mm(0, 0, 0), mm(10, 10, 0), mm(20, 0, 0), mm(30, 5, 2)], 4 * MM, 1 * MM)


@settings(max_examples=80, deadline=None)
@given(st.floats(-15, 45), st.floats(-15, 20), st.floats(-5, 5))
def test_the_trajectory_aims_at_the_nearest_path_point(x, y, z):
    """Against brute force: the path resampled finely, the nearest sample."""
    t = curved_groove()
    p = np.array(mm(x, y, z))
    fine = np.vstack([a + np.linspace(0, 1, 40)[:, None] * (b - a) for a, b in zip(t.path[:-1], t.path[1:], strict=True)])
    k = int(np.argmin(np.linalg.norm(fine - p, axis=1)))
    q = t.query(*p)
    assert np.linalg.norm(p - np.array(q.desired_point)) <= np.linalg.norm(p - fine[k]) + 1e-12
    assert np.linalg.norm(np.array(q.desired_point) - fine[k]) < 0.5 * MM  # the same stretch of path
    d = float(np.linalg.norm(p - np.array(q.desired_point)))
    assert q.distance_m == pytest.approx(2 * MM - d, abs=1e-12)
    assert q.zone == (3 if d >= 2 * MM else (2 if d > 1 * MM else 1))
    assert t.zones_many(p[None])[0] == q.zone
