"""Runs the benchmarks and writes DIR/bench.json (times in µs) and the histogram plots."""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

KINDS = ("jitter", "dpm", "host", "sim", "processes", "build", "cut", "memory")


def run(kinds: list[str], out: Path, progress: Callable[[str], None] | None = None, quick: bool = False) -> dict[str, Any]:
    """Runs `kinds` (quick: each at a small size, the same figures from fewer samples)."""
    from bench import build, cut, dpm, host, jitter, memory, processes, sim

    out.mkdir(parents=True, exist_ok=True)
    path = out / "bench.json"
    result: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {}
    result["machine"] = {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(), "when": time.strftime("%Y-%m-%dT%H:%M:%S"), "quick": quick}
    for kind in kinds:
        if progress:
            progress(kind)
        if kind == "jitter":
            result.update(jitter.run(out, quick))
        elif kind == "dpm":
            result["dpm"] = dpm.run(out, quick)
        elif kind == "host":
            result["host"] = host.run(out, quick)
        elif kind == "sim":
            result["sim"] = sim.run(out, quick)
        elif kind == "processes":
            result["processes"] = processes.run(out, quick)
        elif kind == "build":
            result["build"] = build.run(out, quick)
        elif kind == "cut":
            result["cut"] = cut.run(out, quick)
        elif kind == "memory":
            result["memory"] = memory.run(out, quick)
        path.write_text(json.dumps(result, indent=1) + "\n")
    return result
