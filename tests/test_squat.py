"""A squatter, with real processes: a process of the same user that watches for a run's prefix
and takes the writers' slots as soon as it appears. The run cannot start, and says why in one
line that names the squatter (its pid), not the run's own writer."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from knee_ctl.processes.squat import Node, run_nodes, squat_line

pytestmark = pytest.mark.realtime

SQUATTER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from knee_ctl import _native
    from knee_ctl.processes.squat import NODES_DIR
    launcher = sys.argv[1]
    held = []
    end = time.monotonic() + 120
    while not held and time.monotonic() < end:
        for d in NODES_DIR.iterdir() if NODES_DIR.exists() else []:
            for f in d.glob(f"knee_r{launcher}-*_node.details"):
                prefix = f.name[len("knee_"):-len("_node.details")]
                for port in (_native.HandpiecePort, _native.CommandPort, _native.HandPort):
                    try:
                        held.append(port(prefix))
                    except Exception as e:
                        print("refused", port.__name__, e, flush=True)
                print("squatting", prefix, len(held), flush=True)
        time.sleep(0.002)
    time.sleep(120)
    """
)


def test_a_squatter_that_takes_the_writers_slots_is_named(tmp_path):
    from test_foxglove_ports import _unpinned

    launcher = subprocess.Popen(
        [sys.executable, "-m", "knee_ctl.cli.main", "run", "--scenario", str(_unpinned(tmp_path)), "--duration", "3", "--out", str(tmp_path / "run")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    squatter = subprocess.Popen([sys.executable, "-c", SQUATTER, str(launcher.pid)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        _, stderr = launcher.communicate(timeout=120)
    finally:
        squatter.kill()
        said, _ = squatter.communicate(timeout=10)
    assert "squatting" in said, ("the squatter never saw the run", said, stderr[-2000:])
    assert launcher.returncode == 1, stderr[-3000:]
    failed = [line for line in stderr.splitlines() if line.startswith("knee-ctl run failed")]
    assert len(failed) == 1 and f"pid {squatter.pid}" in failed[0] and "not this run's" in failed[0], stderr[-3000:]
    assert "Traceback" not in stderr
    print(f"\n[squatter] {failed[0]}")


def test_nodes_of_a_prefix_are_read_from_their_details(tmp_path):
    d = tmp_path / "123"
    d.mkdir()
    (d / "knee_r1-ab_node.details").write_text(f'executable = "python3.11"\nprocess = {__import__("os").getpid()}\nname = "knee-writer"\n')
    (d / "knee_r2-cd_node.details").write_text('process = 1\nname = "other run"\n')
    nodes = run_nodes("r1-ab", tmp_path)
    assert len(nodes) == 1 and nodes[0].name == "knee-writer" and "python" in nodes[0].command
    assert squat_line("r1-ab", {nodes[0].pid}, tmp_path) is None, "the run's own process is no squatter"
    line = squat_line("r1-ab", set(), tmp_path)
    assert line is not None and f"pid {nodes[0].pid}" in line and "'knee-writer'" in line
    (d / "knee_r3-ef_node.details").write_text("process = 999999999\n")
    assert run_nodes("r3-ef", tmp_path) == [], "a node whose process is gone is nobody's"
    assert isinstance(Node(1, "x", "").describe(), str)
