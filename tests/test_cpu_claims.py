"""Two runs at once never pin their target loops to one CPU: each run's launcher claims its
CPUs (an flock per CPU, held for the run); another run's CPU is avoided when one is free, else
the run is refused in one line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from knee_ctl.processes.cpus import CpuHeld, claim_cpus


@pytest.fixture(autouse=True)
def own_lock_dir(tmp_path, monkeypatch):
    d = tmp_path / "runtime"
    d.mkdir(mode=0o700)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(d))


def test_a_held_cpu_is_avoided_or_the_run_refused_and_released_when_the_run_ends():
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        pytest.skip("needs two CPUs")
    target, host = cpus[-1], cpus[0]
    got, first = claim_cpus(target, host, "run A")
    assert got == target and not first.notes
    # Run B wants the same: the target's CPU is A's, and the only other is A's host's.
    if len(cpus) == 2:
        with pytest.raises(CpuHeld, match=rf"CPU {target} is held by run A.*no other CPU is free"):
            claim_cpus(target, host, "run B")
    else:
        moved, second = claim_cpus(target, host, "run B")
        assert moved not in (target, host) and "held by run A" in second.notes[0]
        second.release()
    # Without a host CPU of its own the target moves to the free one, and says so.
    if len(cpus) == 2:
        first.release()
        _, a = claim_cpus(target, None, "run A")
        moved, b = claim_cpus(target, None, "run B")
        assert moved == host and f"CPU {target} is held by run A; the target runs on CPU {host} instead" in b.notes[0]
        a.release()
        b.release()
    else:
        first.release()
    # Released: the next run has it.
    again, claim = claim_cpus(target, host, "run C")
    assert again == target and not claim.notes
    claim.release()


def test_a_lock_folder_others_can_write_is_refused(tmp_path, monkeypatch):
    d = tmp_path / "open"
    d.mkdir()
    os.chmod(d, 0o777)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(d))
    (d / "knee-ctl-cpus").mkdir(mode=0o777)
    os.chmod(d / "knee-ctl-cpus", 0o777)
    with pytest.raises(CpuHeld, match="not this user's own"):
        claim_cpus(1, 0, "run A")


@pytest.mark.slow
@pytest.mark.realtime
def test_a_second_run_at_once_is_refused_while_the_first_holds_its_cpus(tmp_path):
    if len(os.sched_getaffinity(0)) != 2:
        pytest.skip("the refusal is for a machine of two CPUs (more: the second run moves)")
    env = {**os.environ}
    a = subprocess.Popen([sys.executable, "-m", "knee_ctl.cli.main", "run", "--duration", "4", "--out", str(tmp_path / "a")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 60
    while not subprocess.run(["pgrep", "-f", f"knee_ctl.processes.target --config {tmp_path / 'a'}"], capture_output=True).stdout and time.monotonic() < deadline:
        time.sleep(0.1)
    b = subprocess.run([sys.executable, "-m", "knee_ctl.cli.main", "run", "--duration", "2", "--out", str(tmp_path / "b")], capture_output=True, text=True, env=env, timeout=120)
    _, a_err = a.communicate(timeout=120)
    assert b.returncode == 1, b.stderr
    line = [ln for ln in b.stderr.splitlines() if "held by" in ln]
    assert line and str(tmp_path / "a") in line[0] and "Traceback" not in b.stderr, b.stderr
    assert a.returncode == 0, a_err[-2000:]
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["max_penetration_mm"] < 1.0
    print(f"\n[two runs] the second refused: {line[0]}")
