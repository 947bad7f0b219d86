"""Processes that opened a run's shared memory but are none of the run's: a squatter.

The run's prefix becomes visible when its first process opens the DPM; a process of the same
user that watches for it can open the run's services first and take the one writer slot each
admits, so that the run's own writer is refused. The services' gates keep such a process
from steering the robot (it never gets a slot's id into the target's gate), but the run
cannot start: when one of its writers is refused, the launcher looks at the nodes registered
under the run's prefix (iceoryx2's ``node.details``: the process id and the node's name) and
names every one whose process is not the run's, instead of blaming the run's own writer.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

#: Where iceoryx2 keeps each node's details (its config's root path, the DPM's default).
NODES_DIR = Path("/tmp/iceoryx2/nodes")
#: Nodes looked at, at most (the folder is every run's).
NODES_MAX = 10_000


@dataclass(frozen=True)
class Node:
    pid: int
    name: str
    command: str

    def describe(self) -> str:
        return f"pid {self.pid} ({self.command or 'gone'}) as node {self.name!r}"


def _command(pid: int) -> str:
    try:
        words = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return ""
    return " ".join(" ".join(w.decode(errors="replace") for w in words if w).split())[:80]  # one line


def run_nodes(prefix: str, nodes_dir: Path = NODES_DIR) -> list[Node]:
    """The live nodes registered under the run's `prefix`."""
    found = []
    try:
        dirs = list(nodes_dir.iterdir())[:NODES_MAX]
    except OSError:
        return []
    for d in dirs:
        details = d / f"knee_{prefix}_node.details"
        try:
            text = details.read_text(errors="replace")[:65536]
        except OSError:
            continue
        pid = re.search(r"(?m)^process\s*=\s*(\d+)", text)
        name = re.search(r'(?m)^name\s*=\s*"([^"]*)"', text)
        if pid and Path(f"/proc/{pid.group(1)}").exists():
            found.append(Node(int(pid.group(1)), name.group(1) if name else "?", _command(int(pid.group(1)))))
    return found


def squatters(prefix: str, own_pids: set[int], nodes_dir: Path = NODES_DIR) -> list[Node]:
    """The run's nodes whose process is none of `own_pids` (the launcher and its children)."""
    return [n for n in run_nodes(prefix, nodes_dir) if n.pid not in own_pids]


def squat_line(prefix: str, own_pids: set[int], nodes_dir: Path = NODES_DIR) -> str | None:
    """One line naming the processes that squat on the run's shared memory, or None."""
    found = squatters(prefix, own_pids, nodes_dir)
    if not found:
        return None
    by_pid: dict[int, list[Node]] = {}
    for n in found:
        by_pid.setdefault(n.pid, []).append(n)
    who = "; ".join(f"pid {pid} ({ns[0].command or 'gone'}) as node{'s' if len(ns) > 1 else ''} {', '.join(repr(n.name) for n in ns)}" for pid, ns in by_pid.items())
    return f"the run's shared memory was opened by a process that is not this run's, which takes its writers' slots: {who}; stop it and run again"
