"""7.5–7.6's cuts as `knee-ctl reproduce` checks (check_cuts.py): each entry's status asserted,
and each shown able to fail."""

from __future__ import annotations

import json

import pytest

from knee_ctl.thesis import check_cuts as cuts
from knee_ctl.thesis.verdict import KINDS

SEEDS = (1, 2)


def _ok(r: dict) -> None:
    print(json.dumps({k: r[k] for k in ("id", "thesis", "ours", "unit", "criterion", "status")}, ensure_ascii=False))
    assert r["kind"] in KINDS and r["tolerance"] and r["tolerance_source"]
    json.dumps(r)
    assert r["pass"] and r["status"] == "pass", r


@pytest.mark.slow
def test_the_foam_resists_a_6_mm_s_down_cut_with_about_1_5_n():
    _ok(cuts.foam_force())


@pytest.mark.slow
def test_the_bones_resistance_rises_drops_at_break_through_and_is_higher_at_12_mm_s():
    _ok(cuts.bone_shape(seeds=SEEDS))
    _ok(cuts.bone_speed(seeds=SEEDS))
    tr = cuts.trace("bone", 6.0, 1)
    print("6 mm/s, N at 0-0.2, 0.4-0.8, 1.2-1.6, 2-3 mm:", [round(cuts._band(tr, a, b), 2) for a, b in ((0, 0.2), (0.4, 0.8), (1.2, 1.6), (2.0, 3.0))])


@pytest.mark.slow
def test_the_hardest_tissue_at_working_speed_stays_under_9_n():
    _ok(cuts.nine_newtons(seeds=SEEDS))


@pytest.mark.slow  # it runs the 9 N rule's cuts again under a lowered rule
def test_the_checks_fail_outside_their_tolerance(monkeypatch):
    monkeypatch.setattr(cuts, "FOAM_BAND_N", (0.1, 0.2))
    assert cuts.foam_force()["status"] == "FAIL"
    monkeypatch.setattr(cuts, "RULE_N", 1.0)
    assert cuts.nine_newtons(seeds=SEEDS)["status"] == "FAIL"
    # The 12 mm/s trace against itself: no effect, no pass.
    monkeypatch.setattr(cuts, "trace", lambda material, feed, seed=1: cuts._CACHE[(material, 12.0, seed)])
    assert cuts.bone_speed(seeds=SEEDS)["status"] == "FAIL"


@pytest.mark.slow
def test_every_foam_shape_is_cut_within_a_millimetre_under_both_laws():
    for r in cuts.foam_cuts(quick=True):
        _ok(r)


@pytest.mark.slow
def test_the_arm_does_not_bounce_back_on_the_bone():
    _ok(cuts.no_bounce())
