"""knee-ctl run with real processes over real shared memory."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from knee_ctl import _native
from knee_ctl.run_folder.write import STAGE_CUT, STAGE_DERIVE, STAGE_MEASURE, STAGE_WRITE

pytestmark = pytest.mark.realtime


def test_run_with_two_processes(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "knee_ctl.cli.main", "run", "--duration", "3", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    # Commands really flowed: the command in force changed through most host cycles.
    assert s["host_cycles"] > 0.8 * 3.0 / s["ts1_s"]
    assert s["commands_in_force"] > 0.8 * s["host_cycles"]
    assert s["commands_rejected"] == 0
    assert s["telemetry_gaps"] == 0
    assert s["max_penetration_mm"] < 2.0
    assert s["safe_state_entries"][-1]["cause"] == "stop"
    # Both processes are gone and the run's shared memory with them.
    prefix = s["dpm_prefix"]
    assert _native.run_files(prefix) == []
    ps = subprocess.run(["pgrep", "-f", prefix], capture_output=True, text=True)
    assert ps.stdout.strip() == "", f"a process of the run is still alive: {ps.stdout}"


@pytest.mark.slow
def test_the_processes_of_a_run_are_one_per_role_and_a_reader_left_attached_does_not_fail_it(tmp_path):
    """The target, host and handpiece run as their own processes; a reader (here this test's
    own port) still attached when the run ends changes nothing of how it ends."""
    import threading
    import time

    from knee_ctl.config import scenario
    from knee_ctl.processes.launcher import new_prefix, run

    prefix = new_prefix()
    result: dict = {}
    said: list[dict] = []

    def launch():
        try:
            result["summary"] = run(scenario.load(), 2.0, tmp_path / "run", prefix=prefix, progress=said.append)
        except Exception as e:  # noqa: BLE001 (handed to the test's thread, which asserts on it)
            result["error"] = e

    t = threading.Thread(target=launch)
    t.start()
    reader = None
    deadline = time.monotonic() + 30
    while reader is None and time.monotonic() < deadline:
        try:
            reader = _native.ReaderPort(prefix, "test-reader")
        except _native.DpmError:
            time.sleep(0.05)
    assert reader is not None, "the run's DPM never opened"
    while reader.latest_state() is None and time.monotonic() < deadline:
        reader.wait(0.1)
    roles = subprocess.run(["pgrep", "-af", prefix], capture_output=True, text=True).stdout
    for module in ("knee_ctl.processes.target", "knee_ctl.processes.host", "knee_ctl.processes.handpiece", "knee_ctl.processes.recorder"):
        assert module in roles, f"no {module} process in:\n{roles}"
    t.join(60)
    assert "error" not in result, result.get("error")
    s = result["summary"]
    causes = [e["cause"] for e in s["safe_state_entries"]]
    # It ends in the stop. Before it, only a watchdog the host re-arms from may show: a stall
    # of the shared VM longer than the watchdog (it happened once in CI, with other work on
    # both cores), which is the watchdog working, not the reader.
    assert causes[-1] == "stop" and set(causes[:-1]) <= {"watchdog"}, causes
    assert "shared memory was left" in s["dpm_cleanup"]
    del reader
    _native.remove_run_files(prefix)
    # After the ticks, the progress display hears each stage of the end of the run, in order;
    # the tables are derived while the host measures the cut, once the recorder has closed
    # run.mcap (or, if it was slow to, at the end), and every tick is measured from them.
    stages = [m["stage"] for m in said if "stage" in m]
    assert stages in (
        ["stopping the target", STAGE_CUT, STAGE_DERIVE, "stopping the processes", STAGE_MEASURE, STAGE_WRITE],
        ["stopping the target", STAGE_CUT, "stopping the processes", STAGE_DERIVE, STAGE_MEASURE, STAGE_WRITE],
    ), stages
    assert s["derived"]["telemetry_rows"] == s["ticks"] and s["derived"]["recording_complete"]
    assert all("stage" in m for m in said[said.index({"stage": "stopping the target"}) :]), "no tick's progress after the stop"


def test_a_bad_scenario_fails_before_anything_starts(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("seed = 1\n[rates]\nts1_ms = 1.0\nts2_us = 2000.0\n")
    proc = subprocess.run([sys.executable, "-m", "knee_ctl.cli.main", "run", "--scenario", str(bad), "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "Ts2" in proc.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_a_dead_target_fails_the_run_with_a_clear_message(tmp_path):
    """SIGKILL the target mid-run: knee-ctl run reports it and exits non-zero; nothing is left."""
    import os
    import signal
    import time

    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "knee_ctl.cli.main", "run", "--duration", "30", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    target = None
    deadline = time.monotonic() + 60
    while target is None and time.monotonic() < deadline:
        time.sleep(0.2)
        ps = subprocess.run(["pgrep", "-af", f"knee_ctl.processes.target --config {out}"], capture_output=True, text=True)
        target = ps.stdout.split() or None
    assert target is not None, "the target never started"
    pid, prefix = int(target[0]), target[target.index("--prefix") + 1]
    time.sleep(1.0)
    os.kill(pid, signal.SIGKILL)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert "target killed by SIGKILL" in stderr, stderr[-2000:]
    assert subprocess.run(["pgrep", "-f", prefix], capture_output=True, text=True).stdout.strip() == ""
    assert _native.run_files(prefix) == []


@pytest.mark.slow
def test_the_target_process_writes_the_workpiece_after_its_loop_and_the_host_measures_the_cut(tmp_path):
    """The workpiece lives in the target process (the simulated rig's): once its loop has ended
    it writes workpiece.npz beside the configuration, and the host's summary measures the cut."""
    import numpy as np

    from knee_ctl.run_folder.workpiece import FILE_NAME

    out = tmp_path / "run"
    (out).mkdir()
    np.savez(out / FILE_NAME, stale=np.zeros(1))  # an earlier run's: not this one's (--force: the folder is reused)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "knee_ctl.cli.main",
            "run",
            "--scenario",
            str(Path(__file__).parent.parent / "knee_ctl" / "scenarios" / "cut_groove.toml"),
            "--duration",
            "3",
            "--out",
            str(out),
            "--force",
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    cut = json.loads((out / "summary.json").read_text())["cut"]
    assert "error" not in cut, cut
    assert cut["removed_mm3"] > 0 and cut["coverage"] > 0 and cut["overcut_max_mm"] < 1.0
    assert cut["peak_cutting_force_n"] > 0
    with np.load(out / FILE_NAME) as d:
        assert set(d.files) >= {"initial", "final", "origin_m", "voxel_m", "shape"}
        assert int(np.sum((d["initial"] != 0) & (d["final"] == 0))) > 0
