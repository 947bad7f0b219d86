"""The reaper (``python -m knee_ctl.processes.reaper``): what ends a run whose launcher died.

The launcher starts it first, in a session of its own, and writes each role's process id to
its stdin as it spawns it. A launcher that ends well writes ``done``; a launcher that is
killed (``kill -KILL``, an OOM kill) closes the pipe without it. Then the reaper stops the run
as the launcher would have: SIGTERM to the host, whose STOP sends the target to the safe state
(the handpiece and the live view follow the target's final state), SIGTERM to whatever is
left, SIGKILL after that, and last it removes the run's shared-memory files. All within
``REAP_S``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import time

from knee_ctl import _native

#: The host's own stop (STOP → the target's final state) gets this long before the others are signalled.
HOST_STOP_S = 0.8
#: Everything is gone (processes and files) this long after the launcher died.
REAP_S = 1.6


def _alive(pid: int) -> bool:
    try:
        done, _ = os.waitpid(pid, os.WNOHANG)  # only our own children can be reaped this way
        if done:
            return False
    except ChildProcessError:
        pass
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _signal(pids: list[int], sig: int) -> None:
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, sig)


def _wait(pids: list[int], until: float) -> list[int]:
    left = pids
    while left and time.monotonic() < until:
        time.sleep(0.02)
        left = [p for p in left if _alive(p)]
    return [p for p in left if _alive(p)]


def reap(prefix: str, roles: dict[str, int], t0: float) -> None:
    """Stops the run's processes and removes its files."""
    pids = list(roles.values())
    if "host" in roles:
        _signal([roles["host"]], signal.SIGTERM)
        pids = _wait(pids, t0 + HOST_STOP_S)
    _signal(pids, signal.SIGTERM)
    pids = _wait(pids, t0 + REAP_S - 0.3)
    _signal(pids, signal.SIGKILL)
    _wait(pids, t0 + REAP_S)
    for _ in range(10):
        try:
            _native.remove_run_files(prefix)
            return
        except _native.DpmError:
            time.sleep(0.02)  # a killed process's node is seen dead a moment later


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="knee_ctl.processes.reaper", description=__doc__)
    ap.add_argument("--prefix", required=True, help="the run's DPM prefix")
    args = ap.parse_args(argv)
    # Ctrl-C at the terminal is the launcher's to handle; the reaper waits for its word.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    roles: dict[str, int] = {}
    print("ready", flush=True)
    for line in sys.stdin:
        words = line.split()
        if words == ["done"]:
            return 0
        if len(words) == 2 and words[1].isdigit():
            roles[words[0]] = int(words[1])
    reap(args.prefix, roles, time.monotonic())
    return 0


if __name__ == "__main__":
    sys.exit(main())
