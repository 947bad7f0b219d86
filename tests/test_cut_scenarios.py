"""7.5.1's foam cuts (Figs. 7.25–7.30) milled by the milling hand in lockstep, at a third of
their size (the shipped scenarios at the thesis's size are the slow test): the cut covers the
plan and lies past it by under 7.5's 1 mm, under modified damping and implicit force control."""

from __future__ import annotations

import json

import pytest

from knee_ctl.thesis.cuts import FOAM_SHAPES, run_cut, scenario_data

#: The share of the plan cut, at least: what the hand leaves is the terraces of its layers on a
#: curved plan and the lines the constraint stops short of a concave boundary; under implicit
#: force control zone II's gains also hold the cutter back from the boundary against this
#: hand's gentle pull (docs/bone.md, What limits the cut).
DAMPING_COVERAGE = 0.7
IMPLICIT_COVERAGE = 0.3


def _check(summary: dict, coverage: float) -> None:
    cut = summary["cut"]
    print(json.dumps({k: v for k, v in cut.items() if k != "measure"}))
    # 7.5: "the total cutting error is less than 1 mm".
    assert cut["overcut_max_mm"] < 1.0, cut
    assert cut["coverage"] > coverage, cut
    # The foam resists (chapter 8's 9 N is the down-cut's rule, ch8.9n: a raster's line meeting
    # the dome's wall under implicit force control peaks above it).
    assert 0.0 < cut["mean_cutting_force_n"] < cut["peak_cutting_force_n"]
    assert [e["cause"] for e in summary["safe_state_entries"]] == ["stop"], summary["safe_state_entries"]


@pytest.mark.slow
@pytest.mark.parametrize("shape", FOAM_SHAPES)
def test_a_small_foam_cut_under_modified_damping_is_within_a_millimetre(shape):
    _check(run_cut(scenario_data(shape, "damping", small=True)), DAMPING_COVERAGE)


@pytest.mark.slow
@pytest.mark.parametrize("shape", ("circle", "dome"))
def test_a_small_foam_cut_under_implicit_force_control_is_within_a_millimetre(shape):
    _check(run_cut(scenario_data(shape, "implicit-joint", small=True)), IMPLICIT_COVERAGE)


@pytest.mark.slow
@pytest.mark.parametrize("shape", FOAM_SHAPES)
def test_the_shipped_foam_cut_is_within_a_millimetre(shape, tmp_path):
    _check(run_cut(scenario_data(shape), tmp_path), DAMPING_COVERAGE)


#: bone_mesh's flat plateau has no eminence above the start height: in the run's 75 s its first
#: layer removes less of the plan than bone_tibial's tibia (measured 0.28, docs/bone.md).
MESH_COVERAGE = 0.25


@pytest.mark.slow
@pytest.mark.parametrize(("name", "coverage"), (("bone_dome", IMPLICIT_COVERAGE), ("bone_tibial", IMPLICIT_COVERAGE), ("bone_mesh", MESH_COVERAGE)))
def test_the_bone_cuts_are_within_a_millimetre_and_never_bounce_back(name, coverage, tmp_path, monkeypatch):
    """Fig. 7.35's cuts on the procedural femur and tibia, and on a tibia from a mesh (7.5.2: 'less than 1 mm')."""
    from knee_ctl.config.scenario import load
    from knee_ctl.processes.lockstep import run_sim
    from knee_ctl.thesis.cuts import scenario_path

    monkeypatch.setenv("KNEE_CTL_CACHE_DIR", str(tmp_path / "cache"))  # the mesh's voxels: this test's own cache
    res = load(scenario_path("circle").parent / f"{name}.toml")
    _check(run_sim(res, res.duration_s, tmp_path), coverage)


@pytest.mark.slow
@pytest.mark.parametrize("shape", ("circle", "tibial"))
def test_the_wall_at_20_n_over_cuts_under_0_3_mm(shape):
    from knee_ctl.thesis.cuts import with_wall

    summary = run_cut(with_wall(scenario_data(shape, small=True)))
    assert summary["cut"]["overcut_max_mm"] < 0.3, summary["cut"]
    assert [e["cause"] for e in summary["safe_state_entries"]] == ["stop"]
