"""The host's model of the rig (knee_ctl.arm.rig_model) is one schema that both languages hold
to: every arm driver's description decodes into it with no field missing, extra or mistyped,
and the model the scenario resolves is that description, typed."""

from __future__ import annotations

import json

import msgspec
import pytest

from knee_ctl import _native
from knee_ctl.arm.rig_model import RigModel, decode_rig
from knee_ctl.config import scenario
from knee_ctl.config.errors import ScenarioError
from test_faults import fault_rig_toml


def _fields(t: type) -> set[str]:
    return {f.name for f in msgspec.structs.fields(t)}


def _keys_match(value: object, model: type, where: str) -> None:
    """The description's keys are the schema's fields, level by level (nested structs too)."""
    assert isinstance(value, dict), where
    assert set(value) == _fields(model), f"{where}: Rust gives {sorted(value)}, the host's schema names {sorted(_fields(model))}"
    for f in msgspec.structs.fields(model):
        if isinstance(f.type, type) and issubclass(f.type, msgspec.Struct):
            _keys_match(value[f.name], f.type, f"{where}.{f.name}")


@pytest.mark.parametrize("driver", ["simulated-arm", "fault-injection"])
def test_every_arm_driver_describes_the_rig_in_the_one_schema(driver):
    text = _native.default_rig_toml() if driver == "simulated-arm" else fault_rig_toml("encoder", 1.0)
    description = _native.parse_rig(text)
    _keys_match(json.loads(description), RigModel, "rig")
    model = decode_rig(description)
    assert model.arm.l1_m == pytest.approx(0.13) and model.io.dac_bits == 12 and model.q0 == (0.0, pytest.approx(1.5707963267948966), 0.0)
    # And back: the model encodes to what the driver gave, nothing lost or added.
    assert json.loads(msgspec.json.encode(model)) == json.loads(description)


def test_a_field_missing_extra_or_mistyped_is_refused_by_name():
    base = json.loads(_native.parse_rig(_native.default_rig_toml()))
    extra = {**base, "arm": {**base["arm"], "elbow_offset_m": 0.0}}
    with pytest.raises(msgspec.ValidationError, match=r"unknown field `elbow_offset_m`.*\$\.arm"):
        decode_rig(json.dumps(extra))
    missing = {**base, "z_axis": {k: v for k, v in base["z_axis"].items() if k != "brake_n"}}
    with pytest.raises(msgspec.ValidationError, match=r"missing required field `brake_n`.*\$\.z_axis"):
        decode_rig(json.dumps(missing))
    mistyped = {**base, "io": {**base["io"], "dac_bits": "twelve"}}
    with pytest.raises(msgspec.ValidationError, match=r"Expected `int`, got `str` - at `\$\.io\.dac_bits`"):
        decode_rig(json.dumps(mistyped))


def test_a_scenario_on_a_rig_the_host_cannot_model_is_one_line(tmp_path):
    (tmp_path / "one_link.toml").write_text(_native.one_dof_rig_toml())
    text = scenario.default_scenario_text().replace('file = "thesis"', 'file = "one_link.toml"')
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(ScenarioError, match=r"^rig\.file = 'one_link\.toml': its driver describes a robot this host cannot model \(.*ideal_io.*\); a scenario needs a three-axis arm rig") as e:
        scenario.load(tmp_path / "s.toml")
    assert "\n" not in str(e.value)


def test_the_resolved_scenario_holds_the_typed_model_and_round_trips(tmp_path):
    r = scenario.load()
    assert isinstance(r.rig, RigModel) and r.target.io == r.rig.io
    scenario.write_resolved(tmp_path / "scenario.json", r)
    assert scenario.read_resolved(tmp_path / "scenario.json").rig == r.rig
