"""The cut's measure in bounded time against the same measure made exactly: the constraint's
distance evaluated at every lattice node (no Lipschitz bounds), at the voxels' own spacing.
Small grids, every constraint type the cut is measured against, both compensations; and a
closed volume's distance, measured once per column, as it is point by point."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from knee_ctl.constraint.closed_volume import ClosedVolume
from knee_ctl.constraint.spec import build_from_spec
from knee_ctl.run_folder import cut as cut_module
from knee_ctl.run_folder.cut import Compensation, Grid, lattice_for, measure_cut

X0, Y0 = 0.13, 0.157
FRAME = {"origin_m": [X0, Y0, 0.0], "rotation_deg": [0.0, 0.0, 0.0]}


def _circle(radius: float, n: int = 90) -> np.ndarray:
    a = np.arange(n) * 2 * math.pi / n
    return np.column_stack((X0 + radius * np.cos(a), Y0 + radius * np.sin(a)))


SPECS = {
    "solid": {"type": "solid", "op": "union", "parts": [{"kind": "column", "offset_m": [0.0, 0.0, 0.0], "radius_m": 3e-3, "z_range_m": [-2e-3, 0.02]}], "zone2_width_m": 1e-3, "frame": FRAME},
    "trajectory": {
        "type": "trajectory",
        "shape": "trajectory",
        "centre_m": [X0, Y0],
        "path_m": [[-3e-3, 0.0, 0.0], [3e-3, 1e-3, 0.0]],
        "width_m": 0.8e-3,
        "length_limit_m": 0.0063,
        "smooth": False,
        "zone2_width_m": 0.3e-3,
        "delta_r_m": 1e-4,
        "frame": FRAME,
    },
}


def constraint_of(kind: str):
    if kind == "closed-volume":  # a prism of a 90-gon, as the thesis's circle is built
        return ClosedVolume.prism(_circle(3e-3), [X0, Y0], 1e-3, [-2e-3, 0.02]), {"type": "closed-volume"}
    return build_from_spec(SPECS[kind]), SPECS[kind]


def exact(initial: Grid, final: Grid, constraint, comp: Compensation) -> dict:
    """The measure with the distance exact at every node, at the voxels' spacing."""

    def everywhere(self, constraint, band, keep, field=None, done=None):
        idx = np.indices(self.shape).reshape(3, -1).T.astype(float)
        self.evaluations += len(idx)
        return constraint.penetration_many(self.nodes(idx)).reshape(self.shape), np.ones(self.shape, dtype=bool)

    original = cut_module._Lattice.evaluate
    cut_module._Lattice.evaluate = everywhere  # type: ignore[method-assign]
    try:
        return measure_cut(initial, final, constraint, comp, initial.voxel_m)
    finally:
        cut_module._Lattice.evaluate = original  # type: ignore[method-assign]


def block(h: float) -> Grid:
    n = (round(14e-3 / h), round(12e-3 / h), round(5e-3 / h))
    return Grid(np.ones(n, dtype=np.uint8), np.array([X0 - 7e-3 + 0.031e-3, Y0 - 6e-3 + 0.047e-3, -4e-3 + 0.061e-3]), h)


def carve(g: Grid, centre: tuple[float, float], radius: float, depth: float, length: float) -> Grid:
    """A slot cut voxel by voxel: a stadium of `radius` about a segment of `length` along x from
    `centre`, from the top down to z = −depth."""
    x, y, z = (g.origin_m[a] + (np.arange(n) + 0.5) * g.voxel_m for a, n in enumerate(g.materials.shape))
    along = np.clip(x[:, None, None] - centre[0], 0.0, length)
    where = (np.hypot(x[:, None, None] - centre[0] - along, y[None, :, None] - centre[1]) <= radius) & (z[None, None, :] >= -depth)
    m = g.materials.copy()
    m[np.broadcast_to(where, m.shape)] = 0
    return Grid(m, g.origin_m, g.voxel_m)


KINDS = ("solid", "trajectory", "closed-volume")
COMPENSATIONS = (Compensation("end-mill", 1.5e-3, 4e-3), Compensation("ball", 1.0e-3))


def _compare(fast: dict, ref: dict, h: float) -> None:
    voxel_mm3 = (h * 1e3) ** 3
    assert fast["removed_mm3"] == ref["removed_mm3"]
    assert fast["cut_surface_mm2"] == ref["cut_surface_mm2"]
    # The region A: the lattice (2 voxels at most) interpolated against exact at every voxel
    # moves its surface by less than a voxel: within 5 % of the planned volume, or a few voxels.
    for k in ("planned_mm3", "overcut_mm3", "undercut_mm3"):
        assert abs(fast[k] - ref[k]) <= 0.05 * ref["planned_mm3"] + 4 * voxel_mm3, k
    # The distance past the plan: the lattice's interpolation where it bends, 0.07 mm.
    for k in ("overcut_max_mm", "overcut_rms_mm", "overcut_p95_mm"):
        assert abs(fast[k] - ref[k]) <= 0.07, k


@pytest.mark.parametrize("comp", COMPENSATIONS, ids=lambda c: c.kind)
@pytest.mark.parametrize("kind", KINDS)
def test_the_fast_measure_reads_as_the_exact_one(kind, comp):
    g = block(0.2e-3)
    con, spec = constraint_of(kind)
    final = carve(g, (X0 - 3e-3, Y0 + 0.4e-3), 4.2e-3, 2.5e-3, 6e-3)
    fast = measure_cut(g, final, con, comp, lattice_for(spec))
    ref = exact(g, final, con, comp)
    print(kind, comp.kind, {k: (fast[k], ref[k]) for k in ("planned_mm3", "undercut_mm3", "overcut_mm3", "overcut_max_mm", "overcut_rms_mm")})
    assert fast["measure"]["distance_evaluations"] < ref["measure"]["distance_evaluations"]
    _compare(fast, ref, g.voxel_m)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    kind=st.sampled_from(KINDS),
    comp=st.sampled_from(COMPENSATIONS),
    h=st.sampled_from([0.25e-3, 0.4e-3]),
    dx=st.floats(-4e-3, 1e-3),
    dy=st.floats(-1.5e-3, 1.5e-3),
    radius=st.floats(1e-3, 5e-3),
    depth=st.floats(0.0, 3.5e-3),
    length=st.floats(0.0, 6e-3),
)
def test_the_fast_measure_reads_as_the_exact_one_on_any_slot(kind, comp, h, dx, dy, radius, depth, length):
    g = block(h)
    con, spec = constraint_of(kind)
    final = carve(g, (X0 + dx, Y0 + dy), radius, depth, length)
    _compare(measure_cut(g, final, con, comp, lattice_for(spec)), exact(g, final, con, comp), h)


@pytest.mark.slow
@settings(max_examples=20, deadline=None)
@given(xy=st.lists(st.tuples(st.floats(-6e-3, 6e-3), st.floats(-6e-3, 6e-3)), min_size=1, max_size=12), layers=st.integers(1, 40))
def test_a_closed_volume_measures_a_column_once_as_it_measures_each_point(xy, layers):
    con, _ = constraint_of("closed-volume")
    p = np.array([(X0 + x, Y0 + y, z) for x, y in xy for z in np.linspace(-3e-3, 0.021, layers)])
    one_by_one = np.concatenate([con.penetration_many(q[None, :]) for q in p])
    assert np.array_equal(con.penetration_many(p), one_by_one)
