"""The index that measures penetration over a whole run (constraint/nearest.py) against the
pairwise brute force it replaces (``nearest_on_segments``, every point against every segment):
the same distances on random chains, open and closed, in 2 and 3 dimensions, and the same
penetration for every constraint type that uses it, with the brute force swapped in."""

import functools
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from knee_ctl.constraint import ClosedVolume, GeometryError, Placed, PolarTable, Trajectory
from knee_ctl.constraint.base import rotation_matrix
from knee_ctl.constraint.nearest import SegmentChain
from knee_ctl.constraint.polar_table import nearest_on_segments

MM = 1e-3
#: What the run's figures need is 1 µm; the index gives the brute force's own bits.
TOL_M = 1e-12


class BruteChain:
    """The reference: every point against every segment, as the measure was before the index."""

    def __init__(self, vertices: np.ndarray, closed: bool):
        self.a = vertices if closed else vertices[:-1]
        self.ab = (np.roll(vertices, -1, axis=0) - vertices) if closed else np.diff(vertices, axis=0)

    def nearest(self, p):
        return nearest_on_segments(np.asarray(p, dtype=float), self.a, self.ab)


def _points(draw, vertices: np.ndarray, n: int) -> np.ndarray:
    """Points to measure: through the chain's box and beyond it, near its vertices, on them."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    span = float(np.max(hi - lo)) or 1e-3
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    far = rng.uniform(lo - span, hi + span, (n, vertices.shape[1]))
    near = vertices[rng.integers(0, len(vertices), n)] + rng.normal(0.0, span * 10.0 ** rng.uniform(-6, -1, (n, 1)), (n, vertices.shape[1]))
    on = vertices[rng.integers(0, len(vertices), 4)]
    return np.vstack((far, near, on, (lo + hi) / 2))


@st.composite
def chains(draw):
    """A chain: a random walk, a wavy closed curve sampled densely, or a zigzag of long and
    short segments; 2 or 3 dimensions, open or closed."""
    dim = draw(st.sampled_from((2, 3)))
    kind = draw(st.sampled_from(("walk", "wavy", "zigzag")))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    m = draw(st.integers(2, 3000))
    if kind == "walk":
        v = np.cumsum(rng.normal(0.0, 1e-3, (m, dim)) * rng.uniform(0.01, 3.0, (m, 1)), axis=0)
    elif kind == "wavy":
        a = np.linspace(0.0, 2 * math.pi, m, endpoint=False)
        r = 0.02 * (1 + draw(st.floats(0.0, 0.4)) * np.sin(draw(st.integers(1, 9)) * a))
        v = np.column_stack((r * np.cos(a), r * np.sin(a), *([0.003 * np.sin(3 * a)] if dim == 3 else [])))
    else:
        v = np.zeros((m, dim))
        v[:, 0] = np.arange(m) * 1e-4
        v[1::2, 1] = rng.choice([1e-6, 1e-2], size=len(v[1::2]))
    v = v[np.concatenate(([True], np.linalg.norm(np.diff(v, axis=0), axis=1) > 1e-12))]
    if len(v) < 2:
        v = np.vstack((v[:1], v[:1] + 1e-3))
    return v, draw(st.booleans()) and len(v) >= 3


@pytest.mark.slow
@settings(max_examples=120, deadline=None)
@given(chains(), st.data())
def test_the_index_finds_the_brute_forces_distance(chain, data):
    v, closed = chain
    p = _points(data.draw, v, 200)
    foot, dist, seg = SegmentChain(v, closed).nearest(p)
    _, ref_dist, _ = BruteChain(v, closed).nearest(p)
    assert np.max(np.abs(dist - ref_dist)) <= TOL_M
    # Where two segments are equally near either may be named: its foot is as far.
    assert np.allclose(np.linalg.norm(p - foot, axis=1), ref_dist, atol=TOL_M, rtol=0)
    a = v if closed else v[:-1]
    ab = (np.roll(v, -1, axis=0) - v) if closed else np.diff(v, axis=0)
    t = np.clip(np.sum((p - a[seg]) * ab[seg], axis=1) / np.sum(ab[seg] ** 2, axis=1), 0, 1)
    assert np.allclose(a[seg] + t[:, None] * ab[seg], foot, atol=TOL_M, rtol=0), "the foot is on the segment named"


def test_a_point_equally_far_from_every_segment():
    # The centre of a finely sampled circle: no run can be set aside; every segment is tried.
    a = np.linspace(0.0, 2 * math.pi, 20_000, endpoint=False)
    v = 0.02 * np.column_stack((np.cos(a), np.sin(a)))
    p = np.array([[0.0, 0.0], [1e-9, -2e-9], [0.03, 0.0]])
    assert np.array_equal(SegmentChain(v, True).nearest(p)[1], BruteChain(v, True).nearest(p)[1])


def _with_brute(v: ClosedVolume) -> ClosedVolume:
    """The same volume, its tables copied (a table shared between slices stays shared) with
    the brute force in place of their index."""
    copies: dict[int, PolarTable] = {}
    for _, t in v.slices:
        if id(t) not in copies:
            c = copies[id(t)] = PolarTable(t.centre, t.r_inner, t.r_outer, t.beta, t.outer_curve, t.inner_curve, t.multi)
            c.__dict__["chain"] = BruteChain(t.outer_curve, closed=True)
    return ClosedVolume([(z, copies[id(t)]) for z, t in v.slices], v.zone2_width_m)


@st.composite
def star_points(draw):
    n = draw(st.integers(4, 80))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    a = (np.arange(n) + rng.uniform(-0.3, 0.3, n)) * 2 * math.pi / n
    r = rng.uniform(15.0, 25.0, n)
    return np.column_stack((np.multiply(r, np.cos(a)), np.multiply(r, np.sin(a)))) * MM


KIDNEY_MM = np.array([[-20, -6], [0, -8], [20, -6], [24, 8], [20, 22], [10, 26], [2, 24], [5, 12], [0, 10], [-5, 12], [-2, 24], [-10, 26], [-20, 22], [-24, 8]], dtype=float)


@functools.cache
def _kidney_table():
    return PolarTable.from_points(KIDNEY_MM * MM, (0.0, 0.0), 3 * MM)


def _volume_points(data, reach_m: float, z: tuple[float, float]) -> np.ndarray:
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    xy = rng.uniform(-reach_m, reach_m, (300, 2))
    return np.column_stack((xy, rng.uniform(z[0] - 0.01, z[1] + 0.01, 300)))


@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(star_points(), st.data())
def test_a_closed_volume_measures_as_the_brute_force(points, data):
    """Single-crossing tables (the circle's and points' kind), several slices between which the
    distance is blended, and a multi-intersection table (5.1.1 note 1)."""
    pts = _volume_points(data, 0.03, (-0.02, 0.02))
    try:
        whole = PolarTable.from_points(points, (0.0, 0.0), 2 * MM)
        shrunk = PolarTable.from_points(points * 0.8, (0.0, 0.0), 2 * MM)
    except GeometryError:  # a bend too tight for zone II: not a volume to measure
        assume(False)
    volumes = {
        "prism": ClosedVolume([(-0.02, whole), (0.02, whole)], 2 * MM),
        "slices": ClosedVolume([(-0.02, shrunk), (0.0, whole), (0.02, shrunk)], 2 * MM),
        "kidney": ClosedVolume([(-0.02, _kidney_table()), (0.02, _kidney_table())], 3 * MM),
    }
    for name, fast in volumes.items():
        slow = _with_brute(fast)
        np.testing.assert_allclose(fast.penetration_many(pts), slow.penetration_many(pts), atol=TOL_M, rtol=0, err_msg=name)
        np.testing.assert_array_equal(fast.zones_many(pts), slow.zones_many(pts), err_msg=name)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-5, 5)), min_size=2, max_size=40, unique=True), st.booleans(), st.data())
def test_a_trajectory_and_a_placed_constraint_measure_as_the_brute_force(path_mm, smooth, data):
    path = np.array(path_mm) * MM
    if np.max(np.linalg.norm(path - path[0], axis=1)) < 1e-3:
        path = np.vstack((path[:1], path[:1] + np.array([0.001, 0.0, 0.0])))
    fast = Trajectory(path, 6 * MM, 1 * MM, smooth=smooth)
    slow = Trajectory(path, 6 * MM, 1 * MM, smooth=smooth)
    slow.__dict__["chain"] = BruteChain(slow.path, closed=False)
    pts = _volume_points(data, 0.03, (-0.01, 0.01))
    np.testing.assert_allclose(fast.penetration_many(pts), slow.penetration_many(pts), atol=TOL_M, rtol=0)
    turn = rotation_matrix(0.3, -0.2, 1.1)
    np.testing.assert_allclose(Placed(fast, (0.01, 0.0, 0.02), turn).penetration_many(pts), Placed(slow, (0.01, 0.0, 0.02), turn).penetration_many(pts), atol=TOL_M, rtol=0)


def test_the_index_is_built_once_per_table():
    table = PolarTable.from_points(KIDNEY_MM * MM, (0.0, 0.0), 3 * MM)
    v = ClosedVolume([(-0.02, table), (0.02, table)], 3 * MM)
    v.penetration_many(np.zeros((3, 3)))
    assert table.chain is table.chain and isinstance(table.chain, SegmentChain)


@pytest.mark.parametrize("n", [0, 1])
def test_no_points_and_one(n):
    table = _kidney_table()
    v = ClosedVolume([(-0.02, table), (0.02, table)], 3 * MM)
    assert v.penetration_many(np.zeros((n, 3))).shape == (n,)


def test_a_repeated_vertex_is_no_segment():
    v = np.array([[0.0, 0.0], [0.01, 0.0], [0.01, 0.0], [0.01, 0.01], [0.0, 0.01], [0.0, 0.0]])
    p = np.random.default_rng(3).uniform(-0.02, 0.03, (50, 2))
    distinct = v[[0, 1, 3, 4]]
    assert np.array_equal(SegmentChain(v, True).nearest(p)[1], BruteChain(distinct, True).nearest(p)[1])
    assert np.array_equal(SegmentChain(v, False).nearest(p)[1], BruteChain(v[[0, 1, 3, 4, 5]], False).nearest(p)[1])
