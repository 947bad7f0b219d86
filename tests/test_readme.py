"""The README and the guide in docs/ stay true: the DPM page is the compiled layout, the
scenario reference names every field, every command is documented, every link resolves."""

import re
from pathlib import Path

import pytest

from knee_ctl.cli.main import build_parser
from knee_ctl.wire.layout_table import markdown

ROOT = Path(__file__).parent.parent
DOCS = ROOT / "docs"
README = (ROOT / "README.md").read_text()
PAGES = {p.name: p.read_text() for p in sorted(DOCS.glob("*.md"))}
README_MAX_BYTES = 20_000


def _page(name: str) -> str:
    assert name in PAGES, f"docs/{name} is missing"
    return PAGES[name]


def _between(text: str, marker: str) -> str:
    """The text between `<!-- marker:begin -->` and `<!-- marker:end -->`, each there once."""
    begin, end = f"<!-- {marker}:begin -->", f"<!-- {marker}:end -->"
    assert text.count(begin) == 1 and text.count(end) == 1, f"the page needs one {begin} and one {end}"
    return text[text.index(begin) + len(begin) : text.index(end)].strip("\n")


def _subcommands() -> list[str]:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return list(sub.choices or ())


def _section(text: str, heading: str) -> str:
    start = text.index(f"\n{heading}\n")
    nxt = text.find("\n## ", start + 1)
    return text[start : nxt if nxt >= 0 else len(text)]


def test_the_dpm_page_is_the_compiled_layout():
    assert _between(_page("dpm.md"), "dpm-layout") == markdown(), "regenerate docs/dpm.md's layout section with `knee-ctl layout`"


def test_the_readme_command_table_names_every_subcommand():
    rows = re.findall(r"^\| `knee-ctl ([a-z][a-z-]*)` \| (.+) \|$", _section(README, "## Command line"), re.M)
    named = [name for name, _ in rows]
    assert sorted(named) == sorted(_subcommands()), f"the README's command table names {sorted(named)}; the parser has {sorted(_subcommands())}"
    assert all(len(what.strip()) > 10 for _, what in rows), "every command's row says what it does"


def test_every_cli_command_is_documented():
    running = _page("running.md")
    for name in _subcommands():
        assert f"knee-ctl {name}" in README, f"README does not document `knee-ctl {name}`"
        assert f"`knee-ctl {name}" in _section(running, "## Command line"), f"docs/running.md's command line does not document `knee-ctl {name}`"


def test_ci_calls_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    makefile = (ROOT / "Makefile").read_text()
    # CI runs the README's every-test command, which is make test and then the slow tests.
    assert re.search(r"^make test-all$", ci, re.M) and "make test-all" in README and "make demo" in README
    assert re.search(r"^test-all: test test-slow$", makefile, re.M), "make test-all is make test then make test-slow"
    assert re.search(r"^test-slow: .*bench-quick\n\t\$\(PY\) -m pytest -m slow$", makefile, re.M), "make test-slow runs the quick benchmarks and the slow tests"
    # The README's wording of the commands is true to the Makefile.
    assert re.search(r"^demo: .*\n\t\$\(VENV\)/bin/knee-ctl run ", makefile, re.M), "make demo runs knee-ctl run"
    assert re.search(r"^test: test-rust test-python$", makefile, re.M), "make test runs cargo test and pytest"
    assert "cargo test" in README and "pytest" in README and "bench all --quick" in README and "make test-slow" in README
    assert "make lint" in ci and "make lint" in README


def test_the_readme_is_a_front_door():
    size = len(README.encode())
    assert size < README_MAX_BYTES, f"README.md is {size} bytes; move detail into docs/ (at most {README_MAX_BYTES})"


@pytest.mark.slow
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

    files = sorted(Path(scenario.__file__).parent.parent.joinpath("scenarios").glob("*.toml"))
    assert files, "no shipped scenarios found"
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
    assert not missing, f"docs/scenario.md's scenario reference does not name: {', '.join(missing)}"


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*]", "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def _anchors(text: str) -> set[str]:
    return {_slug(h) for h in re.findall(r"^#{1,6} (.+)$", text, re.M)}


def test_every_link_resolves():
    """Every relative link (and image) in the README and in docs/ names a file that exists and,
    with a #fragment into a page, a heading of that page; every `docs/...` path they mention
    exists."""
    pages = {ROOT / "README.md": README, **{DOCS / n: t for n, t in PAGES.items()}}
    broken = []
    links = 0
    for page, text in pages.items():
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z]+:", target):
                continue  # http(s), mailto: not ours to check
            links += 1
            path, _, fragment = target.partition("#")
            file = (page.parent / path).resolve() if path else page
            if not file.exists():
                broken.append(f"{page.name}: {target} (no file {path})")
            elif fragment and file.suffix == ".md" and fragment not in _anchors(file.read_text()):
                broken.append(f"{page.name}: {target} (no heading #{fragment} in {file.name})")
        broken.extend(f"{page.name}: `{path}`" for path in re.findall(r"`(docs/[^`\s]*)`", text) if not (ROOT / path.split("#")[0].split(" ")[0]).exists())
    assert links > 20, f"only {links} links found: is the link pattern still right?"
    assert not broken, "broken links: " + "; ".join(broken)


def test_the_readme_links_every_guide_page():
    linked = set(re.findall(r"\]\(docs/([a-z_]+\.md)", README))
    assert linked == set(PAGES), f"pages the README does not link: {sorted(set(PAGES) - linked)}"


def _project_files():
    for top in ("knee_ctl", "rust", "firmware_sim", "bench", "tests", "docs", ".ci"):
        for p in sorted((ROOT / top).rglob("*")):
            if p.is_file() and "target" not in p.relative_to(ROOT).parts and p.suffix in {"", ".py", ".pyi", ".rs", ".md", ".toml", ".html", ".js", ".css"}:
                yield p
    for name in ("README.md", "Makefile", "pyproject.toml", "Cargo.toml"):
        yield ROOT / name


def test_the_project_stands_alone():
    """Nothing cites a design document outside the repository; the design is docs/architecture.md."""
    me = Path(__file__).resolve()
    cites = []
    for p in _project_files():
        if p.resolve() == me:
            continue
        for n, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
            if re.search(r"\bDESIGN\b", line):
                cites.append(f"{p.relative_to(ROOT)}:{n}")
    assert not cites, f"cite docs/architecture.md §N instead: {', '.join(cites)}"


def test_every_architecture_citation_names_a_section():
    sections = set(re.findall(r"^## §(\d+) ", _page("architecture.md"), re.M))
    assert sections == {str(n) for n in range(1, len(sections) + 1)}, f"docs/architecture.md's sections are not numbered 1..N: {sorted(sections)}"
    cited = {}
    for p in _project_files():
        for n in re.findall(r"docs/architecture\.md §(\d+)", p.read_text(errors="replace")):
            cited.setdefault(n, str(p.relative_to(ROOT)))
    assert len(cited) >= 4, f"the code cites docs/architecture.md only for §{sorted(cited)}"
    unknown = {n: where for n, where in cited.items() if n not in sections}
    assert not unknown, f"citations of sections docs/architecture.md does not have: {unknown}"


def test_the_thesis_page_lists_every_chapter4_correction():
    from knee_ctl.thesis.closed_form import CORRECTIONS

    m = re.search(r"Chapter 4's (\d+) corrections \(([^)]*)\)", _page("thesis.md"))
    assert m, "docs/thesis.md lists chapter 4's corrections"
    listed = [e.strip() for e in m.group(2).replace("\n", " ").split(",")]
    assert int(m.group(1)) == len(CORRECTIONS) and listed == [c["eq"] for c in CORRECTIONS], (m.group(1), listed)


def _make_lines(text: str) -> dict[str, str]:
    """The `make X   # ...` lines of a page's shell blocks, by target."""
    return {m[1]: m[0].strip() for m in re.finditer(r"^make ([a-z-]+) +#.*$", text, re.M)}


def _recipe(target: str) -> str:
    m = re.search(rf"^{re.escape(target)}:.*\n((?:\t.*\n)+)", (ROOT / "Makefile").read_text(), re.M)
    assert m, f"the Makefile has no {target} target"
    return m[1]


def test_running_md_says_what_the_readme_and_the_makefile_say():
    """docs/running.md's quick start, its `make X` runs `knee-ctl ...` sentences and its figures
    are the README's and the Makefile's."""
    running = _page("running.md")
    readme_lines, running_lines = _make_lines(README), _make_lines(running)
    for target in ("demo", "test"):
        assert running_lines.get(target) == readme_lines.get(target), f"`make {target}` is described differently in docs/running.md and the README"
    quoted = re.findall(r"`make ([a-z-]+)` runs `(knee-ctl [^`]+)`", running)
    assert quoted, "docs/running.md quotes no `make X` runs `knee-ctl ...`"
    for target, command in quoted:
        assert f"$(VENV)/bin/{command}\n" in _recipe(target), f"docs/running.md says make {target} runs {command}; the Makefile's recipe is {_recipe(target)!r}"
    ranges = [re.findall(r"`max_penetration_mm` ([0-9.]+–[0-9.]+)[^,]*, ([0-9.]+) in lockstep", t) for t in (README, running)]
    assert ranges[0] and ranges[0][0] in ranges[1], f"the default scenario's penetration: README {ranges[0]}, docs/running.md {ranges[1]}"
