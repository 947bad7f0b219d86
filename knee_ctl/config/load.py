"""Reading a scenario: TOML text → checked :class:`~knee_ctl.config.schema.Scenario` →
:class:`~knee_ctl.config.resolved.Resolved`; and the resolved scenario to and from
`scenario.json`."""

from __future__ import annotations

import hashlib
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import msgspec

from knee_ctl.config import input_bounds as lim
from knee_ctl.config.check import convert
from knee_ctl.config.errors import ScenarioError, ScenarioErrors, problems_of
from knee_ctl.config.resolve import resolve_rates, resolve_scenario
from knee_ctl.config.resolved import Resolved, encode_json
from knee_ctl.config.schema import DEFAULT_TAGS, Rates, Scenario


def default_scenario_text() -> str:
    return resources.files("knee_ctl").joinpath("scenarios/default.toml").read_text()


def parse(text: str, origin: str) -> dict[str, Any]:
    """TOML text, refused in one line when too large, too deep (counted before parsing),
    malformed or holding too long an array (bounds: knee_ctl.config.input_bounds)."""
    try:
        if len(text) > lim.SCENARIO_MAX_BYTES or len(text.encode()) > lim.SCENARIO_MAX_BYTES:
            raise lim.InputError(f"{origin}: larger than the {lim.SCENARIO_MAX_BYTES // lim.KIB} KiB a scenario file may be; check it is the right file")
        lim.toml_depth(text, lim.TOML_MAX_DEPTH, origin)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ScenarioError(f"{origin}: not valid TOML ({lim.one_line(str(e))}); fix the line it names") from None
        except RecursionError:
            raise ScenarioError(f"{origin}: nested too deeply to be a scenario; fix the arrays or tables") from None
        lim.check_tree(data, origin, lim.TOML_MAX_DEPTH, lim.TOML_MAX_ARRAY)
    except lim.InputError as e:
        raise ScenarioError(str(e)) from None
    return data


def resolve(data: dict[str, Any], base: Path) -> Resolved:
    """A parsed scenario file checked against the schema and resolved to SI (relative paths
    from `base`)."""
    if not isinstance(data, dict):
        raise ScenarioError("the scenario: must be a table")
    try:
        lim.check_tree(data, "the scenario", lim.TOML_MAX_DEPTH, lim.TOML_MAX_ARRAY)
    except lim.InputError as e:
        raise ScenarioError(str(e)) from None
    for table, (tag, kind) in DEFAULT_TAGS.items():  # a table whose kind may be left out
        given = data.get(table)
        if isinstance(given, dict) and tag not in given:
            data = {**data, table: {tag: kind, **given}}
    problems: list[str] = []
    if "rates" in data:  # the rates first: every period and bound below depends on them
        try:
            resolve_rates(convert(data["rates"], Rates, "rates"))
        except ScenarioError as e:
            problems += problems_of(e)
    try:
        return resolve_scenario(convert(data, Scenario), base)
    except ScenarioError as e:  # with the rates' problems: every problem of the file at once
        problems += [p for p in problems_of(e) if p not in problems]
    raise ScenarioError(problems[0]) if len(problems) == 1 else ScenarioErrors(problems)


def load(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> Resolved:
    """Reads a scenario file (the built-in default if None), with whole tables replaced by
    `overrides`, and resolves it."""
    if path is None:
        text, origin, base = default_scenario_text(), "built-in default scenario", Path.cwd()
    else:
        p = Path(path)
        text = read_scenario_text(p)
        origin, base = str(p), p.parent
    data = parse(text, origin)
    data.update(overrides or {})
    return resolve(data, base)


def read_scenario_text(p: Path) -> str:
    """A scenario file's text, its size checked before it is read."""
    try:
        return lim.read_text(p, lim.SCENARIO_MAX_BYTES, "scenario file")
    except lim.InputError as e:
        raise ScenarioError(str(e)) from None


def with_strategy(name: str, path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> Resolved:
    """The scenario with its [strategy] renamed to `name`: the other strategy's own fields take
    their schema defaults (and the gains the two share are kept); `overrides` replace other
    whole tables, as in :func:`load`."""
    from knee_ctl.config.schema import StrategyBase

    text = default_scenario_text() if path is None else read_scenario_text(Path(path))
    st = dict(parse(text, "scenario")["strategy"])
    shared = set(StrategyBase.__struct_fields__)
    kept = {k: v for k, v in st.items() if k in shared}
    return load(path, {**(overrides or {}), "strategy": {**kept, "name": name}})


def write_resolved(path: Path, resolved: Resolved) -> str:
    """`scenario.json`: the resolved scenario, indented for reading. Returns the SHA-256 of the
    bytes written: the launcher gives it to each process it starts, which reads the file back."""
    data = msgspec.json.format(encode_json(resolved).encode(), indent=1)
    path.write_bytes(data)
    return hashlib.sha256(data).hexdigest()


def read_resolved(path: Path, sha256: str | None = None) -> Resolved:
    """`scenario.json` read back, checked against the resolved types; with `sha256`, refused
    unless its bytes are the ones of that SHA-256 (the launcher's, given on the command line: a
    file changed in the run folder after the launcher wrote it cannot steer the run)."""
    try:
        data = lim.read_bytes(path, lim.RUN_JSON_MAX_BYTES, "resolved scenario")
        lim.json_depth(data, lim.RUN_JSON_MAX_DEPTH, str(path))
    except lim.InputError as e:
        raise ScenarioError(str(e)) from None
    if sha256 is not None and hashlib.sha256(data).hexdigest() != sha256:
        raise ScenarioError(f"{path}: changed since the launcher wrote it (its SHA-256 is not the launcher's); run again, with --out a folder that only you can write")
    try:
        return msgspec.json.decode(data, type=Resolved)
    except msgspec.ValidationError as e:
        raise ScenarioError(f"{path}: not a resolved scenario of this version ({lim.one_line(str(e))}); rerun the scenario to write it again") from None
    except msgspec.DecodeError as e:
        raise ScenarioError(f"{path}: not valid JSON ({lim.one_line(str(e))}); rerun the scenario to write it again") from None
    except OSError as e:
        raise ScenarioError(f"{path}: cannot be read ({e.strerror}); check the path") from None
