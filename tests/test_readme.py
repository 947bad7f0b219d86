"""The README stays true: its DPM table is the compiled layout, its commands exist."""

from pathlib import Path

from knee_ctl.cli.main import build_parser
from knee_ctl.wire.layout_table import markdown

README = (Path(__file__).parent.parent / "README.md").read_text()


def test_the_readme_dpm_table_is_the_compiled_layout():
    assert markdown() in README, "regenerate the README's DPM section with `knee-ctl layout`"


def test_every_cli_command_is_documented():
    """In the README or a page of docs/ (the scenario reference documents `knee-ctl schema`)."""
    docs = README + "".join(p.read_text(encoding="utf-8") for p in sorted((Path(__file__).parent.parent / "docs").glob("*.md")))
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for name in sub.choices:
        assert f"knee-ctl {name}" in docs, f"neither the README nor docs/ documents `knee-ctl {name}`"


def test_ci_calls_the_readme_test_command():
    ci = (Path(__file__).parent.parent / ".ci" / "run").read_text()
    assert "make test" in ci and "make test" in README and "make demo" in README


def test_every_scenario_field_is_documented():
    """Each field the shipped scenarios give, for every shipped scenario and every strategy, is
    named in the scenario reference (docs/scenario.md, generated from the schema), in the row
    of its table; tests/test_scenario_schema.py checks every field of the schema itself."""
    import re
    import tomllib

    from knee_ctl.config import scenario
    from knee_ctl.strategies import NAMES

    section = (Path(__file__).parent.parent / "docs" / "scenario.md").read_text(encoding="utf-8")
    rows: dict[str, str] = {}
    for line in section.splitlines():
        m = re.match(r"\| (top|`\[\[?([a-z_.]+)\]\]?`)", line)
        if m:
            table = m.group(2) or ""
            rows[table] = rows.get(table, "") + line
    seen: set[str] = set()

    def walk(d: dict, table: str) -> None:
        for k, v in d.items():
            name = f"{table}.{k}" if table else k
            if isinstance(v, dict):
                walk(v, name)
            elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                for x in v:
                    walk(x, name)
            else:
                seen.add(name)

    files = sorted(Path(scenario.__file__).parent.joinpath("scenarios").glob("*.toml"))
    for f in files:
        scenario.load(f)
        walk(tomllib.loads(f.read_text()), "")
    default = tomllib.loads(scenario.default_scenario_text())
    for name in NAMES:
        scenario.with_strategy(name)
        walk({"strategy": {**default["strategy"], "name": name}}, "")
    missing = []
    for dotted in sorted(seen):
        parts = dotted.split(".")
        table, key = (".".join(parts[:-1]), parts[-1]) if len(parts) > 1 else ("", parts[0])
        if f"`{key}`" not in rows.get(table, ""):
            missing.append(dotted)
    assert not missing, f"the scenario reference does not name: {', '.join(missing)}"
