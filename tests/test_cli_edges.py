"""The command line's edges: --out that cannot be written, user text printed literally (no
rich markup or emoji codes read into it), the sweep's --out made absolute."""

from __future__ import annotations

import contextlib
import io
import os
import re
from pathlib import Path

import pytest

from knee_ctl.cli.common import OUT_DIR_COMMANDS
from knee_ctl.cli.main import main


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


ARGS = {"sweep": ["--grid", "rates.ts1_ms=5"], "bench": ["jitter"]}


@pytest.mark.parametrize("command", OUT_DIR_COMMANDS)
@pytest.mark.parametrize("where", ["existing-file", "under-a-file", "unwritable"])
def test_an_out_that_cannot_be_a_folder_is_refused_in_one_line(tmp_path, command, where):
    f = tmp_path / "a file"
    f.write_text("x")
    out = {"existing-file": f, "under-a-file": f / "sub", "unwritable": Path("/proc/knee-ctl-test")}[where]
    code, _, err = _run([command, *ARGS.get(command, []), "--out", str(out)])
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and f"--out {out}" in lines[0], err
    assert f.read_text() == "x", "the file is left as it was"


def test_schema_out_at_a_folder_is_refused(tmp_path):
    code, _, err = _run(["schema", "--out", str(tmp_path)])
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--out" in err


def test_user_text_is_printed_literally(tmp_path):
    """`:x:` is not an emoji and `[...]` is not markup, in a file name, a field's value or a
    path written."""
    name = tmp_path / "[bold]s :x:.toml"  # (a file name cannot hold the closing tag's slash)
    from knee_ctl.config.scenario import default_scenario_text

    name.write_text(default_scenario_text().replace('can = "virtual"', 'can = "[red]warp:x:[/red]"'))
    code, _, err = _run(["sim", "--scenario", str(name), "--out", str(tmp_path / "o")])
    assert code == 2 and "[red]warp:x:[/red]" in err and "❌" not in err, err
    code, _, err = _run(["sim", "--scenario", str(tmp_path / "[i]missing :x:.toml")])
    assert code == 2 and "[i]missing :x:.toml" in err and "❌" not in err, err
    target = tmp_path / "[green]out :smile:.json"
    code, _, err = _run(["schema", "--out", str(target)])
    assert code == 0 and target.is_file() and str(target) in err and "😄" not in err, err
    table = tmp_path / "[b]t :x:.csv"
    table.write_text("fz_gw,vz_code\n1,[red]:x:\n")
    code, _, err = _run(["calibrate", "--z-table", str(table)])
    assert code == 2 and "[b]t :x:.csv" in err and "'[red]:x:'" in err, err


@pytest.mark.slow
def test_sweep_resolves_out_to_an_absolute_path(tmp_path, monkeypatch):
    from knee_ctl.tools.sweep import sweep

    monkeypatch.chdir(tmp_path)
    rows = sweep(None, {"rates.ts1_ms": [5]}, 0.05, 1, "rel/sweep")
    assert Path(rows[0]["run_dir"]).is_absolute() and Path(rows[0]["run_dir"]).parent == tmp_path / "rel" / "sweep"
    assert os.path.isfile(tmp_path / "rel" / "sweep" / "sweep.json")


@pytest.mark.parametrize("command", [["layout"], ["schema"]])
def test_a_reader_that_goes_away_gets_no_traceback(command):
    """`knee-ctl layout | head`: the pipe closes under the writer; the command ends quietly
    with 141 (128 + SIGPIPE, as a shell tool reports it)."""
    import subprocess
    import sys

    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the first byte
    try:
        r = subprocess.run([sys.executable, "-m", "knee_ctl.cli.main", *command], stdout=write_end, stderr=subprocess.PIPE, text=True, timeout=60)
    finally:
        os.close(write_end)
    assert r.returncode == 141, r.stderr
    assert "Traceback" not in r.stderr and "BrokenPipe" not in r.stderr, r.stderr


@pytest.mark.parametrize("duration, shown", [(0.05, "0.05/0.05 s"), (0.5, "0.5/0.5 s"), (10.0, "10.0/10 s"), (2.25, "2.2/2.25 s")])
def test_the_progress_bar_shows_a_run_of_under_a_second_as_such(duration, shown):
    from rich.console import Console

    from knee_ctl.cli.common import progress_bar as _progress

    text = io.StringIO()
    with _progress(duration, Console(file=text, width=120, force_terminal=False)) as bar:
        task = bar.add_task("sim", total=duration, status="")
        bar.update(task, completed=duration, status="writing summary.json and xy.png")
    assert shown in text.getvalue() and "writing summary.json and xy.png" in text.getvalue(), text.getvalue()


@pytest.mark.parametrize("command", OUT_DIR_COMMANDS)
def test_an_out_holding_an_earlier_run_is_refused_unless_forced(tmp_path, command):
    out = tmp_path / "earlier"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    code, _, err = _run([command, *ARGS.get(command, []), "--out", str(out)])
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and f"--out {out}" in lines[0] and "--force" in lines[0], err
    assert (out / "summary.json").read_text() == "{}" and [p.name for p in out.iterdir()] == ["summary.json"], "nothing of the earlier run is touched"


def test_force_writes_over_an_earlier_run(tmp_path):
    out = tmp_path / "earlier"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    code, _, err = _run(["sim", "--duration", "0.05", "--out", str(out), "--force"])
    assert code == 0, err
    assert (out / "summary.json").read_text() != "{}"


def test_the_default_out_is_a_fresh_folder_named_by_time_and_scenario(tmp_path, monkeypatch):
    from knee_ctl.cli.common import fresh_out

    monkeypatch.chdir(tmp_path)
    code, _, err = _run(["sim", "--duration", "0.05", "--scenario", str(Path(__file__).parent.parent / "knee_ctl" / "scenarios" / "wall.toml")])
    assert code == 0, err
    (made,) = (tmp_path / "runs").iterdir()
    assert re.fullmatch(r"\d{8}-\d{6}-sim-wall", made.name) and (made / "summary.json").is_file()
    assert f"sim folder: runs/{made.name}" in " ".join(err.split())
    # Two in the same second get two folders.
    first = fresh_out("sim", None)
    first.mkdir(parents=True)
    second = fresh_out("sim", None)
    assert second != first and second.name.startswith(first.name) and second.name.endswith("-2")
