"""Signals to a run's launcher, with real processes (the launcher is `knee-ctl run` itself).

SIGTERM, what `timeout`, systemd and docker send, is the same safe stop as Ctrl-C. SIGKILL
leaves the launcher no say: its reaper process stops the run and removes its files. The
bounds are generous sanity bounds; the figures are printed (run with -s).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from knee_ctl import _native

pytestmark = pytest.mark.realtime


def _launch(out: Path) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "knee_ctl.cli.main", *_unpinned_run(out), "--duration", "30"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _unpinned_run(out: Path) -> list[str]:
    """`run` of the default scenario with its loops pinned to no CPU, into `out`: the signals
    are the test, and another run on this machine may hold the CPUs a pinned run needs
    (test_cpu_claims tests that)."""
    from test_foxglove_ports import _unpinned

    out.parent.mkdir(parents=True, exist_ok=True)
    return ["run", "--scenario", str(_unpinned(out.parent)), "--out", str(out)]


def _prefix_when_running(launcher: subprocess.Popen[str], out: Path, timeout_s: float = 60.0) -> str:
    """The run's DPM prefix, once its target is up and a second of it has run."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ps = subprocess.run(["pgrep", "-af", f"knee_ctl.processes.target --config {out}"], capture_output=True, text=True).stdout.split()
        mcap = out / "run.mcap"
        if "--prefix" in ps and mcap.exists() and mcap.stat().st_size > 60_000:
            time.sleep(1.0)  # the host cycling: its recording holds a second or so
            return ps[ps.index("--prefix") + 1]
        assert launcher.poll() is None, launcher.communicate()
        time.sleep(0.05)
    raise AssertionError("the run's target never started")


def _left(prefix: str) -> tuple[list[str], list[str]]:
    procs = subprocess.run(["pgrep", "-af", prefix], capture_output=True, text=True).stdout.splitlines()
    return [p for p in procs if "pgrep" not in p], [str(f) for f in _native.run_files(prefix)]


def test_sigterm_to_the_launcher_is_the_safe_stop_of_ctrl_c(tmp_path):
    out = tmp_path / "run"
    launcher = _launch(out)
    prefix = _prefix_when_running(launcher, out)
    launcher.send_signal(signal.SIGTERM)
    stdout, stderr = launcher.communicate(timeout=60)
    assert launcher.returncode == 143, stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["terminated"] and summary["interrupted"]
    assert summary["safe_state_entries"][-1]["cause"] == "stop", "the last word to the robot is the stop"
    assert "SIGTERM" in stdout + stderr
    assert "Traceback" not in stdout + stderr
    assert _left(prefix) == ([], [])


@pytest.mark.slow
def test_a_burst_of_ctrl_c_wherever_it_lands_still_ends_with_the_hosts_summary(tmp_path):
    """Ctrl-C pressed again and again: each lands wherever the launcher is in its loop (reading
    the host, drawing progress, watching the roles), and the run still ends as one Ctrl-C ends it."""
    out = tmp_path / "run"
    launcher = _launch(out)
    prefix = _prefix_when_running(launcher, out)
    for _ in range(20):
        launcher.send_signal(signal.SIGINT)
        time.sleep(0.013)
    stdout, stderr = launcher.communicate(timeout=90)
    assert launcher.returncode == 130, stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and summary.get("complete") is not False, "the host's summary, not one salvaged from the recording"
    assert summary["safe_state_entries"][-1]["cause"] == "stop"
    assert "Traceback" not in stdout + stderr
    assert _left(prefix) == ([], [])


@pytest.mark.slow
def test_sigkill_to_the_launcher_leaves_no_process_and_no_file_of_the_run(tmp_path):
    out = tmp_path / "run"
    launcher = _launch(out)
    prefix = _prefix_when_running(launcher, out)
    procs, files = _left(prefix)
    assert any("knee_ctl.processes.host" in p for p in procs) and files
    time.sleep(2.0)  # the recording holds some seconds of the run
    t0 = time.monotonic()
    os.kill(launcher.pid, signal.SIGKILL)
    launcher.communicate(timeout=10)
    while _left(prefix) != ([], []) and time.monotonic() - t0 < 20:
        time.sleep(0.05)
    gone_s = time.monotonic() - t0
    print(f"\n[launcher SIGKILL] processes and files of the run gone after {gone_s:.2f} s")
    assert _left(prefix) == ([], []), _left(prefix)
    # What the host recorded up to the kill is still a run folder.
    assert (out / "scenario.json").exists()
    # The next command on the folder writes the summary the launcher could not, marked incomplete.
    r = subprocess.run([sys.executable, "-m", "knee_ctl.cli.main", "export", str(out)], capture_output=True, text=True, timeout=120)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and "launcher" in summary["incomplete_cause"], summary.get("incomplete_cause")
    assert summary["duration_s"] > 1.0, ("built from what run.mcap holds up to the kill", summary["derived"])
    assert "marked incomplete" in r.stderr, r.stderr


def _pid_of(role: str, out: Path) -> int:
    ps = subprocess.run(["pgrep", "-f", f"knee_ctl.processes.{role} --config {out}"], capture_output=True, text=True).stdout.split()
    assert ps, f"no {role} process"
    return int(ps[0])


def _reaper_pid(prefix: str) -> int:
    ps = subprocess.run(["pgrep", "-f", f"knee_ctl.processes.reaper --prefix {prefix}"], capture_output=True, text=True).stdout.split()
    assert ps, "no reaper"
    return int(ps[0])


@pytest.mark.slow
@pytest.mark.parametrize(
    ("role", "sig", "named"),
    [
        ("host", signal.SIGTERM, "host stopped by SIGTERM"),
        ("handpiece", signal.SIGTERM, "handpiece"),
        ("recorder", signal.SIGTERM, "recorder stopped by SIGTERM"),
        ("reaper", signal.SIGKILL, "reaper killed by SIGKILL"),
        ("recorder", signal.SIGSTOP, "recorder stopped (SIGSTOP"),
    ],
)
def test_a_child_the_launcher_did_not_stop_is_named_and_the_run_fails(tmp_path, role, sig, named):
    """A role's death or stop that the launcher did not ask for: named on stderr and in the
    summary's process_events (role, what, time), and the run's exit code is 1."""
    out = tmp_path / "run"
    launcher = subprocess.Popen([sys.executable, "-m", "knee_ctl.cli.main", *_unpinned_run(out), "--duration", "4"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    prefix = _prefix_when_running(launcher, out)
    pid = _reaper_pid(prefix) if role == "reaper" else _pid_of(role, out)
    os.kill(pid, sig)
    if sig == signal.SIGSTOP:
        time.sleep(1.0)
        os.kill(pid, signal.SIGCONT)
    _, stderr = launcher.communicate(timeout=90)
    assert launcher.returncode == 1, (launcher.returncode, stderr[-2000:])
    assert named in stderr, stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    failures = [e for e in summary["process_events"] if not e["expected"]]
    assert any(named in f"{e['role']} {e['event']}" and e["time_s"] > 0 for e in failures), summary["process_events"]
    assert "Traceback" not in stderr
    print(f"\n[{role} {sig.name}] exit {launcher.returncode}: {summary['failures']}")


@pytest.mark.slow
def test_a_killed_host_still_leaves_a_summary_from_the_recording(tmp_path):
    out = tmp_path / "run"
    launcher = _launch(out)
    _prefix_when_running(launcher, out)
    os.kill(_pid_of("host", out), signal.SIGKILL)
    _, stderr = launcher.communicate(timeout=90)
    assert launcher.returncode == 1
    assert "host killed by SIGKILL" in stderr, stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and "host" in summary["incomplete_cause"]
    assert summary["duration_s"] > 0.5
    assert any(e["role"] == "host" and e["event"] == "killed by SIGKILL" and not e["expected"] for e in summary["process_events"])
    print(f"\n[host SIGKILL] summary from run.mcap: {summary['duration_s']:.2f} s, cause: {summary['incomplete_cause']}")


def test_a_disk_without_room_for_the_run_refuses_it_before_it_starts(tmp_path, monkeypatch):
    """Twice what the run may write must be free on the run folder's disk, or the run is
    refused in one line with the figures, before any process starts."""
    import shutil

    from knee_ctl.config import scenario
    from knee_ctl.processes import launcher

    usage = shutil.disk_usage(tmp_path)
    assert launcher.space_problem(tmp_path, 10.0) is None or usage.free < 2 * launcher.RUN_BYTES_PER_S * 10
    monkeypatch.setattr(shutil, "disk_usage", lambda _: usage._replace(free=20_000_000))
    line = launcher.space_problem(tmp_path, 10.0)
    assert line is not None and "20 MB free" in line and "a 10 s run needs 50 MB" in line and "--out" in line, line
    assert "an hour of live run needs 7200 MB" in (launcher.space_problem(tmp_path, None) or "")
    with pytest.raises(launcher.RunError, match="MB free on its disk"):
        launcher.run(scenario.load(), 10.0, tmp_path / "run")
    assert not (tmp_path / "run" / "scenario.json").exists(), "nothing was started or written"
