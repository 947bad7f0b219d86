"""``knee-ctl bench memory``: each process's memory over a real run with the recorder and the
Foxglove viewer (60 s; ``--quick`` 15 s).

Every SAMPLE_S the resident set (VmRSS in /proc) of the host, the target, the handpiece, the
recorder and the viewer; after WARMUP_FRACTION of the run (imports, first allocations, the
loops' arrays), the growth as a least-squares slope, MB/s, and the resident set at the start
and the end of that window. A bounded process grows by ~0 MB/s; one that keeps what it reads
grows in proportion to the run.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from knee_ctl.config import scenario
from knee_ctl.processes.launcher import run as launch

RUN_S, RUN_S_QUICK = 60.0, 15.0
SAMPLE_S = 0.5
WARMUP_FRACTION = 0.25
ROLES = ("host", "target", "handpiece", "recorder", "viewer")
#: Memory is no timing: the loops are pinned to no CPU, so another run's CPUs do not refuse it.
UNPINNED = {"realtime": {"target_cpu": "none", "host_cpu": "none"}}


def _role(pid: int) -> str | None:
    """The run's role of process `pid`, from its command line."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    words = [a.decode(errors="replace") for a in argv]
    module = next((w.rsplit(".", 1)[1] for w in words if w.startswith("knee_ctl.processes.")), None)
    if module == "recorder":
        return "recorder" if "--out" in words else "viewer"
    return module if module in ROLES else None


def _rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _children(pid: int) -> list[int]:
    """Children of every thread of `pid` (the launcher spawns from its own thread)."""
    kids = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            kids += [int(k) for k in (task / "children").read_text().split()]
        except OSError:
            continue
    return kids


def run(out: Path, quick: bool = False) -> dict[str, Any]:
    duration = RUN_S_QUICK if quick else RUN_S
    import os

    result: dict[str, Any] = {}

    def go() -> None:
        try:
            result["summary"] = launch(scenario.load(overrides=UNPINNED), duration, out / "memory_run", foxglove_port=0)
        except Exception as e:  # noqa: BLE001 (said below, with the run's own words)
            result["error"] = f"{type(e).__name__}: {e}"

    thread = threading.Thread(target=go, daemon=True)
    thread.start()
    samples: dict[str, list[tuple[float, float]]] = {r: [] for r in ROLES}
    t0: float | None = None
    while thread.is_alive():
        now = time.monotonic()
        pids = {r: p for p in _children(os.getpid()) if (r := _role(p)) is not None}
        if "target" in pids and t0 is None:
            t0 = now
        if t0 is not None:
            for r, p in pids.items():
                if (mb := _rss_mb(p)) is not None:
                    samples[r].append((now - t0, mb))
        time.sleep(SAMPLE_S)
    thread.join()
    if "summary" not in result:
        raise RuntimeError(f"the memory run failed: {result.get('error')}")
    figures: dict[str, Any] = {}
    for r, s in samples.items():
        a = np.array([x for x in s if x[0] >= WARMUP_FRACTION * duration and x[0] <= duration], dtype=float).reshape(-1, 2)
        if len(a) < 3:
            figures[r] = {"samples": len(a)}
            continue
        slope = float(np.polyfit(a[:, 0], a[:, 1], 1)[0])
        figures[r] = {
            "samples": len(a),
            "rss_mb_start": round(float(a[0, 1]), 2),
            "rss_mb_end": round(float(a[-1, 1]), 2),
            "slope_mb_s": round(slope, 4),
            "window_s": round(float(a[-1, 0] - a[0, 0]), 1),
        }
    return {"run_s": duration, "sample_s": SAMPLE_S, "warmup_fraction": WARMUP_FRACTION, "processes": figures}
