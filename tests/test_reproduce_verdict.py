"""How the reproductions judge a check: the paired effect's 95 % interval, the statuses, and
what `knee-ctl reproduce --strict` accepts."""

import numpy as np
import pytest
from scipy import stats

from knee_ctl.thesis.verdict import Effect, effect, judge, strict_ok


def test_the_interval_is_the_paired_t_interval():
    d = (0.3, -0.1, 0.2, 0.4, 0.0, 0.25)
    e = Effect(tuple(range(len(d))), d)
    lo, hi = stats.t.interval(0.95, len(d) - 1, loc=np.mean(d), scale=stats.sem(d))
    assert e.interval == pytest.approx((lo, hi))
    assert e.above_zero() == (lo > 0) and not e.below_zero()
    same = effect((1, 2, 3), lambda k: float(k), lambda k: float(k))
    assert same.mean == 0.0 and not same.above_zero() and not same.below_zero()
    assert Effect((1,), (0.5,)).half_width == float("inf"), "one seed is no interval"


def _entry(ok: bool) -> dict:
    return {"id": "x", "pass": ok}


def test_a_check_that_fails_is_a_known_difference_only_when_its_cause_was_shown():
    assert judge(_entry(True), "matches", "±1 %", "the print")["status"] == "pass"
    assert judge(_entry(False), "direction", "95 %", "the claim")["status"] == "FAIL"
    shown = judge(_entry(False), "direction", "95 %", "the claim", {"cause": "c", "shown_by": "run", "shown": True})
    unshown = judge(_entry(False), "direction", "95 %", "the claim", {"cause": "c", "shown_by": "run", "shown": False})
    assert (shown["status"], unshown["status"]) == ("known difference", "FAIL")
    with pytest.raises(AssertionError):
        judge(_entry(True), "roughly", "", "")
    assert strict_ok([judge(_entry(True), "beats", "≤", "print"), shown])
    assert not strict_ok([shown, unshown])


def test_reproduce_has_a_strict_mode():
    from knee_ctl.cli.main import build_parser

    args = build_parser().parse_args(["reproduce", "--strict", "--out", "x"])
    assert args.strict and not build_parser().parse_args(["reproduce"]).strict
