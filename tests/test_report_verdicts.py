"""The report's headline: each figure with its threshold and a plain verdict, so that 12 %
missed host cycles reads as over and a few overruns in a long run as within."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from knee_ctl.run_folder.report import MISSED_HOST_PCT, OVERRUN_PCT, _headline, verdicts

BASE = {
    "max_penetration_mm": 0.29,
    "host_cycles": 2000,
    "missed_host_cycles": 0,
    "ticks": 16000,
    "overruns": 0,
    "commands_rejected": 0,
    "telemetry_gaps": 0,
    "safe_state_entries": [],
    "duration_s": 10.0,
}


def _of(summary: dict) -> dict:
    return {v.name: v for v in verdicts(summary)}


def test_a_good_run_is_within_everywhere():
    v = _of(BASE)
    assert all(x.ok is not False for x in v.values()) and v["max penetration"].ok and v["duration"].ok is None


def test_twelve_percent_missed_host_cycles_is_over_and_six_overruns_within():
    v = _of({**BASE, "missed_host_cycles": 240, "overruns": 6})
    assert v["missed host cycles"].ok is False and "12.00 %" in v["missed host cycles"].shown
    assert v["overruns"].ok is True
    page = _headline({**BASE, "missed_host_cycles": 240})
    assert 'class="over"' in page and "≤ 1 % of the host" in page


@given(st.integers(0, 2000), st.integers(0, 16000))
def test_the_verdicts_follow_their_thresholds(missed, overruns):
    v = _of({**BASE, "missed_host_cycles": missed, "overruns": overruns})
    assert v["missed host cycles"].ok == (100 * missed / 2000 <= MISSED_HOST_PCT)
    assert v["overruns"].ok == (100 * overruns / 16000 <= OVERRUN_PCT)


def test_an_unscripted_safe_state_is_for_the_reader_to_judge_and_a_penetration_past_the_thesis_is_over():
    v = _of({**BASE, "safe_state_entries": [{"tick": 5, "time_s": 0.1, "cause": "watchdog"}], "max_penetration_mm": 0.9})
    assert v["safe-state entries"].ok is None and "watchdog" in v["safe-state entries"].shown
    assert v["max penetration"].ok is False


@given(st.floats(0.2, 2.0), st.floats(100.0, 400.0))
def test_the_force_overlay_keeps_the_hand_and_drops_the_ripple(hand_hz, ripple_hz):
    """force_displacement.png's overlay: a hand's slow push passes, a fast ripple does not."""
    import numpy as np

    from knee_ctl.run_folder.plots import lowpass

    t = np.arange(0.0, 4.0, 625e-6)
    hand, ripple = np.sin(2 * np.pi * hand_hz * t), np.sin(2 * np.pi * ripple_hz * t)
    out = lowpass(hand + ripple, t)
    inner = slice(len(t) // 8, -len(t) // 8)  # away from the ends
    assert np.max(np.abs(out[inner] - hand[inner])) < 0.05
