"""``knee-ctl bench jitter``: the target loop's lateness and period against the machine's floor.

The floor is a cyclictest-style loop: clock_nanosleep to an absolute deadline, note the
wake-up. It runs in the same thread, with the same priority and CPU, in blocks alternating
with blocks of the target's own loop (rig, commands, law, DPM publishing), so both see the
same machine. Also: the compute of one tick, and how it grows from 1 to 10 kHz.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from bench.common import arming_command, at_rate, default_resolved, plot_histograms, strip
from knee_ctl import _native
from knee_ctl.config.scenario import Resolved, native_world


def measure(resolved: Resolved, rate_hz: float, seconds: float, blocks: int = 8) -> dict[str, Any]:
    r = at_rate(resolved, rate_hz)
    block_ticks = max(100, int(seconds * rate_hz / (2 * blocks)))
    rt = r.realtime
    prefix = f"bench-{os.getpid()}-{int(rate_hz)}"
    # Nested distributions (lateness, period, compute per loop; the parts of a tick) by name.
    res: dict[str, Any] = _native.bench_jitter(
        native_world(r),
        prefix,
        arming_command(r),
        blocks,
        block_ticks,
        rt.spin_us,
        fifo_priority=rt.target_fifo_priority,
        cpu=rt.target_cpu,
        lock_memory=False,
    )
    _native.remove_run_files(prefix)
    knee, floor = res["knee"], res["floor"]
    return {
        "rate_hz": rate_hz,
        "target": dict(strip(knee["lateness"]), missed=res["knee_missed"]),
        "floor": dict(strip(floor["lateness"]), missed=res["floor_missed"]),
        "ratio_p99": round(knee["lateness"]["p99"] / max(floor["lateness"]["p99"], 1e-3), 3),
        "period": {"target": strip(knee["period"]), "floor": strip(floor["period"])},
        "compute": strip(knee["compute"]),
        "compute_parts": {"plant": strip(res["plant"]), "core": strip(res["core"])},
        "spin_us": rt.spin_us,
        "realtime": res["realtime"],
        "_buckets": {"target lateness": knee["lateness"]["buckets"], "floor lateness": floor["lateness"]["buckets"], "target compute": knee["compute"]["buckets"]},
    }


def run(out: Path, quick: bool = False) -> dict[str, Any]:
    # Seconds of loop per rate (target and floor blocks together), and per rate of the growth.
    seconds, growth_s = (2.0, 0.5) if quick else (8.0, 2.0)
    resolved = default_resolved()
    results = [measure(resolved, rate, seconds) for rate in (1600.0, 10000.0)]
    growth = []
    for rate in (1000.0, 1600.0, 5000.0, 10000.0):
        m = measure(resolved, rate, growth_s, blocks=2)
        growth.append({"rate_hz": rate, "compute": m["compute"], "plant": m["compute_parts"]["plant"], "core": m["compute_parts"]["core"]})
    for m in results:
        b = m.pop("_buckets")
        plot_histograms(out / f"jitter_{int(m['rate_hz'])}hz.png", f"tick lateness at {m['rate_hz']:.0f} Hz: target vs floor", {k: v for k, v in b.items() if "lateness" in k})
        plot_histograms(out / f"compute_{int(m['rate_hz'])}hz.png", f"tick compute at {m['rate_hz']:.0f} Hz", {"target compute": b["target compute"]})
    return {"jitter": results, "compute_growth": growth}
