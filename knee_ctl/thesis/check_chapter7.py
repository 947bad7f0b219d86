"""Chapter 7's experiments (7.3–7.4) on the simulated 3-DOF rig, in lockstep.

The 20 mm circle of Fig. 7.12 (zone I r < 10 mm, zone II to 20 mm) about the cutter's start,
θ1 = 0, θ2 = 90°, Ts1 = 5 ms, Ts2 = 1 ms, the gains of Fig. 6.3 (7.3.1: 10000 and 80 per joint).
The thesis's surgeon pushed with "about 20 N"; our hand is eq. 6.17 scaled so that its peak at
the boundary is 20 N: FORCE = NOISE = 20/√2 N (the along-boundary push and the largest outward
push, √(FORCE² + NOISE²) = 20 N). The force sensor, its noise and the ADC are the rig's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from knee_ctl.arm.dynamics import ArmDynamics
from knee_ctl.config import scenario
from knee_ctl.thesis import kf_limit
from knee_ctl.thesis.check_chapter6 import DAMPING, DIRECTION_SOURCE, SEEDS_LARGE, _entry, _r, easier, error_at_matched_speed, paired
from knee_ctl.thesis.closed_form import K_NM_PER_UNIT
from knee_ctl.thesis.two_link import Case, Cone, Contour, Dome, Line, Run, cartesian_gains, run
from knee_ctl.thesis.verdict import Effect, judge

F20 = 20.0 / math.sqrt(2.0)
FIG712 = Case(radius_mm=20.0, zone2_mm=10.0, hand_force_n=F20, hand_noise_n=F20, duration_s=6.0)
THESIS_MM = 0.4
#: "About 0.4 mm when the external force is 20 N" to the print's one figure: ± 0.05 mm. Our
#: hand peaks at 20 N, the force the thesis reads the error at, so the push adds no spread; the
#: seeds' spread is the mean's 95 % interval, which must lie inside.
PRINT_HALF_MM = 0.05
PRINT_SOURCE = (
    "the printed figure to its one figure (± 0.05 mm), at our hand's 20 N peak (the force the thesis reads the error at); "
    "the mean over the seeds, its 95 % t-interval inside the band; fixed from the print before the run"
)


def _peaks(case: Case, seeds: tuple[int, ...]) -> list[Run]:
    return [run(replace(case, seed=k)) for k in seeds]


def _mean_interval(values: list[float]) -> tuple[float, float, float]:
    e = Effect(tuple(range(len(values))), tuple(values))
    lo, hi = e.interval
    return e.mean, lo, hi


def fig7_12(plot=None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    rs = _peaks(FIG712, seeds)
    mean, lo, hi = _mean_interval([r.max_mm() for r in rs])
    band = (round(THESIS_MM - PRINT_HALF_MM, 4), round(THESIS_MM + PRINT_HALF_MM, 4))
    ok = band[0] <= lo and hi <= band[1] and all(r.safe_cause == "none" for r in rs)
    return _entry(
        "fig7.12",
        "20 mm circle (zones 10/20 mm), independent joint control, hand peak 20 N: radius error",
        THESIS_MM,
        _r(mean),
        "mm",
        ok,
        "7.3.1, Fig. 7.12: 'The radius error is about 0.4mm when the external force is 20N'",
        f"mean peak radius error {mean:.3f} mm (95 % [{lo:.3f}, {hi:.3f}], {len(seeds)} seeds) inside {band[0]:g}–{band[1]:g} mm, no seed stopped",
        {"Fig. 7.12": rs[0]},
        plot,
        kind="matches",
        tolerance=f"{band[0]:g}–{band[1]:g} mm (the mean's 95 % interval inside)",
        source=PRINT_SOURCE,
        rel_error=_r(abs(mean - THESIS_MM) / THESIS_MM, 4),
        peak_mm_by_seed=[_r(r.max_mm()) for r in rs],
        mean_hand_force_n=_r(rs[0].mean_hand_force_n(), 2),
    )


def fig7_21(plot=None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    return easier(
        "fig7.21",
        "20 mm circle, modified damping (gains of Fig. 6.15, the force filter of Fig. 7.20) against implicit joint control: easier",
        ("implicit joint (7.12)", FIG712),
        ("damping (7.21)", replace(FIG712, strategy=DAMPING)),
        "7.4, Fig. 7.21: 'by modified damping control the manipulator can be operated more easily'",
        "speed along the boundary damping − implicit joint above 0 at the same hand (paired 95 % interval)",
        seeds,
        plot,
    )


def fig7_21_error(plot=None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    return error_at_matched_speed(
        "fig7.21-error",
        FIG712,
        replace(FIG712, strategy=DAMPING),
        seeds,
        plot,
        "7.4, Fig. 7.21: '… and also have smaller position error compared to that by implicit force control'",
        "20 mm circle: modified damping's radius error against implicit joint control's",
    )


def coupling(plot=None) -> dict:
    """7.3.2: at θ2 = 90° with θ̇1 = θ̇2 = 1 rad/s the velocity terms are 0.033 and 0.011 N·m."""
    model = ArmDynamics.from_rig(scenario.load().rig)
    q, dq = [0.0, math.pi / 2, 0.0], [1.0, 1.0, 0.0]
    h = model.coriolis(q, dq)
    arm = scenario.build_arm(scenario.load())
    v = float(np.linalg.norm(arm.jacobian(q)[:2, :2] @ np.array(dq[:2])))
    ok = abs(abs(h[0]) - 0.033) <= 0.0005 and abs(h[1] - 0.011) <= 0.0005
    e = {
        "id": "ch7.coupling",
        "what": "velocity-related (Coriolis/centrifugal) torques at θ2 = 90°, θ̇ = (1, 1) rad/s, from the host's dynamics model",
        "thesis": 0.033,
        "ours": _r(abs(h[0]), 4),
        "unit": "N·m",
        "rel_error": _r(abs(abs(h[0]) - 0.033) / 0.033, 4),
        "pass": bool(ok),
        "thesis_text": "7.3.2: 'velocity-related forces are equal to 0.033Nm and 0.011Nm for joints one and two … the velocity of the manipulator is equal to 0.44 m/sec'",
        "criterion": f"joint 1 within 0.0005 N·m of 0.033, joint 2 within 0.0005 of 0.011 (ours {h[1]:.4f}); the speed is ‖J θ̇‖ = {v:.3f} m/s, not 0.44 "
        "(0.44 = L1 + 2 L2, the links' tip speeds added, not the vector sum)",
        "figure": None,
        "ours_joint2_nm": _r(h[1], 4),
        "speed_m_s": _r(v, 4),
    }
    return judge(e, "matches", "±0.0005 N·m on each joint", "the printed figures' precision (three decimals)")


#: 7.6: "Position error can be effectively controlled within 0.5 mm when the external force is
#: equal to 20N" (over 7.3–7.4's experiments, the tibial shape of Figs. 7.14–7.15 among them).
WITHIN_MM = 0.5
#: 7.5: "the total cutting error is less than 1 mm" (the cuts of Figs. 7.24–7.27) and "the overall
#: cutting error of animal bones by the rig is less than 1 mm" (the dome among them, Fig. 7.35).
CUT_WITHIN_MM = 1.0
BOUND_SOURCE = "the thesis's printed bound; ours is the largest peak over 8 hands (seeds), a bound having to hold for every hand, not one"


def bound_check(cid: str, what: str, case: Case, bound_mm: float, quote: str, seeds: tuple[int, ...], plot, **extra) -> dict:
    """The largest peak penetration over the seeds below `bound_mm`, and no run stopped."""
    runs = [run(replace(case, seed=k)) for k in seeds]
    peaks = [x.max_mm() for x in runs]
    i = int(np.argmax(peaks))
    worst, seed = float(peaks[i]), seeds[i]
    r = run(case)
    stopped = [k for k, x in zip(seeds, runs, strict=True) if x.safe_cause != "none"]
    return _entry(
        cid,
        what,
        bound_mm,
        _r(worst),
        "mm",
        worst < bound_mm and not stopped,
        quote,
        f"the largest peak penetration over {len(seeds)} seeds (seed {seed}) < {bound_mm:g} mm, and no run stopped by the target "
        f"(peaks {min(peaks):.3f}–{max(peaks):.3f} mm, mean {np.mean(peaks):.3f}; {r.tangential_speed_mm_s():.1f} mm/s along the boundary on seed 1)",
        {f"seed {case.seed}": r},
        plot,
        kind="beats",
        tolerance=f"< {bound_mm:g} mm on every seed",
        source=BOUND_SOURCE,
        peaks_mm=[_r(x) for x in peaks],
        stopped_seeds=stopped,
        **extra,
    )


#: Fig. 7.14's defined points are only drawn: ours are a stated choice, the dozen points about
#: two condyles of knee_ctl/scenarios/plateau.toml (12–29 mm from the centre, the cutter's start),
#: fitted by the B-spline of 5.1 and tabled; zone II 4 mm (the contour's nearest lobe is 12 mm out,
#: so 7.12's 10 mm would leave zone I 2 mm wide). The hand turns along the boundary at 11 mm, from
#: where its random outward push carries the cutter into every lobe; gains of Fig. 6.3 (7.3.1).
PLATEAU_POINTS_MM = ((-28.0, -4.0), (-22.0, -14.0), (-10.0, -18.0), (0.0, -12.0), (10.0, -18.0), (22.0, -14.0), (28.0, -4.0), (24.0, 8.0), (12.0, 14.0), (0.0, 12.0), (-12.0, 14.0), (-24.0, 8.0))
FIG714 = replace(FIG712, shape=Contour(PLATEAU_POINTS_MM, 4.0), hand_turn_mm=11.0)


def fig7_14_15(plot=None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    return bound_check(
        "fig7.14-7.15",
        "tibial shape (a B-spline through defined points, tabled), independent joint control, hand peak 20 N: position error",
        FIG714,
        WITHIN_MM,
        "7.3.1, Figs. 7.14–7.15 (no figure in the text); 7.6: 'Position error can be effectively controlled within 0.5 mm when the external force is equal to 20N'",
        seeds,
        plot,
    )


def fig7_23(plot=None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    return easier(
        "fig7.23",
        "tibial shape of Fig. 7.14, modified damping (Fig. 6.15's gains, Fig. 7.20's filter) against implicit joint control: easier",
        ("implicit joint (7.15)", FIG714),
        ("damping (7.23)", replace(FIG714, strategy=DAMPING)),
        "7.4: 'by modified damping control the manipulator can be operated more easily … Results of Fig. 7.22 and Fig. 7.23 have drawn the same conclusion'",
        "speed along the boundary (angle about the centre × 11 mm) damping − implicit joint above 0 at the same hand (paired 95 % interval)",
        seeds,
        plot,
    )


def fig7_23_error(plot=None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    return error_at_matched_speed(
        "fig7.23-error",
        FIG714,
        replace(FIG714, strategy=DAMPING),
        seeds,
        plot,
        "7.4: '… and also have smaller position error … Results of Fig. 7.22 and Fig. 7.23 have drawn the same conclusion'",
        "tibial shape: modified damping's position error against implicit joint control's",
    )


#: Fig. 7.13's rectangle "with 40 mm length": a 40 mm square about the start, its sides' points
#: 5 mm apart (the B-spline of 5.1 rounds each corner within ~1 mm), zone II 10 mm and the gains
#: of Fig. 7.12 (7.3.1: "Control gains are given the same as for Fig. 7.12"); the hand turns
#: along the boundary at 20 mm, the sides' distance.
SQUARE_POINTS_MM = tuple(
    [(-20.0 + 5.0 * i, -20.0) for i in range(8)] + [(20.0, -20.0 + 5.0 * i) for i in range(8)] + [(20.0 - 5.0 * i, 20.0) for i in range(8)] + [(-20.0, 20.0 - 5.0 * i) for i in range(8)]
)
FIG713 = replace(FIG712, shape=Contour(SQUARE_POINTS_MM, 10.0), hand_turn_mm=20.0)
THESIS_RECT_MM = 0.5


def fig7_13(plot=None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    """Fig. 7.13 against Fig. 7.12 on the same seeds: the thesis ran both with the same gains and
    push (7.3.1), so the pair's difference cancels what the two share, and with it the model's
    known differences (the joints' friction, the drawn gain profile, the hand): what is left is
    the rectangle's corners. Thesis: 0.5 − 0.4 = 0.1 mm, each to its one figure, so 0 to 0.2 mm.
    The absolute figure is reported against its own print band."""
    rect, circ = _peaks(FIG713, seeds), _peaks(FIG712, seeds)
    diff = Effect(tuple(seeds), tuple(a.max_mm() - b.max_mm() for a, b in zip(rect, circ, strict=True)))
    dlo, dhi = diff.interval
    band = (round(THESIS_RECT_MM - THESIS_MM - 2 * PRINT_HALF_MM, 4) + 0.0, round(THESIS_RECT_MM - THESIS_MM + 2 * PRINT_HALF_MM, 4))
    mean, lo, hi = _mean_interval([r.max_mm() for r in rect])
    own = (round(THESIS_RECT_MM - PRINT_HALF_MM, 4), round(THESIS_RECT_MM + PRINT_HALF_MM, 4))
    ok = band[0] <= dlo and dhi <= band[1] and all(r.safe_cause == "none" for r in rect)
    return _entry(
        "fig7.13",
        "40 mm rectangle (a B-spline through its sides' points), independent joint control, hand peak 20 N: largest error in zone III, against Fig. 7.12's circle on the same seeds",
        _r(THESIS_RECT_MM - THESIS_MM),
        _r(diff.mean),
        "mm",
        ok,
        "7.3.1, Fig. 7.13: 'The maximum position error in zone III is about 0.5mm when the external force is 20N' (Fig. 7.12: 'about 0.4mm')",
        f"peak rectangle − circle {diff.text('mm', 3)} inside {band[0]:g}–{band[1]:g} mm, no seed stopped; the rectangle's own mean peak {mean:.3f} mm "
        f"(95 % [{lo:.3f}, {hi:.3f}]) is {'inside' if own[0] <= lo and hi <= own[1] else 'OUTSIDE'} its print's {own[0]:g}–{own[1]:g} mm",
        {"Fig. 7.13": rect[0]},
        plot,
        kind="matches",
        tolerance=f"{band[0]:g}–{band[1]:g} mm (the paired difference's 95 % interval inside)",
        source="the two printed figures to one figure each (± 0.05 mm): their difference 0.1 ± 0.1 mm; paired seeds, so the two figures' shared differences "
        "from the thesis's rig cancel; fixed from the print before the run",
        rel_error=_r(abs(mean - THESIS_RECT_MM) / THESIS_RECT_MM, 4),
        difference_change_mm=diff.record(),
        rectangle_peak_mm={"mean": _r(mean), "ci95": [_r(lo), _r(hi)], "print_band": list(own)},
    )


#: Fig. 7.11's "20mm horizontal motion constraint": a 20 mm line from the start along +x, its
#: walls 0.01 mm either side (the line itself the boundary, to the lattice's resolution), zone II
#: 0.008 mm; the gains of Fig. 7.12 (K_p 10000, K_d 80 units); the hand pushes about 20 N along X
#: and 4 N along Y ("the external force is about 20N and 4N along X and Y axes"): eq. 6.17's
#: push of 20.4 N from 400 mm behind and 80 mm below the start, without noise, so every seed is
#: the same run.
FIG711 = replace(FIG712, shape=Line(20.0, 0.02, 0.008), hand_centre_offset_mm=(-400.0, -80.0), hand_turn_mm=1000.0, hand_force_n=20.4, hand_noise_n=0.0)
THESIS_Y_MM = 0.08


def fig7_11(plot=None) -> dict:
    r = run(FIG711)
    y, x = np.abs(r.xy_mm[:, 1]), r.xy_mm[:, 0]
    along = float(y[x <= FIG711.shape.length_mm - 1.0].max()) if isinstance(FIG711.shape, Line) else float(y.max())
    peak = float(y.max())
    fx, fy = float(np.max(r.force_n[:, 0])), float(np.max(np.abs(r.force_n[:, 1])))
    return _entry(
        "fig7.11",
        "20 mm line along X (its walls 0.01 mm from it), independent joint control (10000/80 units), hand about 20 N along X and 4 N along Y: the Y error",
        THESIS_Y_MM,
        _r(peak),
        "mm",
        peak <= THESIS_Y_MM and r.safe_cause == "none",
        "7.3.1, Fig. 7.11: 'Position error in Y axis is less than 0.08mm when the external force is about 20N and 4N along X and Y axes, respectively'",
        f"the largest |Y| ≤ {THESIS_Y_MM:g} mm, not stopped ('{r.safe_cause}'): ours {peak:.3f} mm ({along:.3f} mm before the last 1 mm of the line), "
        f"at hand forces up to {fx:.1f} N along X and {fy:.1f} N along Y",
        {"Fig. 7.11": r},
        plot,
        kind="beats",
        tolerance=f"|Y| ≤ {THESIS_Y_MM:g} mm",
        source="the thesis's printed bound",
        y_error_before_the_end_mm=_r(along),
        hand_force_max_n={"x": _r(fx, 2), "y": _r(fy, 2)},
    )


#: Fig. 7.28's cone: its sizes are only drawn; ours, tip down on the start's axis, 25 mm in radius
#: 5 mm above the start and 0 at 15 mm below (the cutter's height sees an 18.75 mm circle, the
#: wall 51° from vertical, so its normal has a vertical part the Z axis must hold), zone II 5 mm.
FIG728 = replace(FIG712, shape=Cone(25.0, 0.0, (-15.0, 5.0), 5.0), hand_turn_mm=15.0)
#: Figs. 7.29–7.30's dome: knee_ctl/scenarios/dome.toml's (a column 20 mm in radius, a hemisphere
#: of 12 mm on its floor 4 mm below the start, its axis 16 mm to +x); the hand pushes +x from
#: 3 mm behind the start into the dome's flank, then along a 12 mm circle about its own centre.
FIG730 = replace(FIG712, shape=Dome((16.0, 0.0), 20.0, (-4.0, 16.0), 12.0, 2.0), hand_centre_offset_mm=(-3.0, 0.0), hand_turn_mm=12.0)


def fig7_28(plot=None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    return bound_check(
        "fig7.28",
        "cone (tip down, the wall 51° from vertical), independent joint control, hand peak 20 N: error past the cone's wall",
        FIG728,
        CUT_WITHIN_MM,
        "7.5.1, Fig. 7.28 (no figure in the text); 7.5: 'the total cutting error is less than 1 mm'",
        seeds,
        plot,
    )


def fig7_29_30(plot=None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    return bound_check(
        "fig7.29-7.30",
        "dome (a column less a hemisphere on its floor), independent joint control, hand peak 20 N into the dome's flank: error past the dome",
        FIG730,
        CUT_WITHIN_MM,
        "7.5.1, Figs. 7.29–7.30 (no figure in the text); 7.5.2: 'the overall cutting error of animal bones by the rig is less than 1 mm'",
        seeds,
        plot,
    )


#: The thesis's controller units (eq. 4.71's DAC unit, 0.135 N·m) per radian; its Cartesian gains
#: are in the same units per metre (chapter 6's CARTESIAN: 1e5 N/m ≈ 7.4e5 units).
UNIT = K_NM_PER_UNIT


def thesis_cartesian(kpc_tangent: float, kdc_tangent: float, safeguards: bool = False) -> dict:
    """7.3.2's Cartesian design on the 20 mm circle (thesis units): K_pc diag(1.2e5, kpc_tangent)
    in zone III, 1.2e5·I·d/D in zone II; K_dc 5000·I·d/D in zone II, diag(5000, kdc_tangent) in
    zone III. Without `safeguards`, 7.3.2's lessons as our strategy builds them in (the tangential
    K_dc at least half the normal, no joint with both gains tiny) are off: the printed gains."""
    g = cartesian_gains(1.2e5 * UNIT, (5000.0 * UNIT, kdc_tangent * UNIT), kpc_tangent * UNIT)
    if not safeguards:
        g.update(damping_ratio_min=0.0, kp_floor=[0.0, 0.0], kd_floor=[0.0, 0.0])
    return g


FIG716 = replace(FIG712, strategy=thesis_cartesian(1e2, 10.0))
FIG717 = replace(FIG712, strategy=thesis_cartesian(1.2e5, 10.0))
FIG718 = replace(FIG712, strategy=thesis_cartesian(1e2, 5000.0))
FIG719 = replace(FIG712, strategy=thesis_cartesian(1e2, 2500.0))


#: "Speeds of the thesis's order": within a factor of ten of the hand-guided speed 7.5.1 gives
#: ("when the speed of the manipulator was 6 mm/sec."; 7.5.2 cuts at 6 and 12 mm/s), along the
#: boundary, on every seed.
THESIS_SPEED_MM_S = 6.0
SPEED_ORDER = (THESIS_SPEED_MM_S / 10.0, THESIS_SPEED_MM_S * 10.0)
REGIME_SOURCE = (
    "the regime the thesis's figures show: the robot never in the safe state (the position monitor or another cause), no arm joint's effort at its limit, "
    f"and the speed along the boundary within a factor of ten of 7.5.1's 6 mm/s ({SPEED_ORDER[0]:g}–{SPEED_ORDER[1]:g} mm/s), on every seed"
)


def regime(cases: dict[str, Case], seeds: tuple[int, ...]) -> dict:
    """Whether each case's runs over `seeds` are in the regime the thesis describes
    (REGIME_SOURCE): the seeds stopped, the seeds saturated, the speeds' range."""
    out = {}
    for name, case in cases.items():
        rs = [run(replace(case, seed=k)) for k in seeds]
        speeds = [r.tangential_speed_mm_s() for r in rs]
        stopped = sum(r.safe_cause != "none" for r in rs)
        saturated = sum(r.saturated_share > 0.0 for r in rs)
        in_order = all(SPEED_ORDER[0] <= v <= SPEED_ORDER[1] for v in speeds)
        out[name] = {"stopped_seeds": stopped, "saturated_seeds": saturated, "speed_mm_s": [_r(min(speeds), 2), _r(max(speeds), 2)], "in_regime": stopped == 0 and saturated == 0 and in_order}
    return out


def regime_text(reg: dict) -> str:
    parts = []
    for name, g in reg.items():
        lo, hi = g["speed_mm_s"]
        state = "in the thesis's regime" if g["in_regime"] else "NOT in the thesis's regime"
        parts.append(f"{name}: {state} ({g['stopped_seeds']} seeds stopped, {g['saturated_seeds']} saturated, {lo:g}–{hi:g} mm/s)")
    return "; ".join(parts)


def fig7_16_19(plot=None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    """7.3.2's gains: a K_dc much smaller along the tangent than the normal (Fig. 7.16) drops the
    stiffness along the boundary ("slippery" movement, the error jumps); an isotropic K_pc does not
    cure it (7.17); a K_dc of equal (7.18) or near (7.19) components does. The error's jump is
    measured as the peak penetration, as every error check here (a trip of the position monitor
    is the escape's end)."""
    runs = {k: run(c) for k, c in (("7.16", FIG716), ("7.17", FIG717), ("7.18", FIG718), ("7.19", FIG719))}
    e18 = paired(FIG718, FIG716, Run.max_mm, seeds)
    e19 = paired(FIG719, FIG716, Run.max_mm, seeds)
    e17 = paired(FIG717, FIG718, Run.max_mm, seeds)
    speed17 = paired(FIG717, FIG718, Run.tangential_speed_mm_s, seeds)
    reg = regime({"7.16": FIG716, "7.17": FIG717, "7.18": FIG718, "7.19": FIG719}, seeds)
    directions = e18.below_zero() and e19.below_zero() and e17.above_zero()
    ok = directions and all(g["in_regime"] for g in reg.values())
    stops = {k: r.safe_cause for k, r in runs.items()}
    return _entry(
        "fig7.16-7.19",
        "Cartesian stiffness on the 20 mm circle: K_dc diag(5000, 10) drops the stiffness along the boundary (7.16), an isotropic K_pc does not cure it (7.17), "
        "K_dc diag(5000, 5000) or (5000, 2500) does (7.18, 7.19)",
        "7.18, 7.19 less; 7.17 more",
        f"peak 7.18 − 7.16 {e18.text('mm', 3)}; 7.19 − 7.16 {e19.text('mm', 3)}; 7.17 − 7.18 {e17.text('mm', 3)} (speed along the boundary {speed17.text('mm/s', 1)}); "
        f"seed 1 peaks {' / '.join(f'{r.max_mm():.3f}' for r in runs.values())} mm, stopped by {' / '.join(stops.values())}; "
        f"directions {'as the thesis' if directions else 'NOT as the thesis'}; {regime_text(reg)}",
        "mm",
        ok,
        "7.3.2: 'a resistance drop and thus a slippery movement occurs around position B' (7.16) … 'a drop in stiffness still happens at positions C and E' (7.17) … "
        "'the stiffness along the boundary remains almost the same' (7.18) … 'confirmed by further experiments' (7.19)",
        "peak penetration, paired 95 % intervals: 7.18 − 7.16 and 7.19 − 7.16 below 0, 7.17 − 7.18 above 0; and every run in the thesis's regime "
        f"(no safe state, no saturation, {SPEED_ORDER[0]:g}–{SPEED_ORDER[1]:g} mm/s along the boundary); the printed gains (thesis units × 0.135), our safeguards off",
        {f"Fig. {k}": r for k, r in runs.items()},
        plot,
        tolerance="95 % interval of each paired effect excludes 0 on the thesis's side; each run in the thesis's regime",
        source=DIRECTION_SOURCE + "; " + REGIME_SOURCE,
        regime=reg,
        peak_change_mm={"7.18-7.16": e18.record(), "7.19-7.16": e19.record(), "7.17-7.18": e17.record()},
        speed_change_7_17_vs_7_18_mm_s=speed17.record(),
        stopped_by=stops,
    )


def safeguards(plot=None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    """7.3.2's recommendations as our implicit-Cartesian strategy builds them in (the tangential
    K_dc at least half the normal; no joint with both K_p and K_d below a floor), on Fig. 7.16's
    printed gains: the error against the same gains without them."""
    guarded_case = replace(FIG716, strategy=thesis_cartesian(1e2, 10.0, safeguards=True))
    bare, guarded = run(FIG716), run(guarded_case)
    less: Effect = paired(guarded_case, FIG716, Run.max_mm, seeds)
    reg = regime({"7.16's gains": FIG716, "7.16's gains, safeguards on": guarded_case}, seeds)
    return _entry(
        "ch7.safeguards",
        "7.3.2's Cartesian gain safeguards (tangential K_dc ≥ ½ normal, no joint with both gains tiny) on Fig. 7.16's gains: smaller error",
        "smaller",
        f"peak with − without {less.text('mm', 3)}; seed 1 {guarded.max_mm():.3f} vs {bare.max_mm():.3f} mm (stopped by '{guarded.safe_cause}' / '{bare.safe_cause}'); {regime_text(reg)}",
        "mm",
        less.below_zero() and all(g["in_regime"] for g in reg.values()),
        "7.3.2: 'one solution is not to give very small values to both proportional and derivative gains for a joint motor at the same time' … "
        "'values of components of the Cartesian damping matrix K_dc should not have too big a difference'",
        "peak penetration with the safeguards − without, below 0 (paired 95 % interval), and both in the thesis's regime "
        f"(no safe state, no saturation, {SPEED_ORDER[0]:g}–{SPEED_ORDER[1]:g} mm/s along the boundary, every seed)",
        {"7.16's gains": bare, "7.16's gains, safeguards on": guarded},
        plot,
        tolerance="95 % interval of the paired effect excludes 0 on the thesis's side; each run in the thesis's regime",
        source=DIRECTION_SOURCE + "; " + REGIME_SOURCE,
        regime=reg,
        peak_change_mm=less.record(),
    )


#: 7.4's limit: "when K_f is given over 0.94 and the upper limit of the force signal f_2 equals
#: 1500, vibration occurs" ((mm/s)/gw, gw), the cutter "firmly held by hand".
THESIS_KF_LIMIT, THESIS_F2_GW = 0.94, 1500.0
#: A firm grip, assumed (the thesis gives none): eq. 5.49's hand from 2 to 20 kN/m, damped at
#: 20 and 50 N·s/m; the check asks that the thesis's limit lie between our limits at the two.
FIRM_GRIPS = (kf_limit.Grip(2000.0, 20.0), kf_limit.Grip(20000.0, 50.0))


def kf_limit_check(plot=None, quick: bool = False) -> dict:
    """With `quick` (a quick report) the bisection stops at a factor 1.9 instead of 1.18."""
    n = 3 if quick else 5
    soft, stiff = (kf_limit.limit(THESIS_F2_GW, g, n) for g in FIRM_GRIPS)
    ok = soft is not None and stiff is not None and stiff <= THESIS_KF_LIMIT <= soft
    at_1000 = kf_limit.limit(1000.0, FIRM_GRIPS[1], n)

    def shown(v: float | None) -> str:
        return "none up to 9.8" if v is None else f"{v:.3g}"

    return _entry(
        "ch7.kf-limit",
        "modified damping, the cutter held firmly (eq. 5.49's hand 1 mm off, 2–20 kN/m): the least K_f that vibrates, f_2 = 1500 gw",
        THESIS_KF_LIMIT,
        f"{shown(stiff)}–{shown(soft)}",
        "(mm/s)/gw",
        ok,
        "7.4: 'when K_f is given over 0.94 and the upper limit of the force signal f_2 equals 1500, vibration occurs' (the cutter firmly held by hand or pushed against steel)",
        f"the thesis's {THESIS_KF_LIMIT:g} between our limits at the stiffest and the softest firm grip ({shown(stiff)} at 20 kN/m, {shown(soft)} at 2 kN/m); "
        f"at f_2 = 1000 gw and 20 kN/m ours is {shown(at_1000)} (the thesis: 0.057); vibration = the sensed force swinging more than {kf_limit.VIBRATION_N:g} N peak to peak "
        "over the last 0.5 s, or a safe state",
        {},
        None,  # no path to draw: the cutter is held still
        kind="matches",
        tolerance="the thesis's limit within our limits over a firm grip of 2–20 kN/m",
        source="the grip's stiffness is not given: 2–20 kN/m (a hand holding firmly, assumed) brackets it; "
        "the limit bisected on a log scale to a factor 1.18 (1.9 in a quick report); fixed before the run",
        kf_limit_units={"grip_2kN_per_m": soft, "grip_20kN_per_m": stiff, "f2_1000_grip_20kN_per_m": at_1000},
    )


def checks() -> list[tuple[str, Callable[..., dict]]]:
    return [
        ("ch7.coupling", coupling),
        ("fig7.11", fig7_11),
        ("fig7.12", fig7_12),
        ("fig7.13", fig7_13),
        ("fig7.14-7.15", fig7_14_15),
        ("fig7.16-7.19", fig7_16_19),
        ("ch7.safeguards", safeguards),
        ("fig7.21", fig7_21),
        ("fig7.21-error", fig7_21_error),
        ("fig7.23", fig7_23),
        ("fig7.23-error", fig7_23_error),
        ("ch7.kf-limit", kf_limit_check),
        ("fig7.28", fig7_28),
        ("fig7.29-7.30", fig7_29_30),
    ]
