"""Every command takes -q and -v, and every command that prints a result takes --json: -q
leaves stderr empty on success, -v says more than the default, --json prints one JSON value on
stdout. Also `python -m knee_ctl`, "did you mean", shell completion and the package's logging."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

from knee_ctl.cli.main import JSON_COMMANDS, build_parser

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "knee_ctl" / "scenarios"
REALTIME = pytest.mark.realtime
SLOW = pytest.mark.slow

#: Each command at a small size; RUN is a finished run folder, OUT a fresh path.
CASES = {
    "run": (["run", "--duration", "0.3", "--out", "{OUT}"], REALTIME),
    "sim": (["sim", "--duration", "0.05", "--out", "{OUT}"], None),
    "bench": (["bench", "jitter", "--quick", "--out", "{OUT}"], SLOW),
    "devices": (["devices", "--can", "udp_multicast:239.74.163.9", "--duration", "0.2"], None),
    "reproduce": (["reproduce", "--chapter", "chapter4", "--out", "{OUT}"], None),
    "registration-study": (["registration-study", "--seeds", "1", "--points", "10", "--out", "{OUT}"], None),
    "layout": (["layout"], None),
    "schema": (["schema"], None),
    "mesh-from-slices": (["mesh-from-slices", str(SCENARIOS / "default.toml"), "--out", "{OUT}.stl", "--step-mm", "2"], None),
    "export": (["export", "{RUN}", "--csv"], None),
    "plot": (["plot", "{RUN}"], None),
    "report": (["report", "{RUN}"], None),
    "calibrate": (["calibrate"], None),
    "sweep": (["sweep", "--grid", "rates.ts1_ms=5", "--duration", "0.05", "--workers", "1", "--out", "{OUT}"], None),
    "breakaway": (["breakaway", "--strategy", "implicit-joint", "--rate", "50"], None),
    "identify": (["identify"], None),
    "stability": (["stability", "--ts2-us", "625", "--kp", "1350", "--kd", "10.8", "--theta2-deg", "90", "--out", "{OUT}"], None),
}


def _commands() -> list[str]:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return list(sub.choices or ())


def test_every_command_has_a_case_here():
    assert sorted(CASES) == sorted(_commands()), "add the new command to CASES"
    assert set(JSON_COMMANDS) == set(_commands()) - {"devices"}


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("conv") / "run"
    r = subprocess.run([sys.executable, "-m", "knee_ctl", "sim", "--duration", "0.2", "--out", str(out), "-q"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return out


def _cli(argv: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "200"}
    env.pop("KNEE_CTL_LOG_LEVEL", None)
    return subprocess.run([sys.executable, "-m", "knee_ctl", *argv], capture_output=True, text=True, timeout=600, cwd=cwd, env=env)


#: Commands whose case takes seconds (a run, a lockstep, a plot's imports), and those that take
#: one: `make test` checks sim's and plot's -q and the middle ones' -q, the slow tests every flag.
HEAVY = {"run", "sim", "reproduce", "registration-study", "plot", "report", "sweep"}
MIDDLE = {"devices", "mesh-from-slices", "export", "breakaway", "identify", "stability"}
QUICK_OF_HEAVY = {("sim", "-q"), ("plot", "-q")}


def _params():
    for name, (_, mark) in CASES.items():
        for flag in ("-q", "-v", "--json"):
            if flag == "--json" and name not in JSON_COMMANDS:
                continue
            marks = [mark] if mark else []
            heavy = name in HEAVY and (name, flag) not in QUICK_OF_HEAVY
            if (heavy or (name in MIDDLE and flag != "-q")) and SLOW not in marks:
                marks.append(SLOW)
            yield pytest.param(name, flag, marks=marks, id=f"{name}{flag}")


@pytest.mark.parametrize("name, flag", list(_params()))
def test_quiet_verbose_and_json_on_each_command(tmp_path, run_folder, name, flag):
    argv = [a.replace("{OUT}", str(tmp_path / "out")).replace("{RUN}", str(run_folder)) for a in CASES[name][0]]
    r = _cli([*argv, flag], tmp_path)
    assert r.returncode == 0, r.stderr
    if flag == "-q":
        assert r.stderr == "", f"-q printed {r.stderr!r}"
    elif flag == "-v":
        assert f"knee-ctl: knee-ctl {name}" in r.stderr, r.stderr  # the step -v adds: the command as given
    else:
        value = json.loads(r.stdout)  # one JSON value, nothing else on stdout
        assert isinstance(value, (dict, list)) and value


@pytest.mark.slow
def test_json_keys_carry_units(tmp_path, run_folder):
    """A number's key names its unit (_mm, _s, _n, ...) or is a count; spot-checked on the
    commands whose results are physical."""
    r = _cli(["breakaway", "--strategy", "implicit-joint", "--rate", "50", "--json"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert set(json.loads(r.stdout)[0]) == {"strategy", "worst_breakaway_force_n", "worst_direction_deg", "breakaway_force_n_by_direction"}
    r = _cli(["identify", "--json"], tmp_path)
    assert {"j_kg_m2", "b_nm_s_per_rad", "tau_f_nm", "rms_residual_rad"} <= set(json.loads(r.stdout))
    r = _cli(["layout", "--json"], tmp_path)
    assert {"offset_bytes", "size_bytes"} <= set(json.loads(r.stdout)["fields"][0])


def test_python_dash_m_knee_ctl_is_the_command(tmp_path):
    r = _cli(["--version"], tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("knee-ctl "), r.stderr


@pytest.mark.parametrize("typed, meant", [("simm", "'sim'"), ("stabilty", "'stability'"), ("reprodce", "'reproduce'"), ("zzz", "knee-ctl --help")])
def test_a_misspelled_command_gets_a_close_match(tmp_path, typed, meant):
    r = _cli([typed, "--out", "x"], tmp_path)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and meant in lines[0] and typed in lines[0], r.stderr


def test_the_small_defects_are_answered_in_their_units(tmp_path):
    r = _cli(["identify", "--kp", "-5"], tmp_path)
    assert r.returncode == 2 and "N·m/rad" in r.stderr and "seconds" not in r.stderr, r.stderr
    r = _cli(["devices", "--can", "virtual:x", "--duration", "0.1"], tmp_path)
    assert r.returncode == 2 and "--can virtual:x" in r.stderr and "other processes" in r.stderr, r.stderr


def test_the_package_logs_through_logging(tmp_path, caplog):
    """An embedding program hears knee_ctl's warnings through the standard logging module."""
    from knee_ctl.constraint import table_cache

    logging.getLogger("knee_ctl").propagate = True  # main() may have taken it over in this process
    with caplog.at_level(logging.WARNING, logger="knee_ctl"):
        table_cache.warn("a test warning")
    assert any(r.name.startswith("knee_ctl.") and r.getMessage() == "a test warning" for r in caplog.records)
    table_cache.WARNINGS.remove("a test warning")


def test_shell_completion_answers_when_the_shell_asks(tmp_path):
    """argcomplete's protocol: the shell sets _ARGCOMPLETE and COMP_LINE and reads fd 8."""
    pytest.importorskip("argcomplete")
    env = {**os.environ, "_ARGCOMPLETE": "1", "COMP_LINE": "knee-ctl sta", "COMP_POINT": "12", "_ARGCOMPLETE_IFS": "\n"}
    read, write = os.pipe()
    saved = os.dup(8) if _open(8) else None
    os.dup2(write, 8)
    try:
        proc = subprocess.run([sys.executable, "-m", "knee_ctl"], env=env, pass_fds=(8,), capture_output=True, text=True, timeout=60, cwd=tmp_path)
    finally:
        os.close(write)
        if saved is None:
            os.close(8)
        else:
            os.dup2(saved, 8)
            os.close(saved)
    words = [w.strip() for w in os.read(read, 65536).decode().split("\n")]
    os.close(read)
    assert proc.returncode == 0 and "stability" in words, (proc.stderr, words)


def _open(fd: int) -> bool:
    try:
        os.fstat(fd)
    except OSError:
        return False
    return True


def test_the_clis_chapters_are_the_reports():
    from knee_ctl.cli.thesis import chapters as _chapters
    from knee_ctl.thesis.reproduce import CHAPTERS

    assert _chapters() == CHAPTERS
