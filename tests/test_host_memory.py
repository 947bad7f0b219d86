"""The real-time host's memory: its running figures agree with the summary's on every tick
(fed in any blocks), and a long run's host does not grow with the run's length."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from knee_ctl.config import scenario
from knee_ctl.config.scenario import build_arm, build_constraint
from knee_ctl.run_folder.running import HISTOGRAM_US, Running
from knee_ctl.run_folder.write import summarize
from knee_ctl.wire.messages import COL, SAFE_CAUSES, STATE_COLUMNS

RESOLVED = scenario.load()
COUNTED = ("ticks", "host_cycles", "missed_host_cycles", "safe_state_entries", "duration_s", "overruns", "telemetry_gaps", "commands_accepted", "commands_rejected", "commands_in_force")


def _telemetry(draw: st.DrawFn) -> np.ndarray:
    """Ticks with holes and overruns, safe-state entries and commands that only move on."""
    n = draw(st.integers(1, 400))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    tel = np.zeros((n, len(STATE_COLUMNS)))
    step = 1 + (rng.random(n) < 0.05) * rng.integers(1, 4, n)
    tel[:, COL["tick"]] = 100 + np.cumsum(step)
    tel[:, COL["time_s"]] = tel[:, COL["tick"]] * RESOLVED.rates.ts2_s
    tel[:, COL["overruns"]] = np.cumsum(rng.random(n) < 0.02)
    tel[:, COL["safe_entries"]] = np.cumsum(rng.random(n) < 0.03)
    tel[:, COL["safe_cause"]] = rng.integers(0, len(SAFE_CAUSES), n)
    tel[:, COL["cmd_seq"]] = np.maximum(np.cumsum(rng.random(n) < 0.2) - 2, 0)
    tel[:, COL["commands_accepted"]] = np.cumsum(rng.random(n) < 0.1)
    tel[:, COL["commands_rejected"]] = np.cumsum(rng.random(n) < 0.01)
    tel[:, COL["lateness_s"]] = rng.exponential(20e-6, n)
    tel[:, COL["compute_s"]] = rng.exponential(5e-6, n)
    tel[:, COL["q0"] : COL["q0"] + 3] = rng.normal(0, 0.2, (n, 3)) + np.array([0.6, 1.2, 0.0])
    return tel


@st.composite
def _runs(draw: st.DrawFn) -> tuple[np.ndarray, list[int], np.ndarray]:
    tel = _telemetry(draw)
    cuts = sorted(draw(st.lists(st.integers(0, len(tel)), max_size=12)))
    m = draw(st.integers(0, 60))
    k = RESOLVED.rates.ticks_per_host
    host = np.zeros((m, 7))
    host[:, 0] = np.cumsum(k * np.array(draw(st.lists(st.integers(1, 4), min_size=m, max_size=m)), dtype=float))
    host[:, 3] = np.array(draw(st.lists(st.floats(0.0, 2e-3), min_size=m, max_size=m)))
    return tel, cuts, host


@settings(max_examples=60, deadline=None)
@given(_runs())
def test_the_running_figures_are_the_summary_s_in_any_blocks(run: tuple[np.ndarray, list[int], np.ndarray]) -> None:
    tel, cuts, host = run
    r = Running(RESOLVED.rates.ticks_per_host, RESOLVED.rates.ts2_s)
    for a, b in zip([0, *cuts], [*cuts, len(tel)], strict=True):
        r.ticks(tel[a:b])
    for row in host:
        r.cycle(int(row[0]), float(row[3]))
    want = summarize("run", RESOLVED, tel, host, build_constraint(RESOLVED), build_arm(RESOLVED))
    got = r.figures()
    assert {k: got[k] for k in COUNTED} == {k: want[k] for k in COUNTED}
    approx = r.approximate()
    # The histograms' percentiles, for a run without a recording: the maxima exact, the rest
    # within a bin of the value at that rank.
    for name, x in (("tick_lateness_us", tel[:, COL["lateness_s"]]), ("tick_compute_us", tel[1:, COL["compute_s"]]), ("host_compute_us", host[:, 3])):
        if len(x) == 0:
            continue
        assert approx[name]["max"] == round(float(np.max(x)) * 1e6, 2)
        ranked = np.sort(np.minimum(x * 1e6, HISTOGRAM_US))
        rank = ranked[int(np.ceil(0.5 * len(x))) - 1]
        assert abs(approx[name]["p50"] - rank) <= 1.0, (name, approx[name], rank)


def test_the_running_figures_hold_no_tick() -> None:
    """An hour of ticks fed in: what the figures hold does not grow (no list of rows)."""
    r = Running(RESOLVED.rates.ticks_per_host, RESOLVED.rates.ts2_s)
    block = np.zeros((8, len(STATE_COLUMNS)))
    for i in range(2000):
        block[:, COL["tick"]] = np.arange(8) + 8 * i
        r.ticks(block)
        r.cycle(8 * i, 1e-4)
    sizes = {k: len(v) for k, v in vars(r).items() if isinstance(v, list)}
    assert sizes == {"safe_entries": 0}, sizes
    assert r.figures()["ticks"] == 16000 and r.figures()["telemetry_gaps"] == 0


def _host_growth_mb(tmp_path, duration_s: float) -> float:
    from knee_ctl.processes.launcher import run

    resolved = scenario.load(overrides={"realtime": {"target_cpu": "none", "host_cpu": "none"}})
    s = run(resolved, duration_s, tmp_path / f"run{duration_s:g}")
    rss = s["host_rss_mb"]
    return float(rss["loop_end"] - rss["loop_start"])


@pytest.mark.slow
@pytest.mark.realtime
def test_a_long_run_s_host_does_not_grow_with_its_length(tmp_path) -> None:
    """The host's resident set over its loop, a 5 s run against a 30 s one: keeping every tick
    (0.57 MB/s) would add about 14 MB; the bound leaves room for the allocator's noise."""
    short = _host_growth_mb(tmp_path, 5.0)
    long = _host_growth_mb(tmp_path, 30.0)
    print(f"\nhost RSS growth over its loop: 5 s run {short:+.2f} MB, 30 s run {long:+.2f} MB")
    assert long - short < 4.0, (short, long)


@pytest.mark.slow
@pytest.mark.realtime
def test_a_run_without_a_recording_has_the_host_s_figures(tmp_path) -> None:
    """No recorder (its cost's benchmark): the summary's counts are the host's, its percentiles
    the host's histograms', and it says that nothing was measured against the constraint."""
    from knee_ctl.processes.launcher import run

    resolved = scenario.load(overrides={"realtime": {"target_cpu": "none", "host_cpu": "none"}})
    s = run(resolved, 2.0, tmp_path / "run", record=False)
    assert s["ticks"] > 0 and s["host_cycles"] > 0 and s["safe_state_entries"][-1]["cause"] == "stop"
    for name in ("tick_lateness_us", "tick_compute_us", "host_compute_us"):
        d = s[name]
        assert 0 <= d["p50"] <= d["p99"] <= d["max"] + 1.0, (name, d)
    assert "no recording" in s["measured"] and "max_penetration_mm" not in s and "host_approximate" not in s
