"""Reading a scenario: TOML text → checked :class:`~knee_ctl.config.schema.Scenario` →
:class:`~knee_ctl.config.resolved.Resolved`; and the resolved scenario to and from
`scenario.json`."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import msgspec

from knee_ctl.config.check import convert
from knee_ctl.config.errors import ScenarioError
from knee_ctl.config.resolve import resolve_rates, resolve_scenario
from knee_ctl.config.resolved import Resolved
from knee_ctl.config.schema import Rates, Scenario

#: A scenario file is a page of settings and a few point lists; anything larger or deeper is
#: not one (and would only cost the parser time and stack).
MAX_BYTES = 1 << 20
MAX_DEPTH = 8


def default_scenario_text() -> str:
    return resources.files("knee_ctl").joinpath("scenarios/default.toml").read_text()


def _depth(v: Any, limit: int) -> int:
    if limit < 0:
        return 0
    if isinstance(v, dict):
        return 1 + max((_depth(x, limit - 1) for x in v.values()), default=0)
    if isinstance(v, list):
        return 1 + max((_depth(x, limit - 1) for x in v), default=0)
    return 0


def parse(text: str, origin: str) -> dict[str, Any]:
    """TOML text, refused in one line when too large, malformed or too deep."""
    if len(text.encode()) > MAX_BYTES:
        raise ScenarioError(f"{origin}: larger than {MAX_BYTES // 1024} KiB; a scenario file is a page of settings, check it is the right file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{origin}: not valid TOML ({e}); fix the line it names") from None
    except RecursionError:
        raise ScenarioError(f"{origin}: nested too deeply to be a scenario; fix the arrays or tables") from None
    if _depth(data, MAX_DEPTH + 1) > MAX_DEPTH:
        raise ScenarioError(f"{origin}: nested deeper than {MAX_DEPTH} levels; no scenario field is, check the arrays")
    return data


def resolve(data: dict[str, Any], base: Path) -> Resolved:
    """A parsed scenario file checked against the schema and resolved to SI (relative paths
    from `base`)."""
    if not isinstance(data, dict):
        raise ScenarioError("the scenario: must be a table")
    if _depth(data, MAX_DEPTH + 1) > MAX_DEPTH:
        raise ScenarioError(f"the scenario: nested deeper than {MAX_DEPTH} levels; no scenario field is, check the arrays")
    if "rates" in data:  # the rates first: every period and bound below depends on them
        resolve_rates(convert(data["rates"], Rates, "rates"))
    return resolve_scenario(convert(data, Scenario), base)


def load(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> Resolved:
    """Reads a scenario file (the built-in default if None), with whole tables replaced by
    `overrides`, and resolves it."""
    if path is None:
        text, origin, base = default_scenario_text(), "built-in default scenario", Path.cwd()
    else:
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as e:
            raise ScenarioError(f"scenario file {p}: cannot be read ({e.strerror}); check the path") from None
        except UnicodeDecodeError:
            raise ScenarioError(f"scenario file {p}: is not UTF-8 text; give a TOML file") from None
        origin, base = str(p), p.parent
    data = parse(text, origin)
    data.update(overrides or {})
    return resolve(data, base)


def with_strategy(name: str, path: str | Path | None = None) -> Resolved:
    """The scenario with its [strategy] renamed to `name`: the other strategy's own fields take
    their schema defaults (and the gains the two share are kept)."""
    from knee_ctl.config.schema import StrategyBase

    text = default_scenario_text() if path is None else Path(path).read_text()
    st = dict(parse(text, "scenario")["strategy"])
    shared = set(StrategyBase.__struct_fields__)
    kept = {k: v for k, v in st.items() if k in shared}
    return load(path, {"strategy": {**kept, "name": name}})


_encoder = msgspec.json.Encoder()


def encode_json(obj: Any) -> str:
    """A resolved part as the JSON the Rust target and scenario.json use."""
    return _encoder.encode(obj).decode()


def write_resolved(path: Path, resolved: Resolved) -> None:
    """`scenario.json`: the resolved scenario, indented for reading."""
    path.write_bytes(msgspec.json.format(_encoder.encode(resolved), indent=1))


def read_resolved(path: Path) -> Resolved:
    """`scenario.json` read back, checked against the resolved types."""
    try:
        return msgspec.json.decode(path.read_bytes(), type=Resolved)
    except msgspec.ValidationError as e:
        raise ScenarioError(f"{path}: not a resolved scenario of this version ({e}); rerun the scenario to write it again") from None
    except msgspec.DecodeError as e:
        raise ScenarioError(f"{path}: not valid JSON ({e}); rerun the scenario to write it again") from None
    except OSError as e:
        raise ScenarioError(f"{path}: cannot be read ({e.strerror}); check the path") from None
