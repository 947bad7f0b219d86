"""What the reader and device roles (handpiece, live view, recorder) do alike: the two flags
every one takes, its start (signals, the run's configuration, off the host's CPU, its
niceness) and its last word to the launcher, one JSON line: its report, or its error with an
exit code (3 for the shared memory; the role names its own)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from knee_ctl import _native
from knee_ctl.config.scenario import Resolved, ScenarioError, read_resolved
from knee_ctl.processes.cpus import keep_off_the_host_cpu
from knee_ctl.processes.stop import Stop

#: The host's exit code when its target ended or fell silent under it: its end follows the
#: target's, and the launcher names the target's first.
TARGET_LOST = 4


def emit(**kw: Any) -> None:
    print(json.dumps(kw), flush=True)


def parser(module: str, doc: str | None) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=module, description=doc)
    ap.add_argument("--config", required=True, type=Path, help="resolved scenario (scenario.json)")
    ap.add_argument("--prefix", required=True, help="the run's DPM prefix")
    add_config_sha256(ap)
    return ap


def add_config_sha256(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--config-sha256", default=None, help="the SHA-256 of scenario.json as the launcher wrote it: any other file is refused")


def read_config(config: Path, sha256: str | None) -> Resolved:
    """The run's configuration, or the one-line error to the launcher and exit 2."""
    try:
        return read_resolved(config, sha256)
    except ScenarioError as e:
        emit(error=f"scenario: {e}")
        sys.exit(2)


def start(config: Path, role: str, nice: int = 0, sha256: str | None = None) -> Resolved:
    """Ctrl-C and SIGTERM end the role's loop; the run's configuration; off the host's CPU."""
    Stop.install()
    resolved = read_config(config, sha256)
    keep_off_the_host_cpu(role, resolved.realtime.host_cpu)
    if nice:
        os.nice(nice)
    return resolved


def finish(work: Callable[[], dict[str, Any] | None], report_key: str | None, refusals: tuple[tuple[type[Exception], str, int], ...]) -> int:
    """Runs `work`; emits its report under `report_key`, or the error that stopped it."""
    try:
        report = work()
    except _native.DpmError as e:
        emit(error=f"shared memory: {e}")
        return 3
    except tuple(t for t, _, _ in refusals) as e:
        label, code = next((lbl, c) for t, lbl, c in refusals if isinstance(e, t))
        emit(error=f"{label}: {e}")
        return code
    if report_key is not None:
        emit(**{report_key: report, "signal": Stop.caught})
    elif Stop.caught is not None:
        emit(signal=Stop.caught)
    return 0
