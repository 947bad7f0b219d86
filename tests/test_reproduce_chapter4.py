"""Chapter 4's closed forms against the lockstep simulation of the one-link rig: each
transient result converges to its formula as Ts2 falls, at first order; zone III's steady
states hold within the budget derived before the run (and a wrong value is caught); and the
same convergence holds at random physical parameters."""

import math
from dataclasses import replace

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from knee_ctl.thesis import closed_form as th
from knee_ctl.thesis import convergence as cv
from knee_ctl.thesis.check_chapter4 import checks
from knee_ctl.thesis.one_dof import OneDofCase, inertia


@pytest.mark.parametrize("cid, check", checks(), ids=[c for c, _ in checks()])
def test_lockstep_agrees_with_chapter_4(cid, check):
    r = check()
    assert r["kind"] == "matches" and r["tolerance"] and r["tolerance_source"]
    assert r["pass"], f"{cid}: thesis {r['thesis']:.6g} vs ours {r['ours']:.6g} {r['unit']} (error {r['rel_error']}; {r.get('errors')}, order {r.get('order')})"


def test_the_convergence_test_can_fail():
    """Against a formula off by 1 %, the errors stop falling toward 0: the check fails."""
    _, _, case, q = cv.cases()[1]
    good = cv.converge(case, cv.MEASURES[q], cv.thesis_value(case, q))
    off = cv.Converged(good.ts2_s, good.values, good.thesis * 1.01)
    assert good.ok() and not off.ok()
    assert abs(good.order - 1.0) < 0.05


def test_the_steady_budget_is_the_rigs_quantisation():
    """The budget by hand: a 24-bit DAC on ±10 V at 1.35 N·m/V is 1.609e-6 N·m a code; the
    force A/D's ½ code on the tangential bridge row (0.089, 1.750 gw) at L = 0.12 m is
    1.082e-3 N·m, times |K_d K_f| (0.5 for eq4.65, 1 for the checking rule); over F_s = 1 N·m."""
    from knee_ctl.thesis import check_chapter4 as c4

    case = OneDofCase(kp=540.0, kd=6.75, kf=0.5 / 6.75, load_nm=1.0, x2_rad=0.05, duration_s=1.5)
    b = c4.steady_budget(case)
    assert b.dac == pytest.approx(10.0 / 2**23 * 1.35, rel=1e-12)
    assert b.force_adc == pytest.approx(0.5 * 0.12 * 0.5 * (0.089 + 1.750) * 9.80665e-3, rel=1e-12)
    assert b.encoder < 1e-8 and b.settling < 1e-12
    # Too short a run to settle: the budget says so instead of passing anything.
    assert c4.steady_budget(replace(case, duration_s=0.3)).settling == math.inf


def test_the_steady_checks_catch_a_wrong_value(monkeypatch):
    """A closed form off by less than the old fixed 0.1 % (1e-4 for 4.46, 1e-3 for 4.65), and
    the checking rule with K_f K_d = −0.99 instead of −1, each fail."""
    from knee_ctl.thesis import check_chapter4 as c4

    assert c4.zone3_error()["status"] == "pass" and c4.zone3_error_modified_damping()["status"] == "pass"
    good46, good65 = th.zone3_steady_error, th.zone3_steady_error_modified_damping
    monkeypatch.setattr(th, "zone3_steady_error", lambda f, kp: good46(f, kp) * (1 + 1e-4))
    monkeypatch.setattr(th, "zone3_steady_error_modified_damping", lambda f, kp, kd, kf: good65(f, kp, kd, kf) * (1 + 1e-3))
    assert c4.zone3_error()["status"] == "FAIL"
    assert c4.zone3_error_modified_damping()["status"] == "FAIL"
    monkeypatch.undo()
    wrong = c4.zone3_error_cancelled(kf_kd=-0.99)
    assert wrong["status"] == "FAIL" and wrong["stayed_in_zone3"]


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(
    m=st.floats(0.01, 0.1),
    kp=st.floats(0.0, 2000.0),
    kd=st.floats(0.0, 10.0),
    b=st.floats(0.0, 3.0),
    f=st.floats(0.2, 2.0),
    push=st.booleans(),
)
def test_the_closed_forms_converge_over_physical_ranges(m, kp, kd, b, f, push):
    """M (J) in 0.01–0.1 kg·m², K_p 0–2000 N·m/rad, K_d 0–10 and B 0–3 N·m·s/rad, F 0.2–2 N·m:
    the lockstep's stopping distance (after release at 0.5 rad/s) or steady speed at the
    instants (under F) converges to eqs. 4.16 / 4.32 at first order. Cases where the motion
    does not die out within 3 s, or the discrete interval map is not contracting, are skipped."""
    c = kd + b
    assume(c > 0.05)
    base = OneDofCase(kp=kp, kd=kd, inertia_kg_m2=m, viscous_nm_s_per_rad=b, load_nm=f if push else 0.0, v0_rad_s=0.0 if push else 0.5)
    imap = th.interval_map(inertia(base), kp, c, base.dt_s)
    assume(abs(imap.phi) < 0.98)
    settle = math.log(1e-9) / math.log(max(abs(imap.phi), 1e-12)) * base.dt_s
    assume(settle < 2.5)
    case = OneDofCase(**{**base.__dict__, "duration_s": settle + 0.5})
    q = "instant" if push else "stop"
    measure = (lambda x: cv.speed_at_instants(x, settle_s=settle)) if push else cv.MEASURES[q]
    got = cv.converge(case, measure, cv.thesis_value(case, q), ts2_s=(200e-6, 100e-6, 50e-6))
    assert got.exact or (got.monotone and abs(got.order - 1.0) <= cv.ORDER_TOLERANCE and abs(got.limit_error) <= 5 * cv.LIMIT_TOLERANCE), (
        f"errors {got.errors}, order {got.order}, limit error {got.limit_error}"
    )


def test_reproduce_writes_the_report(tmp_path):
    import json

    from knee_ctl.thesis.reproduce import run

    results = run(tmp_path, chapters=("chapter4",))
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert [r["id"] for r in on_disk] == [r["id"] for r in results]
    assert {"id", "thesis", "ours", "unit", "pass", "kind", "tolerance", "tolerance_source", "status"} <= set(on_disk[0])
    md = (tmp_path / "report.md").read_text()
    assert "| eq4.33 |" in md and "| derived:mean-speed |" in md and "![chapter 4 convergence](chapter4_convergence.png)" in md
    assert (tmp_path / "chapter4_convergence.png").stat().st_size > 1000
