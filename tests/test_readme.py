"""The README stays true: its DPM table is the compiled layout, its commands exist."""

from pathlib import Path

from knee_ctl.cli.main import build_parser
from knee_ctl.wire.layout_table import markdown

README = (Path(__file__).parent.parent / "README.md").read_text()


def test_the_readme_dpm_table_is_the_compiled_layout():
    assert markdown() in README, "regenerate the README's DPM section with `knee-ctl layout`"


def test_every_cli_command_is_documented():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for name in sub.choices:
        assert f"knee-ctl {name}" in README, f"README does not document `knee-ctl {name}`"


def test_ci_calls_the_readme_test_command():
    ci = (Path(__file__).parent.parent / ".ci" / "run").read_text()
    assert "make test" in ci and "make test" in README and "make demo" in README


def _scenario_section() -> str:
    start = README.index("## Scenario files")
    return README[start : README.index("\n## ", start + 1)]


def test_every_scenario_field_is_documented():
    """Each field the parser reads, for every shipped scenario and every strategy, is named in
    the README's scenario reference, in the row of its table."""
    import re

    from knee_ctl.config import scenario
    from knee_ctl.strategies import NAMES

    seen: set[str] = set()
    scenario._Table.fields_read = seen
    try:
        files = sorted(Path(scenario.__file__).parent.joinpath("scenarios").glob("*.toml"))
        for f in files:
            scenario.load(f)
        import tomllib

        default = tomllib.loads(scenario.default_scenario_text())
        for name in NAMES:
            scenario.load(None, {"strategy": {**default["strategy"], "name": name}})
    finally:
        scenario._Table.fields_read = None
    section = _scenario_section()
    rows: dict[str, str] = {}
    for line in section.splitlines():
        m = re.match(r"\| (top|`\[([a-z_]+)\]`)", line)
        if m:
            table = m.group(2) or ""
            rows[table] = rows.get(table, "") + line
    missing = []
    for dotted in sorted(seen):
        parts = re.sub(r"\[\d+\]", "", dotted).split(".")
        table, key = (parts[0], parts[-1]) if len(parts) > 1 else ("", parts[0])
        if table == "" and key in rows:
            continue  # a table, with a row of its own
        if f"`{key}`" not in rows.get(table, ""):
            missing.append(dotted)
    assert not missing, f"the README's scenario reference does not name: {', '.join(missing)}"
