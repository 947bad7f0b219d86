"""Foxglove's port: the default (8765) gives way to any free one when another run, or any
program, holds it, and says so in one line; two concurrent `--foxglove` runs each serve their
own. A port given with --port is that port or a one-line refusal (test_recorder)."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from knee_ctl.cli.common import FOXGLOVE_PORT

pytestmark = pytest.mark.realtime

SCENARIOS = Path(__file__).resolve().parent.parent / "knee_ctl" / "scenarios"


def _unpinned(tmp_path: Path) -> Path:
    """The default scenario, its loops pinned to no CPU: two runs at once on a 2-CPU machine
    (a pinned second run would be refused its CPU, rightly)."""
    text = (SCENARIOS / "default.toml").read_text()
    text = re.sub(r'(?m)^target_cpu = "auto"', 'target_cpu = "none"', text)
    text = re.sub(r'(?m)^host_cpu = "auto"', 'host_cpu = "none"', text)
    path = tmp_path / "unpinned.toml"
    path.write_text(text)
    return path


def _start(scenario: Path, out: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "knee_ctl.cli.main", "run", "--scenario", str(scenario), "--foxglove", "--duration", "4", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _ports(text: str) -> list[int]:
    return [int(m) for m in re.findall(r"ws://127\.0\.0\.1:(\d+)", text)]


@pytest.mark.slow
def test_two_concurrent_foxglove_runs_each_serve_their_own_port(tmp_path):
    scenario = _unpinned(tmp_path)
    runs = [_start(scenario, tmp_path / f"run{i}") for i in range(2)]
    outputs = [p.communicate(timeout=180) for p in runs]
    for p, (_, stderr) in zip(runs, outputs, strict=True):
        assert p.returncode == 0, stderr[-3000:]
    ports = [_ports(o + e) for o, e in outputs]
    assert all(len(p) >= 1 for p in ports), outputs
    assert ports[0][0] != ports[1][0], f"both runs on {ports[0][0]}"
    notes = [line for _, e in outputs for line in e.splitlines() if "is taken" in line]
    print(f"\n[two --foxglove runs] ports {ports[0][0]} and {ports[1][0]}; {notes[0] if notes else 'no collision: 8765 was not free for either'}")


@pytest.mark.slow
def test_the_default_port_taken_gives_way_to_a_free_one_with_a_note(tmp_path):
    with socket.socket() as busy:
        busy.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            busy.bind(("127.0.0.1", FOXGLOVE_PORT))
        except OSError:
            pass  # another program holds it already: the run must give way all the same
        else:
            busy.listen()
        p = _start(_unpinned(tmp_path), tmp_path / "run")
        stdout, stderr = p.communicate(timeout=180)
    assert p.returncode == 0, stderr[-3000:]
    notes = [line for line in stderr.splitlines() if f"port {FOXGLOVE_PORT} is taken" in line]
    assert len(notes) == 1, stderr[-3000:]
    port = _ports(stdout + stderr)[0]
    assert port != FOXGLOVE_PORT and str(port) in notes[0], (port, notes)
    print(f"\n[{FOXGLOVE_PORT} taken] {notes[0]}")
