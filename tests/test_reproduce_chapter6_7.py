"""Chapter 6's simulations and chapter 7's experiments, reproduced in lockstep (one test per
report entry). Where ours does not reproduce the thesis, the test is a strict xfail with the
reason, so a change that makes it agree (or a regression elsewhere) is seen."""

import json

import pytest

from knee_ctl.thesis import check_chapter6 as chapter6
from knee_ctl.thesis import check_chapter7 as chapter7

#: Entries whose thesis claim ours does not reproduce, and why (the report says the same).
DIFFERS = {
    "fig6.5": "first contact is 3 ms later on every seed, but the change of the overshoot at A is inside the seed-to-seed spread of the hand's random push",
    "fig6.6": "the change of the overshoot at A with the cutting force is inside the seed-to-seed spread of the hand's random push",
    "fig6.16": "the integral term (our gain: the thesis's has no unit) lowers the mean error on three seeds of four, within two standard errors",
    "fig6.17": "decoupling is smoother on every seed, but the fall of the peak error is within two standard errors over four seeds",
    "fig6.15-error": "ours slides ~7× faster along the boundary than implicit control, and the error grows with speed",
    "fig7.21-error": "as fig6.15-error, on the 20 mm circle",
}
#: Each check runs 1–3 lockstep runs of 2–6 simulated seconds (~0.2 s of wall time each).
SLOW = {"fig6.7-6.8", "fig6.12-6.14"}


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
    assert {"id", "what", "thesis", "ours", "unit", "pass", "criterion", "thesis_text"} <= set(r)
    assert r["id"] == cid
    json.dumps(r)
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


def test_report_has_the_figures_and_the_corrections(tmp_path):
    from knee_ctl.thesis.reproduce import run

    results = run(tmp_path, chapters=("chapter7",))
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert [r["id"] for r in on_disk] == [r["id"] for r in results] == [c for c, _ in chapter7.checks()]
    md = (tmp_path / "report.md").read_text()
    assert "| fig7.12 |" in md and "![fig7.12](fig7.12.png)" in md and (tmp_path / "fig7.12.png").stat().st_size > 1000
    assert "| 6.10 |" in md and "| 6.16 (V) |" in md


@pytest.mark.slow
def test_the_whole_report(tmp_path):
    from knee_ctl.thesis.reproduce import all_checks, run

    results = run(tmp_path)
    assert len(results) == len(all_checks())
    failed = {r["id"] for r in results if not r["pass"]}
    assert failed == set(DIFFERS)
