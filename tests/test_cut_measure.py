"""The cut against the plan, on hand-built grids whose answer is known: a foam block, a column
constraint whose exact distance is known in closed form, and cuts made voxel by voxel from
that formula (the plan exactly, past it by a margin, or part of it)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from knee_ctl.constraint.spec import build_from_spec
from knee_ctl.run_folder.cut import Compensation, Grid, measure_cut

X0, Y0 = 0.13, 0.157
RADIUS, FLOOR, CEILING = 5e-3, -3e-3, 25e-3


def column():
    return build_from_spec(
        {
            "type": "solid",
            "op": "union",
            "parts": [{"kind": "column", "offset_m": [0.0, 0.0, 0.0], "radius_m": RADIUS, "z_range_m": [FLOOR, CEILING]}],
            "zone2_width_m": 1e-3,
            "frame": {"origin_m": [X0, Y0, 0.0], "rotation_deg": [0.0, 0.0, 0.0]},
        }
    )


def block(h: float) -> Grid:
    """A foam block about 20 × 20 × 8 mm about the column, its top near z = 0, its voxels off
    the column's round numbers (no voxel centre lies exactly on the plan's surface)."""
    n = (round(20e-3 / h), round(20e-3 / h), round(8e-3 / h))
    return Grid(np.ones(n, dtype=np.uint8), np.array([X0 - 10e-3 + 0.031e-3, Y0 - 10e-3 + 0.047e-3, -8e-3 + 0.061e-3]), h)


def past_plan(g: Grid, comp: Compensation) -> np.ndarray:
    """The exact distance past the plan at every voxel centre (the column grown by the cutter)."""
    idx = np.stack(np.meshgrid(*(np.arange(n) for n in g.materials.shape), indexing="ij"), axis=-1).astype(float)
    p = g.origin_m + (idx + 0.5) * g.voxel_m
    rho = np.hypot(p[..., 0] - X0, p[..., 1] - Y0)
    below = np.maximum(FLOOR - p[..., 2], 0.0)
    if comp.kind == "ball":  # C grown by R: its distance less R
        return np.hypot(np.maximum(rho - RADIUS, 0.0), below) - comp.radius_m
    return np.hypot(np.maximum(rho - RADIUS - comp.radius_m, 0.0), below)  # end mill: R sideways, nothing below


def cut(g: Grid, where: np.ndarray) -> Grid:
    m = g.materials.copy()
    m[where] = 0
    return Grid(m, g.origin_m, g.voxel_m)


#: The lattice's (0.4 mm) trilinear interpolation of the distance where it bends, at the plan's edges, mm.
LATTICE_ERROR_MM = 0.07

COMPENSATIONS = [Compensation("end-mill", 2.5e-3, 13e-3), Compensation("ball", 1.5e-3)]


@pytest.mark.parametrize("comp", COMPENSATIONS, ids=lambda c: c.kind)
def test_a_cut_that_is_the_plan_reads_as_it(comp):
    g = block(0.2e-3)
    d = past_plan(g, comp)
    out = measure_cut(g, cut(g, d <= 0.0), column(), comp)
    exact_mm3 = float(np.sum(d <= 0.0)) * 0.2**3
    print(comp.kind, out)
    assert out["removed_mm3"] == pytest.approx(exact_mm3, rel=1e-9)
    # The plan's region is found voxel by voxel within a voxel at its surface.
    assert out["planned_mm3"] == pytest.approx(exact_mm3, rel=0.02)
    assert out["coverage"] > 0.98 and out["undercut_mm3"] < 0.02 * exact_mm3 and out["overcut_mm3"] < 0.02 * exact_mm3
    # The surface lies on the plan to the voxels' half-width (0.1 mm), and the lattice's
    # interpolation at the plan's edges (LATTICE_ERROR_MM).
    assert out["overcut_max_mm"] <= 0.1 + LATTICE_ERROR_MM and out["overcut_rms_mm"] < 0.1


@pytest.mark.parametrize("comp", COMPENSATIONS, ids=lambda c: c.kind)
def test_a_cut_past_the_plan_by_half_a_millimetre_reads_it(comp):
    g = block(0.2e-3)
    d = past_plan(g, comp)
    out = measure_cut(g, cut(g, d <= 0.5e-3), column(), comp)
    over_mm3 = float(np.sum((d > 0.0) & (d <= 0.5e-3))) * 0.2**3
    print(comp.kind, out)
    assert out["overcut_mm3"] == pytest.approx(over_mm3, rel=0.05)
    assert out["coverage"] > 0.98
    # Every face of the cut surface lies 0.5 mm past the plan, to half a voxel.
    assert 0.5 - LATTICE_ERROR_MM <= out["overcut_max_mm"] <= 0.6 + LATTICE_ERROR_MM
    assert 0.4 <= out["overcut_p95_mm"] <= 0.62 and 0.4 <= out["overcut_rms_mm"] <= 0.6


def test_a_cut_that_stops_short_is_under_cut_and_not_over():
    comp = COMPENSATIONS[0]
    g = block(0.2e-3)
    d = past_plan(g, comp)
    z = g.origin_m[2] + (np.arange(g.materials.shape[2]) + 0.5) * g.voxel_m
    shallow = (d <= 0.0) & (z[None, None, :] > -1.5e-3)
    out = measure_cut(g, cut(g, shallow), column(), comp)
    planned = float(np.sum(d <= 0.0)) * 0.2**3
    print(out)
    assert out["coverage"] == pytest.approx(float(np.sum(shallow)) / np.sum(d <= 0.0), abs=0.02)
    assert out["undercut_mm3"] == pytest.approx(planned - float(np.sum(shallow)) * 0.2**3, rel=0.03)
    assert out["overcut_mm3"] < 0.02 * planned and out["overcut_max_mm"] <= 0.1 + LATTICE_ERROR_MM


def test_nothing_cut_reads_nothing_removed_and_the_whole_plan_left():
    comp = COMPENSATIONS[1]
    g = block(0.4e-3)
    out = measure_cut(g, g, column(), comp)
    assert out["removed_mm3"] == 0.0 and out["coverage"] == 0.0 and out["overcut_max_mm"] == 0.0
    assert out["undercut_mm3"] == out["planned_mm3"] > 0


@settings(max_examples=8, deadline=None)
@given(margin_mm=st.floats(0.2, 1.2), voxel_mm=st.sampled_from([0.2, 0.25, 0.4]))
def test_the_over_cut_found_is_the_margin_cut_past_the_plan(margin_mm, voxel_mm):
    """Whatever the margin and the voxel size: the deepest face past the plan is the margin, to
    half a voxel and the lattice's interpolation."""
    comp = COMPENSATIONS[0]
    g = block(voxel_mm * 1e-3)
    d = past_plan(g, comp)
    out = measure_cut(g, cut(g, d <= margin_mm * 1e-3), column(), comp)
    half = voxel_mm / 2
    assert margin_mm - half - LATTICE_ERROR_MM <= out["overcut_max_mm"] <= margin_mm + half + LATTICE_ERROR_MM, out


@pytest.mark.parametrize("plan", ["centre", "surface"])
def test_a_lockstep_run_keeps_its_workpiece_and_summarises_its_cut(tmp_path, plan):
    """knee-ctl sim with the material model: workpiece.npz at the start and the end, and the
    summary's cut from it. The default scenario's hand pushes the cutter out toward the 20 mm
    circle, through a foam block beside the start whose top lies 1 mm above the cutter's point."""
    from knee_ctl.config.scenario import load
    from knee_ctl.processes.lockstep import run_sim
    from knee_ctl.run_folder.workpiece import FILE_NAME, read_workpiece

    block = {"kind": "block", "size_mm": [20.0, 40.0, 5.0], "position_mm": [148.0, 157.0, 1.0]}
    column = {"type": "column", "radius_mm": 20.0, "zone2_width_mm": 10.0, "z_range_mm": [-25.0, 25.0]}
    resolved = load(None, {"cutting": {"model": "material", "workpiece": block, "plan": plan}, "constraint": column})
    summary = run_sim(resolved, 1.5, tmp_path)
    cut = summary["cut"]
    initial, final, stats = read_workpiece(tmp_path / FILE_NAME)
    removed = int(np.sum((initial.materials != 0) & (final.materials == 0)))
    print(cut)
    assert removed > 0 and cut["removed_mm3"] == pytest.approx(removed * (initial.voxel_m * 1e3) ** 3, rel=1e-6)
    assert cut["removed_mm3"] == pytest.approx(stats["removed_m3"] * 1e9, rel=1e-9)
    assert cut["peak_cutting_force_n"] >= cut["mean_cutting_force_n"] > 0 and cut["cutting_time_s"] > 0
    # The cut lies past the plan by as much as the cutter's centre went past the constraint,
    # to the voxels' half-width and the lattice's error.
    assert cut["overcut_max_mm"] <= summary["max_penetration_mm"] + 0.1 + LATTICE_ERROR_MM and cut["planned_mm3"] > cut["removed_mm3"]
    assert cut["measure"]["plan"] == plan and cut["measure"]["compensation"] == ("end-mill" if plan == "centre" else "none")
