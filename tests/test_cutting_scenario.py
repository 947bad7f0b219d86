"""The scenario's [cutting] table: eq. 6.18 (the default, its `model` may be left out) or the
material model with its workpiece, cutter and materials; every bad input refused at the edge
in one line that names the field and the fix, before anything is made."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from knee_ctl import _native
from knee_ctl.cli.main import main
from knee_ctl.config import resolved as r
from knee_ctl.config.resolved import encode_json
from knee_ctl.config.scenario import ScenarioError, load, native_world

BLOCK = {"kind": "block", "size_mm": [60.0, 20.0, 10.0], "position_mm": [165.0, 157.0, 2.0]}


def material(**over) -> dict:
    return {"model": "material", "workpiece": dict(BLOCK), **over}


def test_cutting_without_a_model_is_eq_6_18_as_before():
    res = load(None, {"cutting": {"b_n_s_per_m": 10.0}})
    assert isinstance(res.cutting, r.Eq618CuttingConfig) and res.cutting.b_n_s_per_m == 10.0
    assert json.loads(encode_json(res.cutting)) == {"model": "eq6.18", "b_n_s_per_m": 10.0}
    assert isinstance(load(None).cutting, r.Eq618CuttingConfig)


def test_the_material_model_resolves_to_si_and_the_rig_takes_its_json():
    res = load(None, {"cutting": material(voxel_mm=0.25, cutter={"kind": "ball", "diameter_mm": 4.0, "rpm": 12000.0, "flutes": 4}, materials={"foam_j_per_mm3": 0.06})})
    c = res.cutting
    assert isinstance(c, r.MaterialCuttingConfig) and isinstance(c.workpiece, r.BlockConfig) and isinstance(c.cutter, r.BallConfig)
    assert c.voxel_m == pytest.approx(0.25e-3) and c.spindle_rpm == 12000.0 and c.cutter.flutes == 4
    assert c.workpiece.position_m == pytest.approx((0.165, 0.157, 0.002)) and c.cutter.diameter_m == pytest.approx(4e-3)
    assert c.specific_energy_j_per_m3.foam == pytest.approx(6e7)
    text = encode_json(res.cutting)
    _native.check_cutting(text)  # the rig's own checks pass
    assert json.loads(text)["workpiece"]["shape"] == "block"
    # The defaults are the rig's (one table: _native.CUTTING_LIMITS).
    d = load(None, {"cutting": material()}).cutting
    assert isinstance(d, r.MaterialCuttingConfig) and isinstance(d.cutter, r.EndMillConfig)
    rust = _native.CUTTING_LIMITS["defaults"]
    assert d.cutter.diameter_m == pytest.approx(rust["cutter"]["diameter_m"]) and d.spindle_rpm == rust["spindle_rpm"]
    assert d.voxel_m == pytest.approx(rust["voxel_m"]) and d.thrust_share == rust["thrust_share"]
    # It survives scenario.json's round trip.
    assert msgspec.json.decode(msgspec.json.encode(res), type=r.Resolved) == res


def test_a_bone_takes_its_pose_in_degrees_and_its_cortex_in_mm():
    res = load(None, {"cutting": material(workpiece={"kind": "femur", "position_mm": [130.0, 190.0, -2.0], "rotation_deg": [0.0, 0.0, 90.0], "cortical_thickness_mm": 2.0})})
    assert isinstance(res.cutting, r.MaterialCuttingConfig)
    w = res.cutting.workpiece
    assert isinstance(w, r.FemurConfig) and w.cortical_thickness_m == pytest.approx(2e-3) and w.rotation_rad[2] == pytest.approx(1.5707963, rel=1e-6)


def _line(overrides: dict) -> str:
    with pytest.raises(ScenarioError) as e:
        load(None, overrides)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


@pytest.mark.parametrize(
    ("cutting", "field", "fix"),
    [
        (material(voxel_mm=0.1, workpiece={**BLOCK, "size_mm": [80.0, 80.0, 60.0]}), "cutting.voxel_mm = 0.1", "use cutting.voxel_mm ≥ 0.180"),
        (material(voxel_mm=0.01), "cutting.voxel_mm = 0.01", "at least 0.05"),
        (material(voxel_mm=2.0), "cutting.voxel_mm = 2.0", "at most 1"),
        (material(workpiece={**BLOCK, "position_mm": [600.0, 0.0, 0.0]}), "cutting.workpiece.position_mm", "move it within reach"),
        (material(workpiece={**BLOCK, "position_mm": [130.0, 157.0, 2.0]}), "cutting.workpiece.position_mm", "place the block clear of the start"),
        (material(cutter={"kind": "end-mill", "diameter_mm": 30.0}), "cutting.cutter.diameter_mm = 30.0", "at most 20"),
        (material(cutter={"kind": "drill"}), "cutting.cutter.kind = 'drill'", "end-mill, ball"),
        (material(workpiece={"kind": "tibia", "position_mm": [130.0, 190.0, -2.0], "scale": 0.5, "cortical_thickness_mm": 6.0}), "cutting.workpiece.cortical_thickness_mm = 6", "at most 5"),
        (material(voxel_m=0.0002), "[cutting] has unknown field(s) voxel_m", "check the spelling"),
        ({"model": "material"}, "cutting.workpiece: missing", "add it"),
        ({"model": "voxels"}, "cutting.model = 'voxels'", "eq6.18, material"),
        (material(plan="outline"), "cutting.plan = 'outline'", "centre, surface"),
    ],
)
def test_each_bad_cutting_input_is_refused_in_one_line_naming_its_field(cutting, field, fix):
    msg = _line({"cutting": cutting})
    assert field in msg and fix in msg, msg


def test_knee_ctl_sim_refuses_a_grid_over_the_budget_with_exit_2_and_one_line(tmp_path):
    text = (Path(__file__).parent.parent / "knee_ctl" / "scenarios" / "default.toml").read_text()
    text = text.replace("[cutting]\nb_n_s_per_m = 0.0           # eq. 6.18's B; the thesis's Fig. 6.6 uses 10\n", "")
    text += '\n[cutting]\nmodel = "material"\nvoxel_mm = 0.1\n[cutting.workpiece]\nkind = "block"\nsize_mm = [80.0, 80.0, 60.0]\nposition_mm = [130.0, 200.0, -1.0]\n'
    f = tmp_path / "big.toml"
    f.write_text(text)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["sim", "--scenario", str(f), "--out", str(tmp_path / "run")])
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and "cutting.voxel_mm = 0.1" in lines[0] and "64 MiB" in lines[0], err.getvalue()
    assert not (tmp_path / "run" / "summary.json").exists(), "refused before anything ran"


@settings(max_examples=25, deadline=None)
@given(
    size=st.tuples(*(st.floats(1.0, 200.0) for _ in range(3))),
    voxel=st.floats(0.05, 1.0),
    y=st.floats(170.0, 400.0),
)
def test_the_scenario_refuses_exactly_what_the_rig_refuses(size, voxel, y):
    """The schema's bounds and the budget are the rig's: whatever resolves, the rig accepts."""
    cutting = material(voxel_mm=voxel, workpiece={**BLOCK, "size_mm": list(size), "position_mm": [130.0, y + size[1] / 2 + 3.0, 0.0]})
    try:
        res = load(None, {"cutting": cutting})
    except ScenarioError as e:
        assert "\n" not in str(e) and str(e).startswith("cutting."), e
        text = json.dumps(
            {"model": "material", "voxel_m": voxel * 1e-3, "workpiece": {"shape": "block", "size_m": [s * 1e-3 for s in size], "position_m": [0.13, (y + size[1] / 2 + 3.0) * 1e-3, 0.0]}}
        )
        if "budget" in str(e):
            with pytest.raises(_native.ConfigError, match="budget"):
                _native.check_cutting(text)
        return
    _native.check_cutting(encode_json(res.cutting))


def test_the_one_link_rig_refuses_the_material_model():
    res = load(None, {"cutting": material()})
    one = Path(_native.__file__).parent.parent / "firmware_sim" / "rigs" / "thesis_1dof.toml"
    rig = one.read_text() if one.exists() else _native.one_dof_rig_toml()
    with pytest.raises(_native.ConfigError, match="one-link rig has no cutter"):
        _native.Lockstep(json.dumps({**json.loads(native_world(res)), "rig_toml": rig, "hand": {"model": "none"}, "seed": 1}), 1)


@pytest.mark.parametrize(
    ("constraint", "named"),
    [
        ({"type": "circle", "radius_mm": 12.0, "zone2_width_mm": 10.0}, "no wider than zone II"),
        ({"type": "column", "radius_mm": 3.0, "zone2_width_mm": 1.0}, "a wider column (constraint.radius_mm)"),
        ({"type": "trajectory", "points_mm": [[0.0, 0.0], [40.0, 0.0]], "width_mm": 4.0, "zone2_width_mm": 1.0}, "the groove is 4 mm wide (constraint.width_mm)"),
        ({"type": "dome", "radius_mm": 20.0, "dome_radius_mm": 17.0, "zone2_width_mm": 2.0}, "the gap of 3 mm between the dome"),
    ],
)
def test_a_cutter_larger_than_the_constraints_narrowest_part_is_refused_for_a_surface_plan(constraint, named):
    msg = _line({"constraint": constraint, "cutting": material(plan="surface")})
    assert msg.startswith("cutting.cutter.diameter_mm = 5: larger than the constraint's narrowest part") and named in msg, msg
    if constraint["type"] != "dome":  # the dome's hemisphere stands on the start: not a scenario to run
        # Stated for the cutter's centre (the thesis's way), the same constraint is a plan: the cut is it grown by the cutter.
        assert load(None, {"constraint": constraint, "hand": {"model": "none"}, "cutting": material()}).plan == r.PlanConfig(stated="centre")


def test_a_surface_plan_is_obeyed_by_the_centre_offset_inward_and_kept_as_stated():
    ball = {"kind": "ball", "diameter_mm": 4.0}
    res = load(None, {"constraint": {"type": "circle", "radius_mm": 20.0, "zone2_width_mm": 10.0, "z_range_mm": [-25.0, 25.0]}, "cutting": material(plan="surface", cutter=ball)})
    assert res.plan is not None and res.plan.stated == "surface" and res.plan.constraint is not None
    assert res.constraint["circle_radius_m"] == pytest.approx(0.018) and res.plan.constraint["circle_radius_m"] == pytest.approx(0.02)
    # A ball reaches its radius below its centre: the centre's floor is that much higher.
    assert res.constraint["z_range_m"][0] == pytest.approx(res.plan.constraint["z_range_m"][0] + 0.002)
    kinds = {"type": "points", "points_mm": [[0.0, -5.0], [10.0, 0.0], [0.0, 5.0], [-10.0, 0.0]], "zone2_width_mm": 2.0}
    assert "not a points" in _line({"constraint": kinds, "cutting": material(plan="surface")})


def test_knee_ctl_sim_refuses_a_cutter_too_large_for_the_plan_with_exit_2_and_one_line(tmp_path):
    text = (Path(__file__).parent.parent / "knee_ctl" / "scenarios" / "cut_groove.toml").read_text()
    text = text.replace('model = "material"\n', 'model = "material"\nplan = "surface"\n')
    f = tmp_path / "narrow.toml"
    f.write_text(text)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["sim", "--scenario", str(f), "--out", str(tmp_path / "run")])
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and "cutting.cutter.diameter_mm = 5: larger than the constraint's narrowest part" in lines[0], err.getvalue()
