"""Helpers for the fault-injection tests: start the target and host of a run by hand, and
watch the target's state through a third DPM port, as any iceoryx2 client could."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from knee_ctl import _native
from knee_ctl.config import scenario
from knee_ctl.processes.launcher import new_prefix
from knee_ctl.wire.messages import COL, StateView


class Run:
    """A target and a host process of one run, and an observer on the run's DPM."""

    def __init__(self, tmp: Path, duration_s: float = 30.0, resolved: scenario.Resolved | None = None, own_host: bool = False, recorder: bool = False):
        """With `own_host` no host process starts: the test's own `writer` (a CommandPort) is
        the run's one command writer. With `recorder`, the recorder process writes run.mcap."""
        self.prefix = new_prefix()
        self.out = tmp / "run"
        self.out.mkdir(parents=True)
        self.resolved = resolved or scenario.load()
        self.config = self.out / "scenario.json"
        scenario.write_resolved(self.config, self.resolved)
        py = sys.executable
        self.procs: list[subprocess.Popen] = []
        handpiece = "none"
        if recorder:  # as the launcher does: the recorder first, so it records every tick
            self.recorder = subprocess.Popen(
                [py, "-m", "knee_ctl.processes.recorder", "--config", str(self.config), "--prefix", self.prefix, "--out", str(self.out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
            )
            _wait_ready(self.recorder)
            self.procs.append(self.recorder)
        if self.resolved.peripherals.can != "none":  # as the launcher does: the CAN bus in its own process, first
            self.handpiece = subprocess.Popen(
                [py, "-m", "knee_ctl.processes.handpiece", "--config", str(self.config), "--prefix", self.prefix, "--out", str(self.out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
            )
            handpiece = _wait_ready(self.handpiece)["handpiece"]
            self.procs.append(self.handpiece)
        if own_host:
            self.writer = _native.CommandPort(self.prefix, "test-host")
            self.command_writer = self.writer.publisher_id
        else:
            self.host = subprocess.Popen(
                [py, "-m", "knee_ctl.processes.host", "--config", str(self.config), "--prefix", self.prefix, "--out", str(self.out), "--duration", str(duration_s), "--handpiece-writer", handpiece],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            #: The host's command publisher: the one writer the target takes commands from.
            self.command_writer = _wait_ready(self.host)["command"]
            self.procs.insert(0, self.host)
        gates = ["--command-writer", self.command_writer, "--handpiece-writer", handpiece]
        self.target = subprocess.Popen(
            [py, "-m", "knee_ctl.processes.target", "--config", str(self.config), "--prefix", self.prefix, "--max-s", str(duration_s + 30), *gates],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        _wait_ready(self.target)
        self.procs.append(self.target)
        self.observer = _native.ReaderPort(self.prefix, "observer")

    def state(self, timeout_s: float = 2.0) -> StateView:
        """The newest state (waits for one)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.observer.wait(0.05)
            row = self.observer.latest_state()
            if row is not None:
                return StateView(row)
        raise AssertionError("no state from the target")

    def wait_for(self, predicate, timeout_s: float, what: str) -> StateView:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            s = self.state()
            if predicate(s):
                return s
        raise AssertionError(f"timed out waiting for {what}")

    def stop(self) -> dict:
        """Ends the run's processes; returns the target's final report (its last JSON line)."""
        report: dict = {}
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
            if p is self.target:
                for line in p.stdout.read().splitlines():  # type: ignore[union-attr]
                    if line.startswith("{") and "final_tick" in line:
                        report = json.loads(line)
            for f in (p.stdout, p.stderr):
                f.close()  # type: ignore[union-attr]
        del self.observer
        if hasattr(self, "writer"):
            del self.writer
        _native.remove_run_files(self.prefix)
        return report


def _wait_ready(p: subprocess.Popen, timeout_s: float = 30.0) -> dict[str, str]:
    """Waits for the process's ready line; returns the publisher ids it names. A process that
    hangs without a word fails the test at the timeout, not later (select before each read)."""
    assert p.stdout is not None
    end = time.monotonic() + timeout_s
    while (left := end - time.monotonic()) > 0:
        if not select.select([p.stdout], [], [], left)[0]:
            break
        line = p.stdout.readline()
        if '"ready"' in line:
            return json.loads(line).get("publishers") or {}
        if not line and p.poll() is not None:
            raise AssertionError(f"process exited {p.returncode}: {p.stderr.read()[-2000:]}")  # type: ignore[union-attr]
    raise AssertionError(f"process not ready within {timeout_s:.0f} s")


def cutter_mm(resolved: scenario.Resolved, s: StateView) -> np.ndarray:
    """The cutter's position, mm (eq. 6.1 as the interpreter computes it)."""
    return 1e3 * np.array(scenario.build_arm(resolved).forward(s.q))


def stop_process(p: subprocess.Popen) -> None:
    os.kill(p.pid, signal.SIGSTOP)


__all__ = ["COL", "Run", "cutter_mm", "stop_process"]
