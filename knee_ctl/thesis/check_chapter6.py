"""Chapter 6's simulations (6.2, Figs. 6.4–6.17) in lockstep on the Table 6.1 arm.

The circle of 6.2 (zone I r < 5 mm, zone II to 10 mm), the eq. 6.17 hand (10 N, 10 N noise),
θ1 = 0, θ2 = 90° at the start, Ts1 = 5 ms and Ts2 = 1 ms unless a figure changes them, the
gains of :mod:`knee_ctl.thesis.two_link`. Each check returns a report entry: id, what, the
thesis's claim and number, ours, the unit, the band or comparison that decides pass, and the
figure it drew. Nothing here is tuned to a printed figure: where ours differs, the entry says
so and why.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from functools import cache

import numpy as np

from knee_ctl import _native
from knee_ctl.arm.dynamics import ArmDynamics
from knee_ctl.config import scenario
from knee_ctl.thesis import held
from knee_ctl.thesis.closed_form import K_NM_PER_UNIT, si_gain
from knee_ctl.thesis.two_link import DAMPING_GAINS, JOINT_GAINS, Case, Run, cartesian_gains, resolve, run, velocity_filter_hz
from knee_ctl.thesis.verdict import Effect, Kind, effect, judge

#: 6.2's independent joint control (Fig. 6.4): no cutting force, Ts1 5 ms, Ts2 1 ms.
FIG64 = Case()
#: Fig. 6.6 onwards: the cutting force of eq. 6.18, B = 10 N·s/m.
FIG66 = replace(FIG64, cutting_b=10.0)
#: 6.2's thesis's numbers for Fig. 6.4: about 0.6 mm at A, 0.5 mm at B and C.
THESIS_A_MM, THESIS_BC_MM = 0.6, 0.5
#: Modified damping (6.2.2, Fig. 6.15) without θ̇_d2 (5.42's alternative): with θ̇_d2 the cutter is
#: held exactly on the boundary, where eq. 6.17's hand (which turns along the boundary only at
#: r ≥ R) keeps pushing straight out, and the two lock (see fig6.15's entry).
DAMPING = {**DAMPING_GAINS, "normal_feedforward": False}
#: Integral action for Figs. 6.9/6.16, our choice (the thesis's "0.5" has no unit): K_i with
#: τ_i = K_p/K_i = 0.1 s at the zone III K_p of 20000 units, clamped at 0.5 N·m, on beyond
#: 0.05 mm into zone III (5.3.1.2 note).
INTEGRAL = {"ki": [2e5, 2e5, 0.0], "integral_limit": [0.5, 0.5, 5.0], "integral_distance_mm": 0.05}
#: Cartesian stiffness (6.2.1.2, Figs. 6.12–6.14): K_pc along the normal 1e5 N/m (~7.4e5
#: controller units; the thesis's 2e6 units would map to joint gains above the target's bound
#: of 5000 N·m/rad on this arm), 13.5 N/m (100 units) along the tangent in zone III; K_dc 8000
#: and 5000 units (1080 and 675 N·s/m) as Fig. 6.13.
CARTESIAN = cartesian_gains(1e5, (1080.0, 675.0), 13.5)

Plot = Callable[[str, dict[str, Run], str], str]

#: Seeds for the direction checks, paired (same seed, same hand in claim and baseline). The
#: effects of Figs. 6.5, 6.6, 6.16 and 6.17 are small beside the spread of eq. 6.17's random
#: push, so they get 32; the large ones (Cartesian, modified damping's speed) 8.
SEEDS = tuple(range(1, 33))
#: Fig. 6.8's further rise of the error at A from Ts1 10 to 20 ms: a pilot of 32 pairs (seeds
#: 1–32) gave ~0.02 mm against a spread of the paired differences of ~0.075 mm, its interval
#: reaching 0. The pairs for 80 % power at the two-sided 5 % level follow from the pilot alone:
#: n = ((z₀.₉₇₅ + z₀.₈₀) σ/δ)² = ((1.960 + 0.842) · 0.075/0.02)² = 110.4 → 111, on fresh seeds
#: (33–143): the pilot's seeds, which decided that more were needed, are not reused.
PILOT_SPREAD_MM, PILOT_EFFECT_MM = 0.075, 0.02
SEEDS_TS1 = tuple(range(33, 33 + int(np.ceil(((1.959964 + 0.841621) * PILOT_SPREAD_MM / PILOT_EFFECT_MM) ** 2))))
SEEDS_LARGE = tuple(range(1, 9))
DIRECTION_SOURCE = "the thesis's qualitative claim; the paired effect's 95 % t-interval must exclude 0 on its side"


def paired(claim: Case, baseline: Case, measure: Callable[[Run], float], seeds: tuple[int, ...] = SEEDS) -> Effect:
    return effect(seeds, lambda k: measure(run(replace(claim, seed=k))), lambda k: measure(run(replace(baseline, seed=k))))


def _contact_s(r: Run) -> float:
    return float(r.t[r.contact_index]) if r.contact_index is not None else float("inf")


def _entry(
    cid: str,
    what: str,
    thesis,
    ours,
    unit: str,
    ok: bool,
    quote: str,
    band: str,
    runs: dict[str, Run],
    plot: Plot | None,
    kind: Kind = "direction",
    tolerance: str = "95 % interval of the paired effect excludes 0 on the thesis's side",
    source: str = DIRECTION_SOURCE,
    difference: dict | None = None,
    **extra,
) -> dict:
    fig = plot(cid, runs, what) if plot else None
    e = {
        "id": cid,
        "what": what,
        "thesis": thesis,
        "ours": ours,
        "unit": unit,
        "rel_error": None,
        "pass": bool(ok),
        "thesis_text": quote,
        "criterion": band,
        "figure": fig,
        "runs": {k: r.summary() for k, r in runs.items()},
    }
    e.update(extra)
    return judge(e, kind, tolerance, source, difference)


def _r(x: float, n: int = 3) -> float:
    return round(float(x), n)


#: Figs. 6.4–6.6 without the joints' Coulomb friction and stiction (Table 6.1's 0.38 N·m, 6.2's
#: 0.45 N·m): with them the arm is held against the hand's push, it arrives slowly and A is
#: the static deflection (A ≈ B, C), which neither more inertia nor the cutting force lowers.
FRICTIONLESS = replace(FIG64, friction=False)


def push_ratio_range(case: Case = FIG64) -> tuple[float, float]:
    """Eq. 6.17's push is √(F² + (N·RAND)²), RAND in [0, 1): from F to √(F² + N²). Ours and the
    thesis's run each met one push at A; the deflection is linear in it (4.46: F/K_p), so
    ours over the thesis's can be anywhere from F/√(F² + N²) to √(F² + N²)/F."""
    hi = float(np.hypot(case.hand_force_n, case.hand_noise_n)) / case.hand_force_n
    return 1.0 / hi, hi


def fig6_4_band_mm(printed_mm: float, case: Case = FIG64) -> tuple[float, float]:
    """ "About X mm": X to one significant figure (± 0.05 mm), times the push's ratio range
    (:func:`push_ratio_range`). Fixed from the print and the hand before any run."""
    lo, hi = push_ratio_range(case)
    return round((printed_mm - 0.05) * lo, 4), round((printed_mm + 0.05) * hi, 4)


FIG64_BAND_A_MM, FIG64_BAND_BC_MM = fig6_4_band_mm(THESIS_A_MM), fig6_4_band_mm(THESIS_BC_MM)


def fig6_4(plot: Plot | None = None) -> dict:
    """Fig. 6.4 as a *matches*: "about 0.6 mm" at A and "about 0.5 mm" at B, C, each within a
    band fixed before the run (:func:`fig6_4_band_mm`). Ours is about half: a known difference
    only when switching our difference off brings it into the band."""
    r = run(FIG64)
    a, bc = r.overshoot_a_mm(), r.along_max_mm()

    def within(x: float, band: tuple[float, float]) -> bool:
        return band[0] <= x <= band[1]

    ok = within(a, FIG64_BAND_A_MM) and within(bc, FIG64_BAND_BC_MM)
    # The factor of two, one difference switched off: the joints' Coulomb friction and
    # stiction as our rig models them hold the arm against the hand's push.
    free = run(FRICTIONLESS)
    a_free, bc_free = free.overshoot_a_mm(), free.along_max_mm()
    free_ok = within(a_free, FIG64_BAND_A_MM) and within(bc_free, FIG64_BAND_BC_MM)
    band = f"A in {FIG64_BAND_A_MM[0]:g}–{FIG64_BAND_A_MM[1]:g} mm, B/C in {FIG64_BAND_BC_MM[0]:g}–{FIG64_BAND_BC_MM[1]:g} mm"
    return _entry(
        "fig6.4",
        "independent joint control, Ts1 5 ms, Ts2 1 ms: penetration at A (first contact) and along the boundary (B, C)",
        THESIS_A_MM,
        _r(a),
        "mm",
        ok,
        "Fig. 6.4: 'At position A, the overshoot … is about 0.6mm … At positions B and C, the position error … is about 0.5mm'",
        f"{band}: ours A {a:.3f} ({100 * a / THESIS_A_MM:.0f} %), B/C {bc:.3f} mm ({100 * bc / THESIS_BC_MM:.0f} %). "
        f"Without the joints' friction: A {a_free:.3f}, B/C {bc_free:.3f} mm ({100 * a_free / THESIS_A_MM:.0f} %, {100 * bc_free / THESIS_BC_MM:.0f} %)",
        {"Fig. 6.4": r, "no joint friction": free},
        plot,
        kind="matches",
        tolerance=band,
        source="the printed figures to one significant figure (± 0.05 mm), times the ratio of two of eq. 6.17's pushes, √(F² + (N·RAND)²) from 10 to 14.1 N "
        "(0.707–1.414: ours and the thesis's each met one at A, and the deflection is linear in it, 4.46); fixed from the print and the hand before the run",
        difference={
            "cause": "the joints' Coulomb friction (0.38 N·m) and stiction (0.45 N·m) as our rig models them hold the arm against the hand's push: it arrives slowly "
            "and A is the static deflection, about half the thesis's",
            "shown_by": f"the same run without them: A {a_free:.3f}, B/C {bc_free:.3f} mm, {'within' if free_ok else 'NOT within'} the band",
            "shown": bool(free_ok),
        },
        thesis_bc_mm=THESIS_BC_MM,
        ours_bc_mm=_r(bc),
        ours_over_thesis={"a": _r(a / THESIS_A_MM), "bc": _r(bc / THESIS_BC_MM)},
        without_friction_mm={"a": _r(a_free), "bc": _r(bc_free)},
    )


def fig6_5(plot: Plot | None = None, seeds: tuple[int, ...] = SEEDS) -> dict:
    light, heavy = run(FIG64), run(replace(FIG64, m2_kg=1.0))
    later = paired(replace(FIG64, m2_kg=1.0), FIG64, _contact_s, seeds)
    smaller = paired(replace(FIG64, m2_kg=1.0), FIG64, Run.overshoot_a_mm, seeds)
    later_free = paired(replace(FRICTIONLESS, m2_kg=1.0), FRICTIONLESS, _contact_s, seeds)
    smaller_free = paired(replace(FRICTIONLESS, m2_kg=1.0), FRICTIONLESS, Run.overshoot_a_mm, seeds)
    ok = later.above_zero() and smaller.below_zero()
    return _entry(
        "fig6.5",
        "M2 = 1 kg (inertia about ×2): rise to the boundary slower, overshoot at A slightly smaller",
        "slower, smaller A",
        f"contact later by {later.text('s', 4)}; A changed by {smaller.text('mm')}",
        "",
        ok,
        "Fig. 6.5: 'the rising time … is a little slower … However, the overshoot is slightly decreased'",
        "first contact later and A smaller, each paired effect's 95 % interval on its side of 0",
        {"M2 0.51 kg": light, "M2 1 kg": heavy},
        plot,
        difference={
            "cause": "the joints' Coulomb friction and stiction (0.38, 0.45 N·m) hold the arm against the hand: it arrives slowly and A is the static "
            "deflection, which the heavier link does not lower",
            "shown_by": f"without the joints' friction: A changes by {smaller_free.text('mm')}, contact later by {later_free.text('s', 4)}",
            "shown": later_free.above_zero() and smaller_free.below_zero(),
        },
        contact_later_s=later.record(),
        a_change_mm=smaller.record(),
        a_change_without_friction_mm=smaller_free.record(),
    )


def fig6_6(plot: Plot | None = None, seeds: tuple[int, ...] = SEEDS) -> dict:
    dry, cut = run(FIG64), run(FIG66)
    smaller = paired(FIG66, FIG64, Run.overshoot_a_mm, seeds)
    smaller_free = paired(replace(FRICTIONLESS, cutting_b=10.0), FRICTIONLESS, Run.overshoot_a_mm, seeds)
    ok = smaller.below_zero()
    return _entry(
        "fig6.6",
        "cutting force B·RAND·Ẋ, B = 10 N·s/m (eq. 6.18): smaller overshoot at A",
        "A smaller",
        f"A changed by {smaller.text('mm')}",
        "mm",
        ok,
        "Fig. 6.6: 'the position error at point A is reduced … the cutting force provides additional resistance'",
        "A with cutting smaller than without: the paired effect's 95 % interval below 0",
        {"no cutting (6.4)": dry, "B = 10 (6.6)": cut},
        plot,
        difference={
            "cause": "the joints' Coulomb friction and stiction hold the arm against the hand: A is the static deflection, and the cutting force, which only resists motion, cannot lower it",
            "shown_by": f"without the joints' friction the cutting force changes A by {smaller_free.text('mm')}",
            "shown": smaller_free.below_zero(),
        },
        a_change_mm=smaller.record(),
        a_change_without_friction_mm=smaller_free.record(),
    )


def fig6_7_8(plot: Plot | None = None, seeds: tuple[int, ...] = SEEDS_TS1) -> dict:
    cases = {t: replace(FIG66, ts1_ms=t) for t in (5.0, 10.0, 20.0)}
    runs = {f"Ts1 {t:g} ms": run(c) for t, c in cases.items()}
    rs = list(runs.values())
    rough = [r.roughness() for r in rs]
    a = [r.overshoot_a_mm() for r in rs]
    speed = [r.tangential_speed_mm_s() for r in rs]
    steps = ((10.0, 5.0), (20.0, 10.0))
    d_rough = [paired(cases[x], cases[y], Run.roughness, seeds) for x, y in steps]
    d_a = [paired(cases[x], cases[y], Run.overshoot_a_mm, seeds) for x, y in steps]
    d_speed = [paired(cases[x], cases[y], Run.tangential_speed_mm_s, seeds) for x, y in steps]
    ok = all(e.above_zero() for e in d_rough + d_a) and all(e.below_zero() for e in d_speed)
    return _entry(
        "fig6.7-6.8",
        "Ts1 = 5, 10, 20 ms: jerkier along the boundary, larger error at A, slower",
        "jerkier, larger A, slower",
        f"seed 1: roughness {rough[0]:.2f}/{rough[1]:.2f}/{rough[2]:.2f}, A {a[0]:.3f}/{a[1]:.3f}/{a[2]:.3f} mm, speed {speed[0]:.2f}/{speed[1]:.2f}/{speed[2]:.2f} mm/s; "
        f"10 − 5 ms: roughness {d_rough[0].text('', 2)}, A {d_a[0].text('mm', 3)}, speed {d_speed[0].text('mm/s', 2)}; "
        f"20 − 10 ms: roughness {d_rough[1].text('', 2)}, A {d_a[1].text('mm', 3)}, speed {d_speed[1].text('mm/s', 2)}",
        "",
        ok,
        "Figs. 6.7, 6.8: 'the movement … becomes less smooth along the boundary … the position error becomes higher at position A … The velocity … is also slower'",
        "each step 5→10 and 10→20 ms: roughness and A up, speed down, each paired 95 % interval on its side of 0 (roughness: RMS of the speed along the boundary about its 0.1 s mean, over the mean)",
        runs,
        plot,
        effects={f"{x:g}-{y:g}ms": {"roughness": r.record(), "a_mm": aa.record(), "speed_mm_s": v.record()} for (x, y), r, aa, v in zip(steps, d_rough, d_a, d_speed, strict=True)},
    )


def stable_bound_mm(case: Case = FIG66) -> float:
    """The most a stable loop can penetrate under the hand: twice the static deflection of
    eq. 6.17's largest push, √(F² + N²) (RAND < 1), on the zone III spring's softest direction at
    the start (θ2 = 90°): K_c = J⁻ᵀ K_p J⁻¹ with Fig. 6.3's zone III K_p, its smallest eigenvalue.
    A stable second-order loop's response to a step force never exceeds twice its static
    deflection; the joints' friction and zone II's lower gains only lower it. Fixed from the
    gains and the hand, before any run."""
    arm = scenario.build_arm(scenario.load())
    j = np.asarray(arm.jacobian([0.0, np.pi / 2, 0.0]))[:2, :2]
    kp = np.diag(JOINT_GAINS["kp_boundary"][:2]) * K_NM_PER_UNIT
    jinv = np.linalg.inv(j)
    k_min = float(np.min(np.linalg.eigvalsh(jinv.T @ kp @ jinv)))
    f_max = float(np.hypot(case.hand_force_n, case.hand_noise_n))
    return 2.0 * f_max / k_min * 1e3


#: 1.24 mm for 6.2's hand (10 N, 10 N) on 1350 N·m/rad per joint (K_c's softest 22.8 kN/m).
STABLE_BOUND_MM = stable_bound_mm()
STABILITY_SOURCE = (
    f"the definition of stability: bounded within twice the static deflection of the hand's largest push on zone III's softest stiffness "
    f"({STABLE_BOUND_MM:.2f} mm, from the gains and the hand before any run); ρ from the same model as the lockstep (delay, velocity filter), per joint"
)


#: Fig. 6.8's rates (Ts1 = 20 ms), Fig. 6.9 adds the integral action to them.
FIG68 = replace(FIG66, ts1_ms=20.0)
FIG69 = replace(FIG68, strategy={**JOINT_GAINS, **INTEGRAL})


def interpreter_delayed(case: Case) -> Case:
    """`case` with the thesis's simulation's interpreter delay: its command acts a whole Ts1
    after the state it was computed from (6.2, Figs. 6.7–6.8: "there is also a time delay of
    T_s1 of the interpreter program"; 6.3 (3): "… will not improve the performance because of
    the time delay"), the lockstep's command landing at the last tick of the host period
    (``host_delay_ticks`` = Ts1/Ts2). Ours otherwise lands it one tick after, as the
    real-time run."""
    return replace(case, host_delay_ticks=round(case.ts1_ms * 1e3 / case.ts2_us))


def _a_after_contact_ms(r: Run) -> float:
    """When A (:meth:`Run.overshoot_a_mm`) is reached, ms after the first contact."""
    i = r.contact_index
    if i is None:
        return float("nan")
    j = int(np.searchsorted(r.t, r.t[i] + 0.3))
    return float(r.t[i + int(np.argmax(r.penetration_mm[i:j]))] - r.t[i]) * 1e3


def fig6_9(plot: Plot | None = None, seeds: tuple[int, ...] = SEEDS) -> dict:
    """Fig. 6.9: at the slow host rate the integral action does not reduce the error at A, and
    the cutter moves slower (the integral adds resistance). Two parts: the speed's paired effect
    below 0; A's not below 0 (a reduction the interval could show, and does not).

    A known difference, the interpreter's delay: with the command landing a tick after the
    state it used, the zone III gains act at once, the hand pushes the arm in slowly and A comes
    late in the 0.3 s window, where the integral has acted. With the thesis's delay of a whole
    Ts1 (:func:`interpreter_delayed`) the zone III gains come late, A is the overshoot a few ms
    after contact, over before the interpreter has seen zone III, and the integral cannot lower
    it."""
    base, integ = run(FIG68), run(FIG69)
    slower = paired(FIG69, FIG68, Run.tangential_speed_mm_s, seeds)
    a = paired(FIG69, FIG68, Run.overshoot_a_mm, seeds)
    # The same integral at Ts1 = 5 ms for comparison (our integral runs in the target every Ts2
    # tick; the host sets only whether it is on).
    a_fast = paired(replace(FIG66, strategy=FIG69.strategy), FIG66, Run.overshoot_a_mm, seeds)
    # Summed by the interpreter every Ts1 from the state it saw (strategy.integral_at = "host"),
    # not by the target every Ts2: not the cause (A is still lowered).
    host_case = replace(FIG68, strategy={**FIG69.strategy, "integral_at": "host"})
    a_host = paired(host_case, FIG68, Run.overshoot_a_mm, seeds)
    slower_host = paired(host_case, FIG68, Run.tangential_speed_mm_s, seeds)
    # The cause: the thesis's interpreter delay of a whole Ts1, switched on in claim and baseline.
    base_d, integ_d = interpreter_delayed(FIG68), interpreter_delayed(FIG69)
    a_delay = paired(integ_d, base_d, Run.overshoot_a_mm, seeds)
    slower_delay = paired(integ_d, base_d, Run.tangential_speed_mm_s, seeds)
    # With the same delay at Ts1 = 5 ms the integral lowers A: it is the slow update with its delay.
    fast_d = interpreter_delayed(FIG66)
    a_fast_delay = paired(replace(fast_d, strategy=FIG69.strategy), fast_d, Run.overshoot_a_mm, seeds)
    base_dr, integ_dr = run(base_d), run(integ_d)
    # When A comes: late in the window with one tick, at contact with the thesis's delay.
    when = {k: float(np.median([_a_after_contact_ms(run(replace(c, seed=n))) for n in seeds])) for k, c in (("tick", FIG68), ("ts1", base_d))}
    return _entry(
        "fig6.9",
        "Ts1 = 20 ms (Fig. 6.8) with integral action (K_i, τ_i 0.1 s, clamped 0.5 N·m, beyond 0.05 mm): A not reduced, slower",
        "A not reduced, slower",
        f"speed along the boundary {slower.text('mm/s', 2)}; A changed by {a.text('mm', 4)}; seed 1 {integ.tangential_speed_mm_s():.2f} vs {base.tangential_speed_mm_s():.2f} mm/s",
        "",
        slower.below_zero() and not a.below_zero(),
        "Fig. 6.9: 'the position error at point A is not reduced. The velocity of the manipulator, however, becomes even slower, because the integral gain increases the resistance force'",
        f"speed integral − none below 0, and A integral − none not below 0 (paired 95 % intervals). At Ts1 = 5 ms the same integral changes A by {a_fast.text('mm', 4)}; "
        f"summed by the host every 20 ms instead, A by {a_host.text('mm', 4)}, speed by {slower_host.text('mm/s', 2)}. A comes {when['tick']:.0f} ms after the first contact "
        f"(median over the seeds; seed 1 {base.overshoot_a_mm():.3f} mm); with the thesis's interpreter delay {when['ts1']:.0f} ms (seed 1 {base_dr.overshoot_a_mm():.3f} mm, "
        f"{integ_dr.overshoot_a_mm():.3f} mm with the integral)",
        {"Ts1 20 ms (6.8)": base, "Ts1 20 ms + integral (6.9)": integ, "6.8, delay Ts1": base_dr, "6.9, delay Ts1": integ_dr},
        plot,
        difference={
            "cause": "the interpreter's delay: ours acts on its command a tick after the state it used, the thesis's simulation a whole Ts1 later "
            "(its text for Figs. 6.7–6.9 and 6.3 (3)). With one tick the zone III gains act at once, the arm is pushed in slowly by the hand and A comes late "
            "in the window, where the integral has had time to act; with Ts1 they come late, A is the overshoot at contact, over before the "
            "interpreter has seen zone III and switched the integral on",
            "shown_by": f"with the command acting Ts1 after its state (host_delay_ticks = Ts1/Ts2 = {base_d.host_delay_ticks}) in claim and baseline: "
            f"A changed by {a_delay.text('mm', 4)}, speed by {slower_delay.text('mm/s', 2)}; A {when['ts1']:.0f} ms after contact against {when['tick']:.0f} ms "
            f"(medians); at Ts1 = 5 ms with its own delay the integral changes A by {a_fast_delay.text('mm', 4)}",
            "shown": slower_delay.below_zero() and not a_delay.below_zero(),
        },
        a_after_contact_median_ms={"one_tick": _r(when["tick"], 1), "interpreter_delay": _r(when["ts1"], 1)},
        speed_change_mm_s=slower.record(),
        a_change_mm=a.record(),
        a_change_at_ts1_5ms_mm=a_fast.record(),
        a_change_host_rate_integral_mm=a_host.record(),
        speed_change_host_rate_integral_mm_s=slower_host.record(),
        a_change_interpreter_delay_mm=a_delay.record(),
        speed_change_interpreter_delay_mm_s=slower_delay.record(),
        a_change_at_ts1_5ms_interpreter_delay_mm=a_fast_delay.record(),
    )


def ts1_delay(plot: Plot | None = None, seeds: tuple[int, ...] = SEEDS) -> dict:
    """6.3 (1): a slow Ts1 makes the movement jerky, "further worsened by a time delay of T_s1
    in the interpreter program": Fig. 6.8's case (Ts1 = 20 ms) with the command acting a whole
    Ts1 after its state (:func:`interpreter_delayed`) against a tick after it."""
    delayed = interpreter_delayed(FIG68)
    rough = paired(delayed, FIG68, Run.roughness, seeds)
    a = paired(delayed, FIG68, Run.overshoot_a_mm, seeds)
    speed = paired(delayed, FIG68, Run.tangential_speed_mm_s, seeds)
    return _entry(
        "ch6.ts1-delay",
        "Ts1 = 20 ms with the interpreter's command acting Ts1 after its state, against one tick after: jerkier",
        "jerkier",
        f"roughness {rough.text('', 3)}; A {a.text('mm', 3)}, speed {speed.text('mm/s', 2)}",
        "",
        rough.above_zero(),
        "6.3 (1): 'a slow T_s1 will cause the movement to become jerky in operation. The effect is further worsened by a time delay of T_s1 in the interpreter program'",
        "roughness (as fig6.7-6.8) delayed − not above 0 (paired 95 % interval); A and the speed reported",
        {"Ts1 20 ms (6.8)": run(FIG68), "Ts1 20 ms, delay Ts1": run(delayed)},
        plot,
        roughness_change=rough.record(),
        a_change_mm=a.record(),
        speed_change_mm_s=speed.record(),
    )


def is_unstable(r) -> bool:
    """Fig. 6.11's detector: the penetration exceeds what a stable loop could reach
    (:func:`stable_bound_mm`), or the target's position monitor stops the robot."""
    return r.max_mm() > stable_bound_mm(r.case) or r.safe_cause == "position"


def joint_radii(ts2_s: float, delay_samples: float, kd_units: tuple[float, float] = (80.0, 80.0)) -> tuple[float, float]:
    """ρ of each joint's sampled loop (rust/stability, what `knee-ctl stability` computes): the
    joint's own inertia at θ2 = 90° (the diagonal of 6.12), the zone III gains of Fig. 6.3
    (K_p 10000 units, K_d `kd_units`), the lockstep target's velocity filter, and
    `delay_samples` of computation delay (0: the torque of a tick applied from that tick, as
    the lockstep target by default and the thesis's simulation; 1: a DSP writing it at the next)."""
    model = ArmDynamics.from_rig(resolve(FIG64).rig)
    m = model.mass_matrix([0.0, np.pi / 2, 0.0])
    kp = si_gain(JOINT_GAINS["kp_boundary"][0])
    out = [float(_native.stability_map(float(m[j, j]), 0.0, np.array([ts2_s]), np.array([kp]), np.array([si_gain(kd_units[j])]), delay_samples, velocity_filter_hz(ts2_s))[0, 0, 0]) for j in (0, 1)]
    return out[0], out[1]


def spectral_radius(ts2_s: float, delay_samples: float, kd_units: tuple[float, float] = (80.0, 80.0)) -> float:
    """The thesis's per-joint analysis of the arm: the larger of its joints' (:func:`joint_radii`)."""
    return max(joint_radii(ts2_s, delay_samples, kd_units))


def coupled_radius(ts2_s: float, delay_samples: float, kd_units: tuple[float, float] = (80.0, 80.0), kp_units: float | None = None) -> float:
    """Ours, the coupled arm's (``knee_stability::coupled``): both joints sharing M(q) at
    θ2 = 90°, with :func:`joint_radii`'s gains (or K_p `kp_units` on both), filter and delay."""
    from knee_ctl.control.coupled_stability import joint_space_radii

    model = _thesis_arm()
    kp = si_gain(JOINT_GAINS["kp_boundary"][0] if kp_units is None else kp_units)
    kd = (si_gain(kd_units[0]), si_gain(kd_units[1]))
    return float(joint_space_radii(model, [np.pi / 2], (kp, kp), kd, ts2_s, delay_samples, velocity_filter_hz(ts2_s))[0])


@cache
def _thesis_arm() -> ArmDynamics:
    return ArmDynamics.from_rig(resolve(FIG64).rig)


def _thesis_inertias() -> tuple[float, float]:
    m = _thesis_arm().mass_matrix([0.0, np.pi / 2, 0.0])
    return float(m[0, 0]), float(m[1, 1])


def per_joint_model(ts2_s: float, delay_samples: float, kd_units: tuple[float, float] = (80.0, 80.0)) -> list[tuple[float, held.Held]]:
    """The thesis's per-joint radii, each against its own model: (ρ, the held one-link run of
    that joint's inertia) for joints 1 and 2."""
    rho = joint_radii(ts2_s, delay_samples, kd_units)
    kp = si_gain(JOINT_GAINS["kp_boundary"][0])
    return [(rho[j], held.one_joint(m, ts2_s, kp, si_gain(kd_units[j]), rho[j], delay_samples, velocity_filter_hz(ts2_s))) for j, m in enumerate(_thesis_inertias())]


def coupled_model(ts2_s: float, delay_samples: float, kd_units: tuple[float, float] = (80.0, 80.0), kp_units: float | None = None) -> tuple[float, held.Held]:
    """Ours coupled against its own model: (ρ, the held frictionless two-link run at θ2 = 90°)."""
    rho = coupled_radius(ts2_s, delay_samples, kd_units, kp_units)
    kp = si_gain(JOINT_GAINS["kp_boundary"][0] if kp_units is None else kp_units)
    kd = np.diag([si_gain(kd_units[0]), si_gain(kd_units[1])])
    return rho, held.two_link(ts2_s, np.diag([kp, kp]), kd, rho, delay=delay_samples, fc=velocity_filter_hz(ts2_s))


#: The K_d range of the 2 ms scan (controller units): 7.3.1's 80 down to 10.
KD_SCAN_UNITS = tuple(float(k) for k in range(10, 81))
#: The K_p values tried for what would make 2 ms stable (units), from the thesis's 10000 down.
KP_SCAN_UNITS = tuple(float(k) for k in range(10000, 999, -500))
#: Ts2 values tried for the longest stable inner period at the thesis's gains (µs).
TS2_SCAN_US = tuple(float(t) for t in range(625, 2001, 25))


def least_coupled_radius(ts2_s: float, kp_units: float) -> tuple[float, float]:
    """(least ρ, its K_d in units) over KD_SCAN_UNITS on both joints, coupled, without delay."""
    r = [(coupled_radius(ts2_s, THESIS_DELAY_SAMPLES, (k, k), kp_units), k) for k in KD_SCAN_UNITS]
    return min(r)


def what_would_make_2ms_stable() -> dict:
    """With the thesis's K_p no K_d of the scan makes 2 ms stable coupled: the least ρ, the
    largest K_p of KP_SCAN_UNITS with a stable K_d, and the longest Ts2 at the thesis's gains."""
    rho, kd = least_coupled_radius(2e-3, JOINT_GAINS["kp_boundary"][0])
    kp_ok = next(((kp, *least) for kp in KP_SCAN_UNITS if (least := least_coupled_radius(2e-3, kp))[0] < 1.0), None)
    ts2_ok = max((t for t in TS2_SCAN_US if coupled_radius(t * 1e-6, THESIS_DELAY_SAMPLES) < 1.0), default=None)
    return {
        "least_rho_at_thesis_kp": _r(rho, 4),
        "its_kd_units": kd,
        "largest_stable_kp_units": None if kp_ok is None else kp_ok[0],
        "rho_there": None if kp_ok is None else _r(kp_ok[1], 4),
        "kd_there_units": None if kp_ok is None else kp_ok[2],
        "longest_stable_ts2_us_at_thesis_gains": ts2_ok,
    }


#: The thesis's simulation computed the law and applied it in the same step (no computation
#: delay), as the lockstep target does; the checks use that and report one tick of delay too.
THESIS_DELAY_SAMPLES = 0


def fig6_10(plot: Plot | None = None) -> dict:
    """Fig. 6.10: Ts2 = 2 ms with Ts1 = 5 ms is stable. 5 ms is not a whole number of 2 ms
    ticks: the target wakes the host at the first tick after each multiple of Ts1 on its own
    clock (every 3 or 2 ticks). In lockstep at the thesis's delay (0) and at one tick, and
    the sampled loop's spectral radius at both.

    Ours is not stable. The known difference rests on the coupled analysis and measured runs:
    at 2 ms zone III's gains are unstable in the coupled loop (no K_d of 10–80 units is
    stable with K_p 10000 units), its own model (the frictionless arm held by the same gains)
    grows as it says, and with the gains the coupled analysis finds stable the held arm
    decays and the full lockstep stays within the stable bound."""
    case = replace(FIG66, ts2_us=2000.0, duration_s=4.0)
    runs = {f"delay {d:g} tick": run(replace(case, compute_delay_ticks=float(d))) for d in (0, 1)}
    r0, r1 = runs["delay 0 tick"], runs["delay 1 tick"]
    rho0, rho1 = joint_radii(2e-3, THESIS_DELAY_SAMPLES), joint_radii(2e-3, 1)
    stable = not is_unstable(r0)
    ok = stable and max(rho0) < 1.0
    # The coupled loop at the thesis's gains, against its model; and what would be stable.
    rho_c, held_c = coupled_model(2e-3, THESIS_DELAY_SAMPLES)
    would = what_would_make_2ms_stable()
    kp_fix, kd_fix = would["largest_stable_kp_units"], would["kd_there_units"]
    shown = False
    shown_by = "no K_p of the scan has a stable K_d at 2 ms"
    if kp_fix is not None:
        rho_fix, held_fix = coupled_model(2e-3, THESIS_DELAY_SAMPLES, (kd_fix, kd_fix), kp_fix)
        fix_case = replace(case, strategy={**JOINT_GAINS, "kp_boundary": [kp_fix, kp_fix, JOINT_GAINS["kp_boundary"][2]], "kd_boundary": [kd_fix, kd_fix, JOINT_GAINS["kd_boundary"][2]]})
        fixed = run(fix_case)
        runs[f"zone III {kp_fix:g}/{kd_fix:g} units (coupled-stable)"] = fixed
        shown = held_c.agrees(rho_c) and rho_c > 1.0 and held_fix.agrees(rho_fix) and rho_fix < 1.0 and not is_unstable(fixed)
        shown_by = (
            f"coupled ρ {rho_c:.3f} at the thesis's gains: the frictionless arm held by them {held_c.text()}; "
            f"at K_p {kp_fix:g}, K_d {kd_fix:g} units coupled ρ {rho_fix:.3f}: the held arm {held_fix.text()}, and the full lockstep peaks at {fixed.max_mm():.3f} mm "
            f"(stable bound {stable_bound_mm(fix_case):.2f} mm), stopped by '{fixed.safe_cause}'"
        )
    return _entry(
        "fig6.10",
        "Ts2 = 2 ms, Ts1 = 5 ms (not a whole number of ticks): stable, without computation delay (the thesis's simulation); one tick of delay reported",
        "stable",
        f"delay 0: peak {r0.max_mm():.3f} mm, stopped by '{r0.safe_cause}', ρ joint 1/2 = {rho0[0]:.3f}/{rho0[1]:.3f} (per joint), coupled {rho_c:.3f}; "
        f"delay 1 tick: peak {r1.max_mm():.2f} mm, stopped by '{r1.safe_cause}', ρ = {rho1[0]:.3f}/{rho1[1]:.3f}; "
        f"with K_p 10000 units no K_d from 10 to 80 is stable coupled (least ρ {would['least_rho_at_thesis_kp']:.3f} at {would['its_kd_units']:g}); "
        f"stable: K_p ≤ {kp_fix:g} units (K_d {kd_fix:g}, ρ {would['rho_there']}) or, at the thesis's gains, Ts2 ≤ {would['longest_stable_ts2_us_at_thesis_gains']:g} µs",
        "",
        ok,
        "Fig. 6.10: the response with T_s2 = 0.002 s (T_s1 = 0.005 s) stays stable",
        f"at delay 0: lockstep peak ≤ {STABLE_BOUND_MM:.2f} mm (twice the static deflection of the hand's largest push) without the monitor tripping, and ρ < 1 on both joints",
        runs,
        plot,
        kind="matches",
        tolerance=f"stable: ρ < 1 and the lockstep stays within {STABLE_BOUND_MM:.2f} mm",
        source=STABILITY_SOURCE,
        difference={
            "cause": f"the coupled arm's zone III loop is unstable at a 2 ms tick: both joints carry the same gains, so its modes have the inertias of eig(M) "
            f"(the lighter 0.0064 kg·m², not M22's 0.0132): ρ {rho_c:.3f} at K_p 10000/K_d 80 units, and no K_d from 10 to 80 units is stable with that K_p "
            f"(least ρ {would['least_rho_at_thesis_kp']:.3f} at {would['its_kd_units']:g} units)",
            "shown_by": shown_by,
            "shown": bool(shown),
        },
        spectral_radius={"delay_0": [_r(x, 4) for x in rho0], "delay_1": [_r(x, 4) for x in rho1]},
        coupled_spectral_radius={"delay_0": _r(rho_c, 4), "delay_1": _r(coupled_radius(2e-3, 1), 4)},
        coupled_model={"rho": _r(rho_c, 4), "held_arm": held_c.text(), "agrees": held_c.agrees(rho_c)},
        what_would_be_stable=would,
        unstable_at_one_tick=is_unstable(r1),
    )


def fig6_11(plot: Plot | None = None) -> dict:
    """Instability, two ways. (1) Lockstep at Ts1 = 5 ms with Ts2 = Ts1 = 5 ms (the thesis's
    extreme case: one inner tick per host period, the command landing one tick after the state
    it used; `rates.allow_equal_rates`, lockstep only) against Ts2 = 1 ms: unstable = the
    penetration exceeds what a stable loop could reach (:func:`stable_bound_mm`) / the position monitor stops the robot. (2) The
    sampled loop's spectral radius (:func:`spectral_radius`) at 5 ms and 1 ms, with no
    computation delay (the lockstep's and the thesis's) and with one tick: > 1 is unstable.

    Both analyses are checked, each against its own model (:mod:`knee_ctl.thesis.held`): the
    thesis's per-joint radii against one link of each joint's inertia held by the same gains,
    ours coupled against the frictionless two-link arm held by them; each must agree on growth
    or decay at both Ts2. The coupled analysis finds 1 ms unstable too: the full lockstep's
    stability there is the friction's and the zone logic's."""
    case = replace(FIG66, duration_s=2.0)
    fast, slow = run(case), run(replace(case, ts2_us=5000.0))
    fast1, slow1 = run(replace(case, compute_delay_ticks=1.0)), run(replace(case, ts2_us=5000.0, compute_delay_ticks=1.0))
    fast_cause, slow_cause = fast.safe_cause, slow.safe_cause
    rho = {d: (spectral_radius(1e-3, d), spectral_radius(5e-3, d)) for d in (THESIS_DELAY_SAMPLES, 1)}
    unstable = is_unstable(slow)
    stable = not is_unstable(fast)
    per_joint = {ts: per_joint_model(ts, THESIS_DELAY_SAMPLES) for ts in (1e-3, 5e-3)}
    coupled_runs = {ts: coupled_model(ts, THESIS_DELAY_SAMPLES) for ts in (1e-3, 5e-3)}
    per_joint_agrees = all(h.agrees(r) for v in per_joint.values() for r, h in v)
    coupled_agrees = all(h.agrees(r) for r, h in coupled_runs.values())
    ok = unstable and stable and rho[0][1] > 1.0 > rho[0][0] and per_joint_agrees and coupled_agrees
    coupled = (coupled_runs[1e-3][0], coupled_runs[5e-3][0])
    fast_nf = run(replace(case, friction=False))
    # With one tick of delay the same gains lose joint 2 at 1 ms already (ρ > 1).
    agree_at_one_tick = (rho[1][0] < 1.0) == (not is_unstable(fast1)) and (rho[1][1] > 1.0) == is_unstable(slow1)

    def models(ts: float) -> str:
        joints = "; ".join(f"joint {j + 1} ρ {r:.3f}: {h.text()}" for j, (r, h) in enumerate(per_joint[ts]))
        rc, hc = coupled_runs[ts]
        return f"Ts2 {ts * 1e3:g} ms: per joint {joints}; coupled ρ {rc:.3f}: the held arm {hc.text()}"

    return _entry(
        "fig6.11",
        "Ts2 = Ts1 = 5 ms unstable, Ts2 = 1 ms stable",
        "unstable",
        f"Ts2 5 ms: peak {slow.max_mm():.2f} mm, stopped by '{slow_cause}' (one tick of delay: {slow1.max_mm():.2f} mm, '{slow1.safe_cause}'); "
        f"Ts2 1 ms: peak {fast.max_mm():.3f} mm (one tick: {fast1.max_mm():.3f} mm); "
        f"ρ(5 ms) = {rho[0][1]:.3f}, ρ(1 ms) = {rho[0][0]:.3f} without delay; {rho[1][1]:.3f} and {rho[1][0]:.3f} with one tick (the thesis's per-joint analysis); "
        f"coupled arm without delay ρ(5 ms) = {coupled[1]:.3f}, ρ(1 ms) = {coupled[0]:.3f} (1 ms unstable without friction: the lockstep without the joints' friction "
        f"peaks at {fast_nf.max_mm():.3f} mm, stopped by '{fast_nf.safe_cause}', the zone logic bounding it); each analysis against its own model: {models(1e-3)}; {models(5e-3)}",
        "",
        ok,
        "Fig. 6.11: 'in the extreme case when T_s2 = 0.005, which is equal to T_s1, the system becomes unstable'",
        f"at the thesis's delay (0): lockstep Ts2 5 ms: peak > {STABLE_BOUND_MM:.2f} mm or the position monitor trips, Ts2 1 ms: peak ≤ {STABLE_BOUND_MM:.2f} mm; and ρ(5 ms) > 1 > ρ(1 ms) "
        f"(ρ: the larger joint's); and each analysis agrees with its own held model on growth or decay at both Ts2 (per joint {'agree' if per_joint_agrees else 'DISAGREE'}, "
        f"coupled {'agree' if coupled_agrees else 'DISAGREE'}). At one tick of delay reported: ρ and the lockstep {'agree' if agree_at_one_tick else 'DISAGREE'} at both Ts2",
        {"Ts2 1 ms (Ts1 5 ms)": fast, "Ts2 = Ts1 = 5 ms": slow, "Ts2 1 ms, delay 1 tick": fast1, "Ts2 = Ts1, delay 1 tick": slow1},
        plot,
        kind="matches",
        tolerance=f"stable: ρ < 1 and the lockstep within {STABLE_BOUND_MM:.2f} mm; unstable: ρ > 1 and the lockstep beyond it or tripped; "
        "each ρ's held model grows (error ×3 and the effort at its limit) where ρ > 1 and decays (inside half its start) where ρ < 1",
        source=STABILITY_SOURCE + "; the detector is tested on a stable and an unstable run; the held models: knee_ctl/thesis/held.py",
        spectral_radius={"delay_0": {"ts2_1ms": _r(rho[0][0], 4), "ts2_5ms": _r(rho[0][1], 4)}, "delay_1": {"ts2_1ms": _r(rho[1][0], 4), "ts2_5ms": _r(rho[1][1], 4)}},
        coupled_spectral_radius={"delay_0": {"ts2_1ms": _r(coupled[0], 4), "ts2_5ms": _r(coupled[1], 4)}},
        own_models={f"ts2_{ts * 1e3:g}ms": {"per_joint": [h.text() for _, h in per_joint[ts]], "coupled": coupled_runs[ts][1].text()} for ts in (1e-3, 5e-3)},
        peak_without_friction_mm={"ts2_1ms": _r(fast_nf.max_mm(), 4)},
        stopped_by={"ts2_1ms": fast_cause, "ts2_5ms": slow_cause, "ts2_1ms_delay_1": fast1.safe_cause, "ts2_5ms_delay_1": slow1.safe_cause},
        one_tick_model_agrees_with_lockstep=agree_at_one_tick,
    )


def fig6_12_14(plot: Plot | None = None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    cart_case = replace(FIG66, strategy=CARTESIAN)
    dec_case = replace(FIG66, strategy={**CARTESIAN, "decoupling": True, "cutting_compensation_n_s_per_m": 5.0})
    joint, cart, dec = run(FIG66), run(cart_case), run(dec_case)
    less = paired(cart_case, FIG66, Run.max_mm, seeds)
    faster = paired(dec_case, cart_case, Run.tangential_speed_mm_s, seeds)
    ok = less.below_zero() and faster.above_zero()
    return _entry(
        "fig6.12-6.14",
        "Cartesian stiffness and damping (5.31) against independent joints: less error; with decoupling (5.32) faster",
        "less error; faster",
        f"peak {less.text('mm', 3)} (seed 1: {cart.max_mm():.3f} vs {joint.max_mm():.3f} mm); "
        f"speed {faster.text('mm/s', 2)} (seed 1: {dec.tangential_speed_mm_s():.2f} vs {cart.tangential_speed_mm_s():.2f})",
        "",
        ok,
        "Figs. 6.12–6.14: 'position error in Fig. 6.12 is less than that in Fig. 6.4' … 'with feedforward decoupling … The movement … is faster'",
        "peak penetration Cartesian − joint below 0, speed along the boundary decoupled − not above 0 (paired 95 % intervals)",
        {"joint (6.6)": joint, "Cartesian (6.13)": cart, "Cartesian + decoupling (6.14)": dec},
        plot,
        peak_change_mm=less.record(),
        speed_change_mm_s=faster.record(),
    )


def easier(
    cid: str,
    what: str,
    baseline: tuple[str, Case],
    claim: tuple[str, Case],
    quote: str,
    criterion: str,
    seeds: tuple[int, ...],
    plot: Plot | None,
    note: str = "",
    more_runs: dict[str, Run] | None = None,
    **extra,
) -> dict:
    """The "easier to move" checks (Figs. 6.15, 7.21, 7.23, 6.3 (5)): the claim's strategy
    against the baseline's at the same hand, the paired effect on the mean speed along the
    boundary above 0. `baseline` and `claim` are (label in the figure, case); `note` follows
    seed 1's speeds in the entry's text."""
    (base_label, base_case), (claim_label, claim_case) = baseline, claim
    base, easy = run(base_case), run(claim_case)
    faster = paired(claim_case, base_case, Run.tangential_speed_mm_s, seeds)
    ease = easy.tangential_speed_mm_s() / max(base.tangential_speed_mm_s(), 1e-9)
    return _entry(
        cid,
        what,
        "easier",
        f"speed along the boundary {faster.text('mm/s', 2)}; seed 1 {ease:.1f}× ({easy.tangential_speed_mm_s():.2f} vs {base.tangential_speed_mm_s():.2f} mm/s){note}",
        "",
        faster.above_zero(),
        quote,
        criterion,
        {base_label: base, claim_label: easy, **(more_runs or {})},
        plot,
        speed_change_mm_s=faster.record(),
        **extra,
    )


def fig6_15(plot: Plot | None = None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    damp_case = replace(FIG66, strategy=DAMPING)
    joint, damp = run(FIG66), run(damp_case)
    held = run(replace(FIG66, strategy={**DAMPING, "normal_feedforward": True}))
    # Easier to operate: faster along the boundary for the same hand.
    return easier(
        "fig6.15",
        "modified damping (K_f 0.02/0.01, K_p to 20000, K_d 10 in zone I): easier to move than implicit joint control",
        ("implicit joint (6.6)", FIG66),
        ("damping, no θ̇_d2 (6.15)", damp_case),
        "Fig. 6.15: 'the manipulator is easier to operate and the position error is also smaller'",
        "speed along the boundary damping − implicit joint above 0 at the same hand (paired 95 % interval); the error is fig6.15-error",
        seeds,
        plot,
        note=f" at hand force {damp.mean_hand_force_n():.1f} vs {joint.mean_hand_force_n():.1f} N",
        more_runs={"damping with θ̇_d2": held},
        with_normal_feedforward=held.summary(),
    )


def cartesian_easier(plot: Plot | None = None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    """6.3 (5): the Cartesian design is "easier to be moved along the boundary" than independent
    joint control (Fig. 6.12–6.13 against 6.4–6.6; the same runs as fig6.12-6.14)."""
    return easier(
        "ch6.cartesian-easier",
        "Cartesian stiffness and damping (5.31) against independent joints: easier to move along the boundary",
        ("joint (6.6)", FIG66),
        ("Cartesian (6.13)", replace(FIG66, strategy=CARTESIAN)),
        "6.3 (5): 'by using Cartesian stiffness design, the manipulator is easier to be moved along the boundary and the position error is smaller compared to that of independent joint control'",
        "speed along the boundary Cartesian − joint above 0 at the same hand (paired 95 % interval); the error is fig6.12-6.14",
        seeds,
        plot,
    )


def ts1_stable(plot: Plot | None = None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    """6.3 (1): "T_s1 is not critical to the stability of the system": at Ts1 = 5, 10 and 20 ms
    (Figs. 6.6–6.8's cases) every seed stays within the stability bound."""
    peaks = {t: [run(replace(FIG66, ts1_ms=t, seed=k)) for k in seeds] for t in (5.0, 10.0, 20.0)}
    worst = {t: max(r.max_mm() for r in rs) for t, rs in peaks.items()}
    unstable = {t: [r.case.seed for r in rs if is_unstable(r)] for t, rs in peaks.items()}
    ok = not any(unstable.values())
    return _entry(
        "ch6.ts1-stable",
        "Ts1 = 5, 10, 20 ms with Ts2 = 1 ms: stable at every host period",
        "stable",
        f"largest peak over {len(seeds)} seeds {worst[5.0]:.3f} / {worst[10.0]:.3f} / {worst[20.0]:.3f} mm; unstable seeds {unstable[5.0]} / {unstable[10.0]} / {unstable[20.0]}",
        "mm",
        ok,
        "6.3 (1): 'The sampling interval of the interpreter … T_s1, is not critical to the stability of the system. However, a slow T_s1 will cause the movement to become jerky'",
        f"no seed at any Ts1 beyond {STABLE_BOUND_MM:.2f} mm or stopped by the position monitor (:func:`is_unstable`)",
        {f"Ts1 {t:g} ms": rs[0] for t, rs in peaks.items()},
        plot,
        kind="matches",
        tolerance=f"stable: every run within {STABLE_BOUND_MM:.2f} mm, none tripped",
        source=STABILITY_SOURCE,
        worst_peak_mm={f"{t:g}ms": _r(v) for t, v in worst.items()},
    )


#: The seeds the matched-speed hand scale is tuned on: none of the checks' (1–32, and 33–143
#: for Fig. 6.8), so the peak errors compared at that scale are held out. Two: tuned on one
#: (901 alone), the tibial contour's held-out speeds still differed by +0.96 mm/s [+0.45, +1.47].
TUNING_SEEDS = (901, 902)


def matched_speed_scale(claim: Case, baseline: Case, iterations: int = 7, seeds: tuple[int, ...] = TUNING_SEEDS) -> float:
    """The factor on the claim's hand (force and noise of eq. 6.17) that makes its mean speed
    along the boundary the baseline's, both averaged over `seeds` (bisection on a log scale
    from 0.05 to 1: 7 halvings leave it within 2.4 %)."""
    goal = float(np.mean([run(replace(baseline, seed=k)).tangential_speed_mm_s() for k in seeds]))
    lo, hi = 0.05, 1.0
    for _ in range(iterations):
        mid = float(np.sqrt(lo * hi))
        c = replace(claim, hand_force_n=claim.hand_force_n * mid, hand_noise_n=claim.hand_noise_n * mid)
        if np.mean([run(replace(c, seed=k)).tangential_speed_mm_s() for k in seeds]) > goal:
            hi = mid
        else:
            lo = mid
    return float(np.sqrt(lo * hi))


def error_at_matched_speed(cid: str, joint_case: Case, damp_case: Case, seeds: tuple[int, ...], plot: Plot | None, quote: str, what: str) -> dict:
    """Modified damping's peak error against implicit joint control's, at the same hand (the
    literal claim: it fails) and at the same speed along the boundary (the hand scaled down
    for modified damping, which otherwise slides several times faster: the error grows with
    speed). The scale is tuned on TUNING_SEEDS and the comparison made on the check's seeds,
    which it never saw."""
    if set(seeds) & set(TUNING_SEEDS):
        raise ValueError(f"{cid}: the check's seeds must not include the tuning seeds {TUNING_SEEDS}")
    scale = matched_speed_scale(damp_case, joint_case)
    slow_case = replace(damp_case, hand_force_n=damp_case.hand_force_n * scale, hand_noise_n=damp_case.hand_noise_n * scale)
    held_case = replace(damp_case, strategy={**damp_case.strategy, "normal_feedforward": True})
    joint, damp, slow, held = run(joint_case), run(damp_case), run(slow_case), run(held_case)
    # Why θ̇_d2 stalls the cutter (5.41): switch off, one at a time, the joints' friction and
    # the printed hand's turn at r ≥ R exactly (seed 1).
    held_free = run(replace(held_case, friction=False))
    held_turn = run(replace(held_case, hand_turn_inside_mm=0.05))
    joint_free, damp_free = run(replace(joint_case, friction=False)), run(replace(damp_case, friction=False))
    stall = {
        "with θ̇_d2": held.summary(),
        "with θ̇_d2, no friction": held_free.summary(),
        "with θ̇_d2, hand turns 0.05 mm inside": held_turn.summary(),
        "implicit joint, no friction": joint_free.summary(),
        "damping without θ̇_d2, no friction": damp_free.summary(),
    }
    for k, r in zip(stall, (held, held_free, held_turn, joint_free, damp_free), strict=True):
        stall[k]["peak_mm"] = _r(r.max_mm())
    same_force = paired(damp_case, joint_case, Run.max_mm, seeds)
    same_speed = paired(slow_case, joint_case, Run.max_mm, seeds)
    speeds = paired(slow_case, joint_case, Run.tangential_speed_mm_s, seeds)
    return _entry(
        cid,
        what,
        "smaller",
        f"the thesis's claim at the same hand {'holds' if same_force.below_zero() else 'FAILS'}: peak {same_force.text('mm', 3)}; "
        f"same speed (hand ×{scale:.3f}, tuned on seed(s) {', '.join(map(str, TUNING_SEEDS))}; the pairs held out): peak {same_speed.text('mm', 3)}, speed {speeds.text('mm/s', 2)}",
        "mm",
        same_force.below_zero(),
        quote,
        "peak penetration damping − implicit joint below 0 at the same hand (paired 95 % interval). With θ̇_d2 (5.41), seed 1: "
        f"{held.max_mm():.3f} mm at {held.tangential_speed_mm_s():.2f} mm/s (implicit joint {joint.max_mm():.3f} mm at {joint.tangential_speed_mm_s():.2f} mm/s): "
        f"{'it stalls' if held.tangential_speed_mm_s() < 1.0 else 'it slides'}; "
        f"without the joints' friction it slides ({held_free.max_mm():.3f} mm at {held_free.tangential_speed_mm_s():.2f} mm/s, implicit joint "
        f"{joint_free.max_mm():.3f} mm at {joint_free.tangential_speed_mm_s():.2f}), and with the hand turning along the boundary 0.05 mm inside it "
        f"({held_turn.max_mm():.3f} mm at {held_turn.tangential_speed_mm_s():.2f} mm/s)",
        {"implicit joint": joint, "damping, same hand": damp, f"damping, hand ×{scale:.2f} (same speed)": slow, "damping with θ̇_d2": held},
        plot,
        difference={
            "cause": "the thesis's claim at the same hand fails: modified damping slides several times faster along the boundary at the same hand, and the error grows with speed",
            "shown_by": f"the hand scaled by {scale:.3f} for modified damping (tuned on seed(s) {', '.join(map(str, TUNING_SEEDS))} so that both slide at the same speed), "
            f"on the held-out seeds: peak {same_speed.text('mm', 3)}, speed {speeds.text('mm/s', 2)}",
            # The cause is shown only where the speeds did match on the held-out seeds.
            "shown": same_speed.below_zero() and not (speeds.below_zero() or speeds.above_zero()),
        },
        hand_scale_for_matched_speed=_r(scale, 4),
        hand_scale_tuned_on_seeds=list(TUNING_SEEDS),
        thesis_claim_at_same_hand="holds" if same_force.below_zero() else "fails",
        peak_change_same_hand_mm=same_force.record(),
        peak_change_same_speed_mm=same_speed.record(),
        speed_change_same_speed_mm_s=speeds.record(),
        normal_feedforward_stall=stall,
    )


def fig6_15_error(plot: Plot | None = None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    """The second half of Fig. 6.15's claim, kept apart because at the same hand ours does not reproduce it."""
    return error_at_matched_speed(
        "fig6.15-error",
        FIG66,
        replace(FIG66, strategy=DAMPING),
        seeds,
        plot,
        "Fig. 6.15: 'the position error is also smaller by performing the modified damping control algorithm'",
        "modified damping: smaller position error than implicit joint control",
    )


def fig6_16(plot: Plot | None = None, seeds: tuple[int, ...] = SEEDS) -> dict:
    """Fig. 6.16 shows the position error over the run: judged on its peak. Two candidate
    causes of a peak not reduced are measured and reported: the peak coming at the first
    contact, before the integral (on beyond 0.05 mm, τ_i 0.1 s) builds up (the peak while
    sliding, from 0.3 s after contact, is compared too), and the hand's random push changing
    faster than the integral acts (the same runs without eq. 6.17's noise)."""
    plain_case = replace(FIG66, strategy=DAMPING)
    integ_case = replace(FIG66, strategy={**DAMPING, **INTEGRAL})
    plain, integ = run(plain_case), run(integ_case)
    mean = paired(integ_case, plain_case, Run.mean_zone3_mm, seeds)
    peak = paired(integ_case, plain_case, Run.max_mm, seeds)
    sliding = paired(integ_case, plain_case, Run.along_max_mm, seeds)
    at_contact = sum(run(replace(plain_case, seed=k)).overshoot_a_mm() >= run(replace(plain_case, seed=k)).max_mm() - 1e-9 for k in seeds)
    quiet_plain, quiet_integ = run(replace(plain_case, hand_noise_n=0.0)), run(replace(integ_case, hand_noise_n=0.0))
    return _entry(
        "fig6.16",
        "modified damping with integral action (zone III beyond 0.05 mm, clamped 0.5 N·m): smaller position error",
        "smaller",
        f"peak penetration changed by {peak.text('mm', 3)} (the baseline's peak at first contact on {at_contact} of {len(seeds)} seeds); "
        f"peak while sliding (from 0.3 s after contact) by {sliding.text('mm', 3)}; without the hand's noise the peak {quiet_plain.max_mm():.4f} → {quiet_integ.max_mm():.4f} mm; "
        f"mean penetration by {mean.text('mm')}",
        "mm",
        peak.below_zero(),
        "Fig. 6.16: 'It can be seen that position error is reduced by the integral gain'",
        "the peak penetration (what the figure shows), integral − none, below 0 (paired 95 % interval); the peak while sliding, the noiseless pair and the mean reported",
        {"damping (6.15)": plain, "damping + integral (6.16)": integ},
        plot,
        peak_change_mm=peak.record(),
        sliding_peak_change_mm=sliding.record(),
        mean_change_mm=mean.record(),
        peak_at_contact_seeds=int(at_contact),
        noiseless_peak_mm={"without": _r(quiet_plain.max_mm(), 4), "with": _r(quiet_integ.max_mm(), 4)},
    )


def fig6_17(plot: Plot | None = None, seeds: tuple[int, ...] = SEEDS) -> dict:
    heavy = replace(FIG66, m2_kg=2.0)
    plain = replace(heavy, strategy=DAMPING)
    # f* of 5.32 is 6.15's F = τ_fric + τ_c: friction and the cutting force's mean (B/2 of 6.18).
    decoupled = replace(heavy, strategy={**DAMPING, "name": "damping-decoupled", "cutting_compensation_n_s_per_m": 5.0})
    damp, dec = run(plain), run(decoupled)
    no_cut = run(replace(heavy, strategy={**DAMPING, "name": "damping-decoupled"}))
    # How much the result depends on the low-pass before θ̈_d (knee_ctl/strategies/decoupling.py).
    filt = {ms: run(replace(decoupled, strategy={**decoupled.strategy, "decoupling_filter_ms": ms})).max_mm() for ms in (0.0, 10.0, 40.0)}
    error = paired(decoupled, plain, Run.max_mm, seeds)
    rough = paired(decoupled, plain, Run.roughness, seeds)
    return _entry(
        "fig6.17",
        "M2 = 2 kg: modified damping with nonlinear decoupling (5.32) against without: smaller error (and smoother)",
        "smaller, smoother",
        f"peak error changed by {error.text('mm', 3)}; roughness by {rough.text('', 3)}",
        "mm",
        error.below_zero() and rough.below_zero(),
        "Fig. 6.17: 'the movement of the manipulator is more smooth and the position error is also smaller by using the decoupling method'",
        "peak penetration and roughness, decoupled (full f*: friction and mean cutting force; θ̇_d low-passed over 20 ms before θ̈_d) − "
        f"not, both below 0 (paired 95 % intervals). Seed 1: {dec.max_mm():.3f} vs {damp.max_mm():.3f} mm; without the cutting term in f* "
        f"{no_cut.max_mm():.3f} mm; with the low-pass at 0 / 10 / 40 ms {filt[0.0]:.3f} / {filt[10.0]:.3f} / {filt[40.0]:.3f} mm",
        {"damping, M2 2 kg": damp, "damping-decoupled, M2 2 kg": dec, "decoupled without τ_c*": no_cut},
        plot,
        peak_change_mm=error.record(),
        roughness_change=rough.record(),
        peak_without_cutting_term_mm=_r(no_cut.max_mm()),
        peak_by_filter_ms={f"{ms:g}": _r(v) for ms, v in filt.items()},
    )


def checks() -> list[tuple[str, Callable[..., dict]]]:
    return [
        ("fig6.4", fig6_4),
        ("fig6.5", fig6_5),
        ("fig6.6", fig6_6),
        ("fig6.7-6.8", fig6_7_8),
        ("fig6.9", fig6_9),
        ("ch6.ts1-delay", ts1_delay),
        ("fig6.10", fig6_10),
        ("fig6.11", fig6_11),
        ("ch6.ts1-stable", ts1_stable),
        ("fig6.12-6.14", fig6_12_14),
        ("ch6.cartesian-easier", cartesian_easier),
        ("fig6.15", fig6_15),
        ("fig6.15-error", fig6_15_error),
        ("fig6.16", fig6_16),
        ("fig6.17", fig6_17),
    ]
