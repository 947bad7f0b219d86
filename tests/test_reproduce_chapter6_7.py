"""Chapter 6's simulations and chapter 7's experiments, reproduced in lockstep (one test per
report entry). Each entry's status is asserted: a check that passes must pass; a known
difference must still have its cause shown by the run that switches it off; one that does not
reproduce the thesis is a strict xfail with the reason, so a change that makes it agree (or a
regression elsewhere) is seen."""

import json

import numpy as np
import pytest

from knee_ctl.thesis import check_chapter6 as chapter6
from knee_ctl.thesis import check_chapter7 as chapter7
from knee_ctl.thesis.verdict import KINDS

#: Entries whose thesis claim ours does not reproduce and whose cause is not found (the
#: report says the same).
DIFFERS: dict[str, str] = {
    "fig7.16-7.19": "the directions are the thesis's, but 7.16's printed gains run away to the position monitor (saturated, every seed) and 7.17 slides at 190 mm/s: not the thesis's regime",
    "fig6.16": "on the peak, which the figure shows, the integral does not lower the error (only the mean); the peak comes while sliding on most seeds and "
    "is not lowered without the hand's noise either: cause not found",
    "fig7.11": "the Y error along the 20 mm line is about 0.4 mm at 20 N / 4 N, five times the thesis's 0.08 mm bound: cause not found",
    "ch7.safeguards": "its baseline, 7.16's printed gains, runs away to the position monitor (saturated, every seed): not the thesis's regime",
}
#: Entries that do not pass, with their cause measured in the same check (status "known difference").
KNOWN = {"fig6.4", "fig6.5", "fig6.6", "fig6.9", "fig6.10", "fig6.15-error", "fig7.21-error", "fig7.23-error"}
#: Direction checks pair 8 or 32 seeds (16–64 lockstep runs, ~0.3 s each): the full suite.
SLOW = {
    "ch7.kf-limit",
    "ch7.safeguards",
    "ch6.ts1-stable",
    "fig6.5",
    "fig6.6",
    "fig6.7-6.8",
    "fig6.9",
    "ch6.ts1-delay",
    "fig6.12-6.14",
    "fig6.15",
    "fig6.15-error",
    "fig6.16",
    "fig6.17",
    "fig7.16-7.19",
    "fig7.21",
    "fig7.21-error",
    "fig7.23-error",
    "fig7.29-7.30",
}


def _params():
    out = []
    for cid, f in chapter6.checks() + chapter7.checks():
        marks = []
        if cid in DIFFERS:
            marks.append(pytest.mark.xfail(strict=True, reason=DIFFERS[cid]))
        if cid in SLOW:
            marks.append(pytest.mark.slow)
        out.append(pytest.param(cid, f, id=cid, marks=marks))
    return out


@pytest.mark.parametrize("cid, check", _params())
def test_reproduces_the_thesis(cid, check):
    r = check()
    assert {"id", "what", "thesis", "ours", "unit", "pass", "criterion", "thesis_text", "kind", "tolerance", "tolerance_source", "status"} <= set(r)
    assert r["id"] == cid and r["kind"] in KINDS and r["tolerance"] and r["tolerance_source"]
    json.dumps(r)
    if cid in KNOWN:
        assert not r["pass"] and r["status"] == "known difference", f"{cid}: {r['ours']} — {r.get('difference')}"
        return
    assert r["pass"], f"{cid}: thesis {r['thesis']}, ours {r['ours']} {r['unit']} — {r['criterion']}"


def test_the_instability_detector_tells_stable_from_unstable():
    """fig6.11's detector is not always true: a stable run (Ts2 = 1 ms) is not flagged, the
    Ts2 = Ts1 run is."""
    from dataclasses import replace

    from knee_ctl.thesis.two_link import run

    stable = run(replace(chapter6.FIG66, duration_s=2.0))
    assert not chapter6.is_unstable(stable) and stable.safe_cause == "none"
    unstable = run(replace(chapter6.FIG66, duration_s=2.0, ts2_us=5000.0))
    assert chapter6.is_unstable(unstable)


def test_a_host_period_of_ts1_5_ms_over_ts2_2_ms_alternates_3_and_2_ticks():
    """Fig. 6.10's rates in lockstep: the host's cycles come at the first tick after each
    multiple of 5 ms (ticks 0, 3, 5, 8, 10, …), so the host's states are 6, 10, 16, 20 ms old."""
    from dataclasses import replace

    import numpy as np

    from knee_ctl.processes.lockstep import simulate
    from knee_ctl.thesis.two_link import resolve
    from knee_ctl.wire.messages import COL

    resolved = resolve(replace(chapter6.FIG66, ts2_us=2000.0))
    assert resolved.target.ts1_s == pytest.approx(5e-3) and resolved.rates.ticks_per_host == 2
    tel, _, _ = simulate(resolved, 0.1)
    ticks = np.unique(tel[:, COL["cmd_seq"]], return_index=True)[1]
    # The command of each cycle lands one tick after its wake-up: at ticks 1, 4, 6, 9, 11, …
    assert list(tel[ticks[1:9], COL["tick"]].astype(int)) == [1, 4, 6, 9, 11, 14, 16, 19]


@pytest.mark.slow
def test_report_has_the_figures_the_kinds_and_the_corrections(tmp_path):
    from knee_ctl.thesis.reproduce import run

    results = run(tmp_path, chapters=("chapter7",), quick=True)
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert [r["id"] for r in on_disk] == [r["id"] for r in results] == [c for c, _ in chapter7.checks()]
    md = (tmp_path / "report.md").read_text()
    assert "| fig7.12 |" in md and "![fig7.12](fig7.12.png)" in md and (tmp_path / "fig7.12.png").stat().st_size > 1000
    assert "| kind | tolerance | tolerance from | status |" in md and "| matches |" in md and "| direction |" in md
    assert "| 6.10 |" in md and "| 6.16 (V) |" in md
    # A shape's figure draws its outline (the dome: the column and the hemisphere).
    assert "![fig7.29-7.30](fig7.29-7.30.png)" in md and (tmp_path / "fig7.29-7.30.png").stat().st_size > 1000
    assert all(isinstance(r["runtime_s"], float) for r in on_disk)


@pytest.mark.slow
def test_the_whole_report(tmp_path):
    from knee_ctl.thesis.reproduce import CHAPTERS, all_checks, run
    from knee_ctl.thesis.verdict import strict_ok

    # The cuts chapter's checks are held by tests/test_reproduce_cuts.py and the shipped cuts by
    # tests/test_cut_scenarios.py; here, every other chapter's verdicts as the report gives them.
    chapters = tuple(c for c in CHAPTERS if c != "cuts")
    results = run(tmp_path, chapters=chapters)
    assert len(results) == len(all_checks(chapters))
    assert {r["id"] for r in results if r["status"] == "FAIL"} == set(DIFFERS)
    assert {r["id"] for r in results if r["status"] == "known difference"} == KNOWN
    assert strict_ok(results) == (not DIFFERS)


def test_a_bound_check_fails_when_ours_is_over_the_bound():
    """The beats checks (Figs. 7.14–7.15, 7.28, 7.29–7.30): the same runs against a bound below
    their peaks is a FAIL, and a run the target stopped is one whatever its peak."""
    over = chapter7.bound_check("x", "cone", chapter7.FIG728, 0.3, "q", (1, 2), None)
    assert over["kind"] == "beats" and over["status"] == "FAIL" and over["ours"] > 0.3
    under = chapter7.bound_check("x", "cone", chapter7.FIG728, chapter7.CUT_WITHIN_MM, "q", (1, 2), None)
    assert under["status"] == "pass"
    tripped = chapter7.bound_check("x", "7.16", chapter7.FIG716, 1e3, "q", (1,), None)
    assert tripped["stopped_seeds"] == [1] and tripped["status"] == "FAIL"


def test_the_print_bands_come_from_the_print_alone():
    """'about 0.4 mm' and 'about 0.5 mm', each to its one figure; the rectangle against the
    circle on the same seeds: 0.1 ± 0.1 mm."""
    assert chapter7.PRINT_HALF_MM == 0.05
    r = chapter7.fig7_13(seeds=(1, 2, 3))
    assert r["tolerance"].startswith("0–0.2 mm") and r["difference_change_mm"]["seeds"] == 3


def test_the_circle_and_the_rectangle_fail_outside_their_bands(monkeypatch):
    monkeypatch.setattr(chapter7, "THESIS_RECT_MM", 0.9)
    assert chapter7.fig7_13(seeds=(1, 2, 3))["status"] == "FAIL"
    monkeypatch.setattr(chapter7, "THESIS_MM", 0.6)
    assert chapter7.fig7_12(seeds=(1, 2, 3))["status"] == "FAIL"


@pytest.mark.slow
def test_the_cartesian_gain_checks_fail_without_their_effect(monkeypatch):
    """Figs. 7.16–7.19 and the safeguards: with Fig. 7.18's gains put in for Fig. 7.16's there is
    no drop to cure, and both checks fail."""
    monkeypatch.setattr(chapter7, "FIG716", chapter7.FIG718)
    assert chapter7.fig7_16_19(seeds=(1, 2, 3, 4))["status"] == "FAIL"
    assert chapter7.safeguards(seeds=(1, 2, 3, 4))["status"] == "FAIL"


def test_the_stability_bound_is_twice_the_largest_static_deflection():
    """Figs. 6.10–6.11's threshold: 2·√(F² + N²)/k_min, from the gains and the hand alone."""
    from dataclasses import replace

    b = chapter6.stable_bound_mm()
    # By hand: 2·√(10² + 10²) N over K_c's softest 22.82 kN/m (1350 N·m/rad per joint at θ2 = 90°).
    assert b == pytest.approx(2 * 14.142 / 22.82e3 * 1e3, rel=1e-3)
    assert chapter6.stable_bound_mm(replace(chapter6.FIG66, hand_force_n=20.0, hand_noise_n=20.0)) == pytest.approx(2.0 * b)


def test_the_slow_rate_integral_check_needs_a_slower_cutter(monkeypatch):
    """fig6.9's speed part: with no integral in the claim's case there is nothing to slow the
    cutter, and the check fails on that part alone (its A part is then no reduction)."""
    monkeypatch.setattr(chapter6, "FIG69", chapter6.FIG68)
    r = chapter6.fig6_9(seeds=(1, 2, 3, 4))
    assert r["status"] == "FAIL" and r["speed_change_mm_s"]["mean"] == 0.0 and r["a_change_mm"]["mean"] == 0.0
    assert r["speed_change_interpreter_delay_mm_s"]["mean"] == 0.0 and not r["difference"]["shown"]


def test_the_interpreter_delay_lands_the_command_a_whole_host_period_late():
    """fig6.9's cause: with host_delay_ticks = Ts1/Ts2 the command computed from the state at a
    wake-up acts from the next wake-up on (Ts1 later), not from the tick after it."""
    import numpy as np

    from knee_ctl.processes.lockstep import simulate
    from knee_ctl.thesis.two_link import resolve
    from knee_ctl.wire.messages import COL

    case = chapter6.interpreter_delayed(chapter6.FIG68)
    assert case.host_delay_ticks == 20
    tel, _, _ = simulate(resolve(case), 0.2)
    ticks = np.unique(tel[:, COL["cmd_seq"]], return_index=True)[1]
    assert list(tel[ticks[1:5], COL["tick"]].astype(int)) == [20, 40, 60, 80]


def test_the_host_period_stability_check_fails_on_an_unstable_run(monkeypatch):
    """ch6.ts1-stable: with a bound no stable run could meet, every Ts1 is flagged and it fails."""
    monkeypatch.setattr(chapter6, "stable_bound_mm", lambda case=None: 0.05)
    r = chapter6.ts1_stable(seeds=(1, 2))
    assert r["status"] == "FAIL" and r["kind"] == "matches"


def test_the_cartesian_ease_check_fails_without_the_cartesian_design(monkeypatch):
    """ch6.cartesian-easier: the joint design against itself has no effect, and fails."""
    from knee_ctl.thesis.two_link import JOINT_GAINS

    monkeypatch.setattr(chapter6, "CARTESIAN", JOINT_GAINS)
    assert chapter6.cartesian_easier(seeds=(1, 2, 3))["status"] == "FAIL"


def test_the_interpreter_delay_check_fails_without_the_delay(monkeypatch):
    """ch6.ts1-delay: with the delay switched off the two cases are one, and it fails."""
    monkeypatch.setattr(chapter6, "interpreter_delayed", lambda case: case)
    r = chapter6.ts1_delay(seeds=(1, 2, 3))
    assert r["status"] == "FAIL" and r["roughness_change"]["mean"] == 0.0


def test_appendix_b_matches_the_print_within_tolerances_from_the_data():
    """B.4 within twice each coefficient's bootstrap standard error (from Table B.1 alone), B.6
    to its printed digits; a tolerance from the data fails a coefficient moved past it."""
    from knee_ctl.calibration import force_sensor as cal
    from knee_ctl.thesis import check_appendix_b as appendix_b

    b4, b6 = appendix_b.b4(), appendix_b.b6()
    assert b4["status"] == "pass" and b6["status"] == "pass" and b4["kind"] == b6["kind"] == "matches"
    se = np.array(b4["bootstrap_se"]["k"])
    assert (se > 1e-3).all() and (se < 1e-2).all()
    assert 3.0 < b4["residual_rms_gw"][0] < 3.5 and 4.7 < b4["residual_rms_gw"][1] < 5.2
    moved = {**cal.THESIS_B4, "k_xy_gw_per_code": [[1.781 + 0.02, -0.046], [-0.089, 1.750]]}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(cal, "THESIS_B4", moved)
        assert appendix_b.b4()["status"] == "FAIL"
