"""A disk that fills during a run, on a real tmpfs: the recorder stops writing, the run ends with
the robot in the safe state, the summary that cannot be written is printed with what was lost,
and the exit is 1 with one line; no traceback. The cut run.mcap reads back as far as its data
goes, and once there is room again `export` and `report` work on the folder."""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from knee_ctl.recording import channels as ch
from knee_ctl.recording.mcap_reader import read_recording

pytestmark = pytest.mark.realtime


@contextlib.contextmanager
def _tmpfs(path: Path, size: str) -> Iterator[Path]:
    path.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"a tmpfs cannot be mounted here ({r.stderr.strip() or r.returncode}): the full disk needs one")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def _fill(disk: Path) -> Path:
    """Writes zeros until the disk has no byte left."""
    filler = disk / "filler"
    with open(filler, "wb") as f, contextlib.suppress(OSError):
        while True:
            f.write(b"\0" * (1 << 20))
            f.flush()
    return filler


def _knee(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "knee_ctl.cli.main", *args], capture_output=True, text=True, timeout=timeout)


def test_a_disk_too_small_for_the_run_refuses_it_in_one_line(tmp_path):
    with _tmpfs(tmp_path / "small", "2m") as disk:
        r = _knee("run", "--duration", "5", "--out", str(disk / "run"))
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert "MB free on its disk" in r.stderr and "--out" in r.stderr, r.stderr
    print(f"\n[2 MB tmpfs] {next(line for line in r.stderr.splitlines() if 'MB free' in line)}")


@pytest.mark.slow
def test_a_disk_that_fills_during_the_run_stops_the_recording_cleanly_and_says_what_was_lost(tmp_path):
    with _tmpfs(tmp_path / "disk", "64m") as disk:
        out = disk / "run"
        p = subprocess.Popen([sys.executable, "-m", "knee_ctl.cli.main", "run", "--duration", "8", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        mcap = out / "run.mcap"
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not (mcap.exists() and mcap.stat().st_size > 100_000):
            assert p.poll() is None, p.communicate()
            time.sleep(0.1)
        filler = _fill(disk)  # another process takes the rest of the disk
        stdout, stderr = p.communicate(timeout=120)
        assert p.returncode == 1, stderr[-3000:]
        assert "Traceback" not in stderr + stdout, stderr[-3000:]
        failed = [line for line in stderr.splitlines() if line.startswith("knee-ctl run failed")]
        assert len(failed) == 1 and "the disk of" in failed[0] and "is full" in failed[0], stderr[-2000:]
        assert "recorder exited with code 8" in stderr
        small = next(json.loads(line)["summary"] for line in stdout.splitlines() if line.startswith('{"summary"'))
        assert small["recording_complete"] is False and small["recording_losses"]["state"]["lost"] > 0, small
        assert small["safe_state_entries"][-1]["cause"] == "stop", "the run ended with the robot in the safe state"
        assert small["duration_s"] < 7.0, "the run ended when its recording stopped"
        assert not [f.name for f in out.iterdir() if f.stat().st_size == 0 or f.name.endswith(".partial")], "no empty or half file left"
        # The cut file reads back up to its last whole chunk: every tick in it, no hole.
        rec = read_recording(mcap)
        ticks = [m["tick"] - m["overruns"] for m in rec.messages(ch.STATE_TOPIC)]
        # (How many depends on the chunks' size and compression, not on the test: some hundreds.)
        assert len(ticks) > 100 and ticks == list(range(ticks[0], ticks[0] + len(ticks))), "every tick up to the cut"
        assert small["recording_losses"]["state"]["recorded"] == len(ticks), (small, len(ticks))
        # With room again, the folder's commands work on it.
        filler.unlink()
        export = _knee("export", str(out))
        assert export.returncode == 0 and "Traceback" not in export.stderr, export.stderr[-2000:]
        report = _knee("report", str(out))
        assert report.returncode == 0 and (out / "report.html").exists(), report.stderr[-2000:]
        summary = json.loads((out / "summary.json").read_text())
        assert summary["complete"] is False and summary["recording_complete"] is False
    print(f"\n[full disk] {failed[0]}\n  lost: {small['recording_losses']}\n  run.mcap read back: {len(ticks)} ticks ({rec.cut})")
