"""bench.check, which `make test` runs on the quick benchmarks' report: it passes a report with
every section and fails, naming the gap, when a section, a figure, samples or a plot is missing."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path
from typing import Any

import pytest

from bench import check
from knee_ctl import strategies

DIST = {"p50": 2.0, "p99": 9.0, "p999": 20.0, "max": 31.0, "count": 100}


def _report() -> dict[str, Any]:
    """The shape `knee-ctl bench all` writes (bench/run.py), with made-up figures."""

    def jitter(rate: float) -> dict[str, Any]:
        return {
            "rate_hz": rate,
            "target": dict(DIST, missed=0),
            "floor": dict(DIST, missed=0),
            "ratio_p99": 0.8,
            "period": {"target": DIST, "floor": DIST},
            "compute": DIST,
            "compute_parts": {"plant": DIST, "core": DIST},
        }

    timed = dict(DIST, p99_fraction_of_ts1=0.01)
    return {
        "machine": {"cpus": 2, "quick": True},
        "jitter": [jitter(r) for r in check.JITTER_RATES_HZ],
        "compute_growth": [{"rate_hz": r, "compute": DIST, "plant": DIST, "core": DIST} for r in check.GROWTH_RATES_HZ],
        "dpm": {"knee": DIST, "uds": DIST, "shm_seqlock": DIST, "ratio_uds_p50": 10.0, "ratio_shm_p50": 0.5, "command_age": dict(DIST, bound_us=5625.0), "sent": 100},
        "host": {
            "ts1_us": 5000.0,
            "strategies": dict.fromkeys(strategies.NAMES, timed),
            "constraints": {"circle": timed, "points": timed, "points_1000": timed, "mesh": timed},
            "real_run": {
                "duration_s": 3.0,
                "host_cycles": 600,
                "host_compute_us": DIST,
                "baseline_after_sleep": DIST,
                "ratio_p50_host_to_baseline": 3.0,
                "ratio_p99_host_to_baseline": 3.0,
                "host_p99_fraction_of_ts1": 0.04,
            },
            "goal": {
                "limit_fraction_of_ts1": 0.02,
                "p99_fraction_of_ts1": {"wall": 0.01, "points_1000": 0.01},
                "p50_us": {"wall": 20.0, "points_1000": 20.0},
                "met": {"wall": True, "points_1000": True},
                "baseline_after_sleep_p99_fraction_of_ts1": 0.01,
            },
            "lut_query": DIST,
            "mesh_query": DIST,
            "after_sleep": dict.fromkeys(("cycle_hot", "cycle_after_sleep", "baseline_hot", "baseline_after_sleep"), DIST),
        },
        "sim": {
            "rtf": 30.0,
            "rtf_without_can": 40.0,
            "rtf_recording": 15.0,
            "scipy_rtf": 0.5,
            "speedup_vs_scipy": 60.0,
            "speedup_vs_scipy_without_can": 80.0,
            "end_of_run": {"measure_s": 0.3, "measure_pairwise_s": 20.0, "measure_speedup": 66.7, "contour_sim_0_5_s_command_s": 4.0},
            "recording": {"state_encode_us_per_tick": 0.8, "state_encode_python_us_per_tick": 7.0, "state_encode_speedup": 8.8},
            "command": {"seconds": 5.0, "real_time_factor": 12.0, "command_real_time_factor": 1.2, "command_wall_s": 4.2, "measured_outside_s": 4.3},
        },
        "processes": {
            "deadman": {"runs": 2, "frame_to_safe_us": DIST, "frame_to_safe_ticks": [1.0, 1.0], "ts2_us": 625.0},
            "live_load": {
                "duration_s": 3.0,
                "baseline": {"connections": 0, "host_cycles": 600, "host_compute_us": DIST},
                "loaded": {"connections": 50, "host_cycles": 600, "host_compute_us": DIST},
                "ratio_cycles": 1.0,
                "ratio_compute_p99": 1.0,
            },
            "recorder_cost": {
                "duration_s": 3.0,
                "without": {"tick_lateness_p99_us": 60.0, "host_compute_p99_us": 180.0},
                "with": {"tick_lateness_p99_us": 60.0, "host_compute_p99_us": 180.0},
            },
        },
        "build": {
            "points_build_s": {"100": 0.01, "1000": 0.1},
            "mesh": {"10000": {"cold_s": 5.0, "cached_s": 0.1, "table_mb": 3.0}},
            "accuracy": {"max_error_mm_within_2mm": 0.02, "p99_error_mm_within_2mm": 0.004},
        },
        "cut": {
            "grid": {"size_mm": [40.0, 40.0, 30.0], "voxel_mm": 0.2, "voxels": 6000000, "mb": 6.0},
            "cases": {name: {"seconds": 0.7, "distance_evaluations": 100000, "lattice_mm": 0.2, "removed_mm3": 200.0, "overcut_max_mm": 0.1, "coverage": 0.9} for name in ("groove", "pocket")},
            "workpiece_npz": {"write_s": 0.1, "read_s": 0.05, "mb": 0.02},
            "tick": {
                "voxels": {
                    h: {"bare_p50_us": 3.0, "bare_p99_us": 3.5, "p50_us": 8.0, "p99_us": 16.0, "added_p50_us": 5.0, "added_p99_us": 12.5, "grid_mb": 4.0, "removed_mm3": 500.0} for h in ("0.2", "0.1")
                }
            },
            "grid_memory": {"mb": 48.0},
            "lockstep": {"rtf_cutting": 12.0, "rtf_without_cutting": 13.0, "rtf_cutting_recorded": 7.0, "rtf_without_cutting_recorded": 7.5, "cutting_cost": 1.08, "cutting_cost_recorded": 1.07},
        },
        "memory": {
            "run_s": 15.0,
            "processes": {r: {"samples": 20, "rss_mb_start": 80.0, "rss_mb_end": 80.5, "slope_mb_s": 0.01, "window_s": 10.0} for r in ("host", "target", "handpiece", "recorder", "viewer")},
        },
    }


def _write(out: Path, report: dict[str, Any], plots: bool = True) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(json.dumps(report))
    if plots:
        for rate in check.JITTER_RATES_HZ:
            for kind in ("jitter", "compute"):
                (out / f"{kind}_{int(rate)}hz.png").write_bytes(b"\x89PNG")
    return out


def test_a_whole_report_passes(tmp_path: Path) -> None:
    lines = check.check(_write(tmp_path, _report()))
    assert len(lines) == len(check.CHECKS) == 8
    assert check.main([str(tmp_path)]) == 0


def _broken(edit: str) -> dict[str, Any]:
    r = copy.deepcopy(_report())
    if edit == "no host":
        del r["host"]
    elif edit == "a strategy missing":
        del r["host"]["strategies"][strategies.NAMES[-1]]
    elif edit == "no samples":
        r["dpm"]["knee"] = dict(DIST, count=0)
    elif edit == "nan ratio":
        r["jitter"][1]["ratio_p99"] = float("nan")
    elif edit == "a rate missing":
        r["compute_growth"].pop()
    elif edit == "no cut case":
        del r["cut"]["cases"]["pocket"]
    elif edit == "no fine cutting tick":
        del r["cut"]["tick"]["voxels"]["0.1"]["added_p99_us"]
    elif edit == "no lockstep without cutting":
        del r["cut"]["lockstep"]["rtf_without_cutting"]
    elif edit == "no sim speed-up":
        del r["sim"]["speedup_vs_scipy"]
    elif edit == "no end of run":
        del r["sim"]["end_of_run"]["measure_pairwise_s"]
    elif edit == "no python state encoder":
        del r["sim"]["recording"]["state_encode_python_us_per_tick"]
    elif edit == "no whole command":
        r["sim"]["command"]["command_real_time_factor"] = None
    elif edit == "a dead-man run unreported":
        r["processes"]["deadman"]["frame_to_safe_ticks"].pop()
    elif edit == "no loaded live run":
        del r["processes"]["live_load"]["loaded"]
    elif edit == "no run with the recorder":
        del r["processes"]["recorder_cost"]["with"]
    elif edit == "no viewer's memory":
        del r["memory"]["processes"]["viewer"]
    elif edit == "no real run's baseline":
        del r["host"]["real_run"]["baseline_after_sleep"]
    elif edit == "no wall goal":
        del r["host"]["goal"]["p99_fraction_of_ts1"]["wall"]
    elif edit == "no 1,000-point constraint":
        del r["host"]["constraints"]["points_1000"]
    elif edit == "a host that keeps every tick":
        r["memory"]["processes"]["host"]["slope_mb_s"] = 0.567  # as measured before its memory was bounded
    elif edit == "no cached mesh build":
        del r["build"]["mesh"]["10000"]["cached_s"]
    return r


@pytest.mark.parametrize(
    ("edit", "named"),
    [
        ("no host", "host: no section"),
        ("a strategy missing", f"host.strategies.{strategies.NAMES[-1]}"),
        ("no samples", "dpm.knee: no samples"),
        ("nan ratio", "jitter[10000 Hz].ratio_p99"),
        ("a rate missing", "compute_growth: rates"),
        ("no sim speed-up", "sim.speedup_vs_scipy"),
        ("no end of run", "sim.end_of_run.measure_pairwise_s"),
        ("no python state encoder", "sim.recording.state_encode_python_us_per_tick"),
        ("no whole command", "sim.command.command_real_time_factor"),
        ("a dead-man run unreported", "processes.deadman.frame_to_safe_ticks"),
        ("no loaded live run", "processes.live_load.loaded"),
        ("no run with the recorder", "processes.recorder_cost.with.tick_lateness_p99_us"),
        ("no cached mesh build", "build.mesh.10000.cached_s"),
        ("no wall goal", "host.goal.p99_fraction_of_ts1.wall"),
        ("no real run's baseline", "host.real_run.baseline_after_sleep"),
        ("no 1,000-point constraint", "host.constraints.points_1000"),
        ("no cut case", "cut.cases.pocket"),
        ("no fine cutting tick", "cut.tick.voxels.0.1.added_p99_us"),
        ("no lockstep without cutting", "cut.lockstep.rtf_without_cutting"),
        ("no viewer's memory", "memory.processes.viewer"),
        ("a host that keeps every tick", "memory.processes.host.slope_mb_s = +0.567 MB/s"),
    ],
)
def test_a_gap_fails_and_is_named(tmp_path: Path, edit: str, named: str) -> None:
    with pytest.raises(check.Missing, match=re.escape(named)):
        check.check(_write(tmp_path, _broken(edit)))
    assert check.main([str(tmp_path)]) == 1


def test_missing_plots_and_report_fail(tmp_path: Path) -> None:
    with pytest.raises(check.Missing, match="no plot"):
        check.check(_write(tmp_path / "a", _report(), plots=False))
    with pytest.raises(check.Missing, match="no report"):
        check.check(tmp_path / "empty")


def test_every_benchmark_has_a_check() -> None:
    from bench.run import KINDS

    assert set(check.CHECKS) == set(KINDS)
