"""Every signal to every role of a real run: SIGTERM, SIGKILL and a stop (SIGSTOP, a stall of
STALL_S, then SIGCONT) to the host, the target, the handpiece, the recorder, the Foxglove
viewer, the reaper and the launcher. Each case gives the run's exit code, the cause its
summary names and its `recording_complete`; a killed launcher's summary is the one the next
command on the folder writes. Run with -s for the table."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_foxglove_ports import _unpinned
from test_signals import _prefix_when_running, _reaper_pid

pytestmark = [pytest.mark.realtime, pytest.mark.slow]

ROLES = ("host", "target", "handpiece", "recorder", "viewer", "reaper", "launcher")
SIGNALS = (signal.SIGTERM, signal.SIGKILL, signal.SIGSTOP)
STALL_S = 2.5  # longer than the host's and the handpiece's silence limits (2 s)


def _pid(role: str, out: Path, prefix: str, launcher: subprocess.Popen[str]) -> int:
    if role == "launcher":
        return launcher.pid
    if role == "reaper":
        return _reaper_pid(prefix)
    module = "recorder" if role == "viewer" else role
    lines = subprocess.run(["pgrep", "-af", f"knee_ctl.processes.{module} --config {out}"], capture_output=True, text=True).stdout.splitlines()
    if module == "recorder":  # the viewer is the recorder's module without --out
        lines = [p for p in lines if ("--out" in p) == (role == "recorder")]
    assert lines, f"no {role} process"
    return int(lines[0].split()[0])


def _queued_lost(summary: dict) -> int:
    losses = summary.get("recording_losses") or {}
    return sum(int(e.get("lost") or e.get("lost_at_least") or 0) for name, e in losses.items() if name != "handpiece")


@pytest.mark.parametrize("sig", SIGNALS, ids=[s.name for s in SIGNALS])
@pytest.mark.parametrize("role", ROLES)
def test_every_signal_to_every_role_is_named_and_the_recording_says_what_it_lost(tmp_path, role, sig):
    out = tmp_path / "run"
    extra = ["--foxglove", "--port", "0"] if role == "viewer" else []
    # Unpinned: the machine's other runs may hold the target's CPU (a pinned run is refused it).
    argv = ["run", "--scenario", str(_unpinned(tmp_path)), "--duration", "5", "--out", str(out), *extra]
    launcher = subprocess.Popen([sys.executable, "-m", "knee_ctl.cli.main", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    prefix = _prefix_when_running(launcher, out)  # the run under way: its recording holds a second or so
    pid = _pid(role, out, prefix, launcher)
    os.kill(pid, sig)
    if sig == signal.SIGSTOP:
        time.sleep(STALL_S)
        os.kill(pid, signal.SIGCONT)
    _, stderr = launcher.communicate(timeout=120)
    rc = launcher.returncode
    if role == "launcher" and sig == signal.SIGKILL:
        # Its reaper stopped the run; the next command on the folder writes the summary.
        time.sleep(3.0)
        r = subprocess.run([sys.executable, "-m", "knee_ctl.cli.main", "export", str(out)], capture_output=True, text=True, timeout=120)
        stderr += r.stderr
    assert "Traceback" not in stderr, stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    cause = summary.get("incomplete_cause") or "; ".join(summary.get("failures") or []) or ("terminated" if summary.get("terminated") else "")
    complete = summary.get("recording_complete")
    print(f"\n[{role:9} {sig.name:7}] exit {rc:4}  recording_complete {complete!s:5}  lost {_queued_lost(summary):5}  cause: {cause}")
    assert isinstance(complete, bool), summary.keys()
    # Complete means no queued channel lost a message, and the other way round.
    if "recording_losses" in summary:
        assert complete == (_queued_lost(summary) == 0 and all("lost_at_least" not in e for e in summary["recording_losses"].values())), summary["recording_losses"]
    else:
        assert not complete, "no tables could be derived: nothing shows the recording whole"
    if role == "launcher":
        expected_rc = {signal.SIGTERM: 143, signal.SIGKILL: -9, signal.SIGSTOP: 0}[sig]
        assert rc == expected_rc, (rc, stderr[-2000:])
        if sig == signal.SIGKILL:
            assert summary["complete"] is False and "launcher" in cause and not complete
        return
    if role == "reaper" and sig == signal.SIGTERM:
        assert rc == 0, "the reaper ignores SIGTERM: it waits for its launcher's word"
        return
    assert rc == 1, (rc, stderr[-2000:])
    name = {"viewer": "foxglove viewer"}.get(role, role)
    assert name in cause, (cause, summary.get("process_events"))
    assert name in stderr, stderr[-2000:]
    if role == "recorder" and sig != signal.SIGSTOP:
        assert not complete and summary["recording_losses"]["state"]["lost"] > 0, "a recorder that ended early lost the run's rest"
    if sig == signal.SIGKILL and role in ("host", "target"):
        assert not complete, "the writer died without its count: the recording cannot be shown complete"
