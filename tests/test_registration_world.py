"""The world of registration: the workpiece's true pose is its nominal one displaced by what
the scenario's [cutting.displacement] gives or bounds; the rig applies it and reports the
true pose for scoring only."""

from __future__ import annotations

import json

import numpy as np
import pytest

from knee_ctl import _native
from knee_ctl.config import resolved as r
from knee_ctl.config.scenario import ScenarioError, load, native_world
from knee_ctl.registration import Rigid, displaced

TIBIA = {"kind": "tibia", "scale": 0.5, "shaft_length_mm": 5.0, "position_mm": [150.0, 157.0, -10.0], "rotation_deg": [0.0, 0.0, 10.0]}


def _cutting(displacement: dict | None) -> dict:
    c = {"model": "material", "voxel_mm": 0.4, "workpiece": dict(TIBIA)}
    if displacement is not None:
        c["displacement"] = displacement
    return c


def _truth(res) -> dict:
    w = _native.Lockstep(native_world(res), 1).workpiece()
    assert w is not None
    return w


def test_a_given_displacement_is_si_and_the_rig_puts_the_bone_there():
    res = load(None, {"cutting": _cutting({"kind": "given", "rotation_deg": [1.0, -2.0, 3.0], "translation_mm": [3.0, -2.0, 1.0]})})
    c = res.cutting
    assert isinstance(c, r.MaterialCuttingConfig) and isinstance(c.displacement, r.GivenDisplacementConfig)
    assert c.displacement.translation_m == pytest.approx((0.003, -0.002, 0.001))
    assert json.loads(native_world(res))["cutting"]["displacement"]["kind"] == "given"
    w = _truth(res)
    nominal = Rigid.from_pose(c.workpiece.position_m, c.workpiece.rotation_rad)
    want = displaced(nominal, [1.0, -2.0, 3.0], [3.0, -2.0, 1.0])
    got = Rigid.from_pose(w["true_position_m"], w["true_rotation_rad"])
    p = np.random.default_rng(0).uniform(-0.03, 0.03, size=(50, 3))
    np.testing.assert_allclose(got.apply(p), want.apply(p), atol=1e-12)


def test_a_drawn_displacement_is_the_rigs_own_within_its_bounds():
    res = load(None, {"cutting": _cutting({"kind": "drawn", "max_rotation_deg": 5.0, "max_translation_mm": 5.0})})
    c = res.cutting
    assert isinstance(c, r.MaterialCuttingConfig) and isinstance(c.displacement, r.DrawnDisplacementConfig)
    w = _truth(res)
    nominal = Rigid.from_pose(c.workpiece.position_m, c.workpiece.rotation_rad)
    true = Rigid.from_pose(w["true_position_m"], w["true_rotation_rad"])
    d = true.then(nominal.inverse())  # the displacement as the base frame sees it
    assert (nominal.inverse().then(true)).angle_deg() <= 5.0 + 1e-9
    assert np.linalg.norm(np.asarray(w["true_position_m"]) - c.workpiece.position_m) <= 5e-3 + 1e-12
    assert d.angle_deg() > 0.0


def test_without_a_displacement_the_bone_is_where_the_plan_assumes():
    res = load(None, {"cutting": _cutting(None)})
    w = _truth(res)
    assert w["true_position_m"] == pytest.approx([0.15, 0.157, -0.01])


@pytest.mark.parametrize(
    ("displacement", "line"),
    [
        ({"kind": "given", "translation_mm": [15.0, 15.0, 0.0]}, r"^cutting\.displacement\.translation_mm: its size is 21\.21, over 20"),
        ({"kind": "drawn", "max_rotation_deg": 25.0}, r"cutting\.displacement\.max_rotation_deg"),
        ({"kind": "sideways"}, r"cutting\.displacement"),
    ],
)
def test_a_bad_displacement_is_refused_in_one_line_naming_its_field(displacement, line):
    with pytest.raises(ScenarioError, match=line) as e:
        load(None, {"cutting": _cutting(displacement)})
    assert "\n" not in str(e.value)
