"""The typed scenario schema: one source for the checks, the reference page, the JSON Schema
and the target's limits; the resolved scenario's round trip through scenario.json."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from importlib import resources
from pathlib import Path

import jsonschema
import msgspec
import msgspec.inspect as mi
import pytest

from knee_ctl.config import scenario, target_limits
from knee_ctl.config.reference import BEGIN, END, json_schema, markdown, with_reference
from knee_ctl.config.scenario import Resolved, ScenarioError, read_resolved, with_strategy, write_resolved
from knee_ctl.config.schema import Scenario
from knee_ctl.control.build import build_interpreter
from knee_ctl.strategies import NAMES

ROOT = Path(__file__).parent.parent
PAGE = ROOT / "docs" / "scenario.md"
SHIPPED = sorted(Path(str(resources.files("knee_ctl").joinpath("scenarios"))).glob("*.toml"))


def _fields(t: mi.Type, table: str, out: set[tuple[str, str]]) -> None:
    """Every (table, field) of the schema, for every kind of a table of kinds."""
    while isinstance(t, mi.Metadata):
        t = t.type
    if isinstance(t, mi.UnionType):
        for m in t.types:
            _fields(m, table, out)
    elif isinstance(t, (mi.ListType, mi.VarTupleType)):
        _fields(t.item_type, f"[{table}]", out)
    elif isinstance(t, mi.StructType):
        if t.tag_field:
            out.add((table, t.tag_field))
        for f in t.fields:
            inner = f.type
            while isinstance(inner, mi.Metadata):
                inner = inner.type
            nested = isinstance(inner, (mi.StructType, mi.UnionType)) and any(isinstance(m, mi.StructType) for m in (inner.types if isinstance(inner, mi.UnionType) else (inner,)))
            if nested and table == "top":
                _fields(inner, f"`[{f.encode_name}]`", out)
            elif isinstance(inner, (mi.ListType, mi.VarTupleType)) and isinstance(inner.item_type, (mi.StructType, mi.UnionType)):
                _fields(inner.item_type, f"`[[{table.strip('`[]')}.{f.encode_name}]]`", out)
            else:
                out.add((table, f.encode_name))


def test_the_reference_page_is_the_generated_one():
    page = PAGE.read_text(encoding="utf-8")
    assert BEGIN in page and END in page
    assert with_reference(page) == page, "regenerate docs/scenario.md's reference with knee-ctl schema --markdown (or with_reference)"


def test_every_schema_field_has_a_row_in_the_reference():
    """Each field of every table and kind, named in a row of its own table."""
    wanted: set[tuple[str, str]] = set()
    _fields(mi.type_info(Scenario), "top", wanted)
    rows: dict[str, str] = {}
    for line in markdown().splitlines():
        m = re.match(r"\| (top|`\[\[?[a-z_.]+\]\]?`) \| `(\w+)` \|", line)
        if m:
            rows.setdefault(m.group(1), "")
            rows[m.group(1)] += f" {m.group(2)} "
    missing = [f"{t} {k}" for t, k in sorted(wanted) if f" {k} " not in rows.get(t, "")]
    assert len(wanted) > 80 and not missing, missing


def test_the_json_schema_accepts_the_shipped_scenarios_and_refuses_bad_ones():
    schema = json_schema()
    jsonschema.Draft7Validator.check_schema(schema)
    v = jsonschema.Draft7Validator(schema)
    for f in SHIPPED:
        errors = [e.message for e in v.iter_errors(tomllib.loads(f.read_text()))]
        assert errors == [], f"{f.name}: {errors}"
    base = tomllib.loads(scenario.default_scenario_text())
    for section, key, value in [
        ("rates", "ts2_us", 5.0),
        ("strategy", "kp_fre", [0, 0, 0]),
        ("constraint", "radius_mm", "twenty"),
        ("strategy", "inward_factor", 1.5),
        ("rates", "ts2_us", target_limits.TS2_S_MAX * 1e6 * 2),
    ]:
        bad = json.loads(json.dumps(base))
        bad[section][key] = value
        assert not v.is_valid(bad), (section, key, value)


def test_the_schema_command_prints_the_json_schema_and_the_reference(tmp_path):
    out = tmp_path / "scenario.schema.json"
    proc = subprocess.run([sys.executable, "-m", "knee_ctl.cli.main", "schema", "--out", str(out)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(out.read_text()) == json_schema()
    proc = subprocess.run([sys.executable, "-m", "knee_ctl.cli.main", "schema", "--markdown"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout == markdown()


def test_the_target_bounds_come_from_the_limits_module():
    r = scenario.load()
    b = r.target.bounds
    assert (b.kp_max, b.kd_max, b.ki_max) == (target_limits.KP_MAX, target_limits.KD_MAX, target_limits.KI_MAX)
    assert (b.watchdog_min_s, b.watchdog_max_s) == (target_limits.WATCHDOG_S_MIN, target_limits.WATCHDOG_S_MAX)
    # Nowhere else in the package spells them out.
    for p in (ROOT / "knee_ctl").rglob("*.py"):
        if p.name != "target_limits.py":
            text = p.read_text(encoding="utf-8")
            assert "5000.0, 5000.0, 2e5" not in text and "20e-6" not in text, p
    # The schema's Ts2 bounds are the target's: just inside them loads, just outside is refused by name.
    for ts2_us, ok in ((target_limits.TS2_S_MIN * 1e6, True), (target_limits.TS2_S_MIN * 1e6 * 0.5, False)):
        overrides = {
            "rates": {"ts1_ms": ts2_us * 8e-3, "ts2_us": ts2_us},
            "target": {"velocity_window_us": ts2_us, "velocity_filter_hz": 100.0},
            "realtime": {"spin_us": 0.0},
            "peripherals": {"can": "none"},
        }
        if ok:
            assert scenario.load(None, overrides).rates.ts2_s == pytest.approx(ts2_us * 1e-6)
        else:
            with pytest.raises(ScenarioError, match=re.escape(f"rates.ts2_us = {ts2_us}: must be at least {target_limits.TS2_S_MIN * 1e6:g}")):
                scenario.load(None, overrides)


@pytest.mark.parametrize("name", NAMES)
def test_swapping_the_strategy_goes_through_the_schema(name):
    """The host benchmark's swap: the new strategy's own fields come with their defaults."""
    r = with_strategy(name)
    assert r.strategy.name == name
    assert build_interpreter(r).strategy.name == name


@pytest.mark.parametrize(
    "old, new, message",
    [
        ("radius_mm = 20.0", 'radius_mm = "twenty"', "constraint.radius_mm = 'twenty': must be a number"),
        ("inward_factor = 0.4", "inward_factor = 1.5", "strategy.inward_factor = 1.5: must be at most 1"),
        ("seed = 1", "seed = 1.5", "seed = 1.5: must be a whole number"),
        ("seed = 1", "seed = -1", "seed = -1: must be between 0 and 9223372036854775807"),
        ("cutter = true", 'cutter = "yes"', "target.cutter = 'yes': must be true or false"),
        ("ts1_ms = 5.0", "ts1_ms = nan", "rates.ts1_ms = nan: must be finite (no nan or inf)"),
        ("kd_free = [2.7, 2.7, 300.0]", "kd_free = [2.7, -2.7, 300.0]", "strategy.kd_free = [2.7, -2.7, 300.0]: entries must be zero or positive"),
        ('target_cpu = "auto"', 'target_cpu = "some"', 'realtime.target_cpu = \'some\': give "auto", "none" or a CPU number'),
        ("deadman = [[0.0, true]]", "deadman = [[0.0, 1]]", "peripherals.deadman[0][1] = 1: must be true or false"),
        ("[cutting]", "[cuting]", "the top level has unknown field(s) cuting; check the spelling against the scenario reference (docs/scenario.md)"),
        ('devices = "emulated"', 'devices = "imaginary"', "peripherals.devices = 'imaginary': must be one of emulated, external"),
    ],
)
def test_a_bad_value_is_named_with_what_was_given_and_the_fix(tmp_path, old, new, message):
    text = scenario.default_scenario_text()
    assert old in text
    p = tmp_path / "s.toml"
    p.write_text(text.replace(old, new, 1))
    with pytest.raises(ScenarioError) as e:
        scenario.load(p)
    assert str(e.value) == message or str(e.value).startswith(message), str(e.value)
    assert "\n" not in str(e.value)


def test_deep_or_oversized_toml_is_refused_in_one_line(tmp_path):
    deep = tmp_path / "deep.toml"
    deep.write_text(scenario.default_scenario_text() + "\n[extra]\nx = " + "[" * 2000 + "]" * 2000 + "\n")
    with pytest.raises(ScenarioError, match="nested"):
        scenario.load(deep)
    big = tmp_path / "big.toml"
    big.write_text(scenario.default_scenario_text() + "#" * (2 << 20) + "\n")
    with pytest.raises(ScenarioError, match="larger than"):
        scenario.load(big)
    with pytest.raises(ScenarioError, match="nested deeper"):
        scenario.resolve({"seed": [[[[[[[[[[1]]]]]]]]]]}, Path.cwd())


def test_the_resolved_scenario_is_frozen_and_round_trips_through_scenario_json(tmp_path, default_resolved):
    with pytest.raises(AttributeError):
        default_resolved.rates.ts1_s = 1.0
    path = tmp_path / "scenario.json"
    write_resolved(path, default_resolved)
    assert read_resolved(path) == default_resolved
    doc = json.loads(path.read_text())
    doc["rates"]["ts1_s"] = "fast"
    path.write_text(json.dumps(doc))
    with pytest.raises(ScenarioError, match=re.escape(f"{path}: not a resolved scenario") + ".*rates.ts1_s"):
        read_resolved(path)
    assert isinstance(msgspec.json.decode(msgspec.json.encode(default_resolved), type=Resolved), Resolved)


def test_every_problem_of_a_file_is_reported_at_once(tmp_path):
    """One pass names each problem on its own line, with close matches for a misspelt key."""
    from knee_ctl.config.errors import ScenarioErrors
    from knee_ctl.config.scenario import default_scenario_text, load

    text = default_scenario_text().replace("ts1_ms", "ts1_mss", 1).replace("kd_free", "kd_fre", 1).replace("seed = ", "seed = -", 1)
    f = tmp_path / "s.toml"
    f.write_text(text)
    with pytest.raises(ScenarioErrors) as e:
        load(f)
    problems = e.value.problems
    assert any("ts1_mss" in p and "did you mean ts1_ms" in p for p in problems), problems
    assert any("kd_fre" in p and "did you mean kd_free" in p for p in problems), problems
    assert len(problems) >= 3 and all("\n" not in p for p in problems), problems


def test_the_json_schema_picks_a_member_by_its_tag():
    """A tagged table is `if`/`then` on its tag, so a validator names the wrong field of the
    member the tag names rather than "not valid under any of the given schemas"."""
    jsonschema = pytest.importorskip("jsonschema")
    import tomllib

    from knee_ctl.config.reference import json_schema
    from knee_ctl.config.scenario import default_scenario_text

    schema = json_schema()
    constraint = schema["definitions"]["Scenario"]["properties"]["constraint"]
    assert "anyOf" not in constraint and all("if" in c and "then" in c for c in constraint["allOf"])
    data = tomllib.loads(default_scenario_text())
    jsonschema.validate(data, schema)
    data["constraint"] = {**data["constraint"], "radius_mm": "wide"}
    errors = list(jsonschema.Draft7Validator(schema).iter_errors(data))
    assert errors and all("not valid under any" not in err.message for err in errors), [err.message for err in errors]
    assert any(list(err.absolute_path)[-1:] == ["radius_mm"] for err in errors), [(list(err.absolute_path), err.message) for err in errors]
