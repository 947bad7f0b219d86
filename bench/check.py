"""``python -m bench.check DIR``: DIR/bench.json holds every benchmark's section, each with its
figures (distributions with samples in them, finite ratios against the same run's baseline)
and its plots. `make test` runs it after ``knee-ctl bench all --quick``, so a benchmark that
stops running, or stops reporting a figure, fails the tests. It checks what is reported, never
how fast: timings belong in the report, not in a pass/fail.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bench.run import KINDS
from knee_ctl import strategies

#: The figures of a distribution (bench.common.dist_us and the Rust timing's strip()).
DIST = ("p50", "p99", "p999", "max", "count")
#: Inner rates of the jitter benchmark and of its compute growth (bench/jitter.py).
JITTER_RATES_HZ = (1600.0, 10000.0)
GROWTH_RATES_HZ = (1000.0, 1600.0, 5000.0, 10000.0)


class Missing(Exception):
    """A section or figure is absent or empty; the message names it."""


def _dist(d: Any, where: str) -> None:
    if not isinstance(d, dict):
        raise Missing(f"{where}: no distribution")
    absent = [k for k in DIST if k not in d]
    if absent:
        raise Missing(f"{where}: no {', '.join(absent)}")
    if d["count"] <= 0:
        raise Missing(f"{where}: no samples (count {d['count']})")
    for k in DIST[:-1]:
        _finite(d[k], f"{where}.{k}")


def _finite(v: Any, where: str) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise Missing(f"{where} = {v!r}: not a finite number")


def _positive(v: Any, where: str) -> None:
    _finite(v, where)
    if v <= 0:
        raise Missing(f"{where} = {v!r}: not positive")


def _rates(rows: Any, rates: tuple[float, ...], where: str) -> list[dict[str, Any]]:
    if not isinstance(rows, list) or [r.get("rate_hz") for r in rows] != list(rates):
        got = [r.get("rate_hz") for r in rows] if isinstance(rows, list) else rows
        raise Missing(f"{where}: rates {got}, expected {list(rates)} Hz")
    return rows


def _jitter(report: dict[str, Any], out: Path) -> str:
    for m in _rates(report.get("jitter"), JITTER_RATES_HZ, "jitter"):
        w = f"jitter[{m['rate_hz']:g} Hz]"
        for part in ("target", "floor"):
            _dist(m.get(part), f"{w}.{part}")
            _dist(m["period"][part], f"{w}.period.{part}")
        _positive(m.get("ratio_p99"), f"{w}.ratio_p99")
        _dist(m.get("compute"), f"{w}.compute")
        for part in ("plant", "core"):
            _dist(m["compute_parts"][part], f"{w}.compute_parts.{part}")
        for png in (f"jitter_{int(m['rate_hz'])}hz.png", f"compute_{int(m['rate_hz'])}hz.png"):
            if not (out / png).is_file():
                raise Missing(f"{w}: no plot {out / png}")
    for g in _rates(report.get("compute_growth"), GROWTH_RATES_HZ, "compute_growth"):
        for part in ("compute", "plant", "core"):
            _dist(g.get(part), f"compute_growth[{g['rate_hz']:g} Hz].{part}")
    return f"jitter ({len(JITTER_RATES_HZ)} rates, each against the floor loop), compute_growth ({len(GROWTH_RATES_HZ)} rates)"


def _section(report: dict[str, Any], key: str) -> dict[str, Any]:
    section = report.get(key)
    if not isinstance(section, dict):
        raise Missing(f"{key}: no section")
    return section


def _dpm(report: dict[str, Any], out: Path) -> str:
    d = _section(report, "dpm")
    for part in ("knee", "uds", "shm_seqlock", "command_age"):
        _dist(d.get(part), f"dpm.{part}")
    for ratio in ("ratio_uds_p50", "ratio_shm_p50"):
        _positive(d.get(ratio), f"dpm.{ratio}")
    _positive(d["command_age"].get("bound_us"), "dpm.command_age.bound_us")
    _positive(d.get("sent"), "dpm.sent")
    return "dpm (knee against a UNIX socket and a seqlock, command age)"


def _host(report: dict[str, Any], out: Path) -> str:
    h = _section(report, "host")
    _positive(h.get("ts1_us"), "host.ts1_us")
    for group, names in (("strategies", strategies.NAMES), ("constraints", ("circle", "points"))):
        for name in names:
            d = h.get(group, {}).get(name)
            _dist(d, f"host.{group}.{name}")
            _positive(d.get("p99_fraction_of_ts1"), f"host.{group}.{name}.p99_fraction_of_ts1")
    _dist(h.get("lut_query"), "host.lut_query")
    sleep = h.get("after_sleep") or {}
    for part in ("cycle_hot", "cycle_after_sleep", "baseline_hot", "baseline_after_sleep"):
        _dist(sleep.get(part), f"host.after_sleep.{part}")
    _dist(h.get("mesh_query"), "host.mesh_query")
    if "mesh" not in h.get("constraints", {}):
        raise Missing("host.constraints.mesh: no figures")
    real = h.get("real_run") or {}
    compute = real.get("host_compute_us")  # as the run's summary.json gives it: p50, p99, max
    for k in ("p50", "p99", "max"):
        _finite((compute or {}).get(k), f"host.real_run.host_compute_us.{k}")
    _dist(real.get("baseline_after_sleep"), "host.real_run.baseline_after_sleep")
    _positive(real.get("ratio_p99_host_to_baseline"), "host.real_run.ratio_p99_host_to_baseline")
    # The goal's figures: the wall strategy's and the 1,000-point constraint's p99 against Ts1.
    _dist(h.get("constraints", {}).get("points_1000"), "host.constraints.points_1000")
    goal = h.get("goal") or {}
    _positive(goal.get("limit_fraction_of_ts1"), "host.goal.limit_fraction_of_ts1")
    _positive(goal.get("baseline_after_sleep_p99_fraction_of_ts1"), "host.goal.baseline_after_sleep_p99_fraction_of_ts1")
    for name in ("wall", "points_1000"):
        _positive((goal.get("p99_fraction_of_ts1") or {}).get(name), f"host.goal.p99_fraction_of_ts1.{name}")
        if not isinstance((goal.get("met") or {}).get(name), bool):
            raise Missing(f"host.goal.met.{name}: no figure")
    return f"host ({len(strategies.NAMES)} strategies, 4 constraints, the look-up table and the mesh's table; against Ts1, the wall's and 1,000 points' p99 against the goal)"


def _build(report: dict[str, Any], out: Path) -> str:
    b = _section(report, "build")
    for n, v in (b.get("points_build_s") or {"none": None}).items():
        _positive(v, f"build.points_build_s.{n}")
    for faces in ("10000",) if report.get("machine", {}).get("quick") else ("10000", "200000"):
        m = (b.get("mesh") or {}).get(faces)
        if not isinstance(m, dict):
            raise Missing(f"build.mesh.{faces}: no figures")
        for k in ("cold_s", "cached_s", "table_mb"):
            _positive(m.get(k), f"build.mesh.{faces}.{k}")
    acc = b.get("accuracy") or {}
    for k in ("max_error_mm_within_2mm", "p99_error_mm_within_2mm"):
        _finite(acc.get(k), f"build.accuracy.{k}")
    return "build (points constraints by size, mesh tables cold and cached, the table's accuracy)"


def _sim(report: dict[str, Any], out: Path) -> str:
    s = _section(report, "sim")
    for k in ("rtf", "rtf_without_can", "rtf_recording", "scipy_rtf", "speedup_vs_scipy", "speedup_vs_scipy_without_can"):
        _positive(s.get(k), f"sim.{k}")
    end = s.get("end_of_run") or {}
    for k in ("measure_s", "measure_pairwise_s", "measure_speedup", "contour_sim_0_5_s_command_s"):
        _positive(end.get(k), f"sim.end_of_run.{k}")
    rec = s.get("recording") or {}
    for k in ("state_encode_us_per_tick", "state_encode_python_us_per_tick", "state_encode_speedup"):
        _positive(rec.get(k), f"sim.recording.{k}")
    command = s.get("command") or {}
    for k in ("real_time_factor", "command_real_time_factor", "command_wall_s"):
        _positive(command.get(k), f"sim.command.{k}")
    return "sim (lockstep against scipy solve_ivp; the end of a run's measure against the pairwise one)"


def _processes(report: dict[str, Any], out: Path) -> str:
    p = _section(report, "processes")
    d = p.get("deadman", {})
    _dist(d.get("frame_to_safe_us"), "processes.deadman.frame_to_safe_us")
    if len(d.get("frame_to_safe_ticks", [])) != d.get("runs"):
        raise Missing("processes.deadman.frame_to_safe_ticks: one figure per run")
    load = p.get("live_load", {})
    for part in ("baseline", "loaded"):
        if not isinstance(load.get(part), dict):
            raise Missing(f"processes.live_load.{part}: no run")
        _positive(load[part].get("host_cycles"), f"processes.live_load.{part}.host_cycles")
        compute = load[part].get("host_compute_us")  # as the run's summary.json gives it
        for k in ("p50", "p99", "max"):
            _finite((compute or {}).get(k), f"processes.live_load.{part}.host_compute_us.{k}")
    _positive(load["loaded"].get("connections"), "processes.live_load.loaded.connections")
    _positive(load.get("ratio_cycles"), "processes.live_load.ratio_cycles")
    cost = p.get("recorder_cost", {})
    for part in ("without", "with"):
        for k in ("tick_lateness_p99_us", "host_compute_p99_us"):
            _finite((cost.get(part) or {}).get(k), f"processes.recorder_cost.{part}.{k}")
    return f"processes (dead-man over {d['runs']} real run(s); the live view with {load['loaded']['connections']} stream connections against none; runs with the recorder against without)"


def _cut(report: dict[str, Any], out: Path) -> str:
    c = _section(report, "cut")
    _positive((c.get("grid") or {}).get("voxels"), "cut.grid.voxels")
    cases = c.get("cases") or {}
    for name in ("groove", "pocket"):  # the slow closed volume ("circle") is measured without --quick only
        d = cases.get(name)
        if not isinstance(d, dict):
            raise Missing(f"cut.cases.{name}: no figures")
        for k in ("seconds", "distance_evaluations", "removed_mm3"):
            _positive(d.get(k), f"cut.cases.{name}.{k}")
    for k in ("write_s", "read_s", "mb"):
        _positive((c.get("workpiece_npz") or {}).get(k), f"cut.workpiece_npz.{k}")
    voxels = (c.get("tick") or {}).get("voxels") or {}
    for h in ("0.2", "0.1"):  # the cutting tick against the bare one, at both voxel sizes
        for k in ("bare_p50_us", "bare_p99_us", "p50_us", "p99_us", "grid_mb", "removed_mm3"):
            _positive((voxels.get(h) or {}).get(k), f"cut.tick.voxels.{h}.{k}")
        for k in ("added_p50_us", "added_p99_us"):
            _finite((voxels.get(h) or {}).get(k), f"cut.tick.voxels.{h}.{k}")
    _positive((c.get("grid_memory") or {}).get("mb"), "cut.grid_memory.mb")
    lock = c.get("lockstep") or {}
    for k in ("rtf_cutting", "rtf_without_cutting", "rtf_cutting_recorded", "rtf_without_cutting_recorded", "cutting_cost", "cutting_cost_recorded"):
        _positive(lock.get(k), f"cut.lockstep.{k}")
    return (
        f"cut (the cut against its plan on a {c['grid'].get('size_mm')} mm grid: {', '.join(cases)}; workpiece.npz written and read; "
        f"the cutting tick at 0.2 and 0.1 mm against the bare one; the 80 × 80 × 60 mm grid's memory; the groove's lockstep with and without cutting)"
    )


#: The most the host's resident set may grow over the memory run, MB/s: a bound, not a timing
#: (a host that keeps every tick grows by about 0.57 MB/s, 2 GB an hour; a bounded one by
#: the allocator's noise).
HOST_SLOPE_MAX_MB_S = 0.1


class Unbounded(Missing):
    """A process's memory grows with the run; the message names it and by how much."""


def _memory(report: dict[str, Any], out: Path) -> str:
    from bench.memory import ROLES

    m = _section(report, "memory")
    procs = m.get("processes") or {}
    for role in ROLES:
        d = procs.get(role)
        if not isinstance(d, dict) or (d.get("samples") or 0) < 3:
            raise Missing(f"memory.processes.{role}: no resident-set samples over the run")
        _finite(d.get("slope_mb_s"), f"memory.processes.{role}.slope_mb_s")
        _positive(d.get("rss_mb_end"), f"memory.processes.{role}.rss_mb_end")
    slope = procs["host"]["slope_mb_s"]
    if slope > HOST_SLOPE_MAX_MB_S:
        raise Unbounded(f"memory.processes.host.slope_mb_s = {slope:+.3f} MB/s: the host's memory grows with the run (bound {HOST_SLOPE_MAX_MB_S} MB/s); a buffer of the run is unbounded")
    growth = ", ".join(f"{r} {procs[r]['slope_mb_s']:+.3f} MB/s" for r in ROLES)
    return f"memory (each process's resident set over a {m.get('run_s')} s run: {growth})"


#: One check per benchmark kind: a benchmark added to bench.run.KINDS needs one here.
CHECKS: dict[str, Callable[[dict[str, Any], Path], str]] = {
    "jitter": _jitter,
    "dpm": _dpm,
    "host": _host,
    "sim": _sim,
    "processes": _processes,
    "build": _build,
    "cut": _cut,
    "memory": _memory,
}


def check(out: Path) -> list[str]:
    """What each section holds, one line per benchmark; raises Missing naming the first gap."""
    if set(CHECKS) != set(KINDS):
        raise Missing(f"bench.check has checks for {sorted(CHECKS)} but bench.run has {sorted(KINDS)}; add the missing check")
    path = out / "bench.json"
    if not path.is_file():
        raise Missing(f"{path}: no report; run `knee-ctl bench all --quick --out {out}` first")
    report = json.loads(path.read_text())
    if not isinstance(report.get("machine"), dict):
        raise Missing(f"{path}: no machine section")
    return [CHECKS[kind](report, out) for kind in KINDS]


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python -m bench.check DIR (the --out folder of `knee-ctl bench all`)", file=sys.stderr)
        return 2
    out = Path(argv[0])
    try:
        lines = check(out)
    except Missing as e:
        print(f"bench check failed: {e}", file=sys.stderr)
        return 1
    print(f"bench report {out / 'bench.json'}: every benchmark's section is there")
    for line in lines:
        print(f"  {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
