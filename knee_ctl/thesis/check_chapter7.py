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

from knee_ctl.config import scenario
from knee_ctl.control.dynamics import ArmDynamics
from knee_ctl.thesis.check_chapter6 import DAMPING, SEEDS_LARGE, _entry, _r, error_at_matched_speed, paired
from knee_ctl.thesis.two_link import Case, Run, run
from knee_ctl.thesis.verdict import judge

F20 = 20.0 / math.sqrt(2.0)
FIG712 = Case(radius_mm=20.0, zone2_mm=10.0, hand_force_n=F20, hand_noise_n=F20, duration_s=6.0)
THESIS_MM = 0.4
#: The thesis's "about 0.4 mm" to its printed precision (one significant figure: 0.35–0.45).
BAND_MM = (0.35, 0.45)


def fig7_12(plot=None) -> dict:
    r = run(FIG712)
    peak = r.max_mm()
    ok = BAND_MM[0] <= peak <= BAND_MM[1]
    return _entry(
        "fig7.12",
        "20 mm circle (zones 10/20 mm), independent joint control, hand peak 20 N: radius error",
        THESIS_MM,
        _r(peak),
        "mm",
        ok,
        "7.3.1, Fig. 7.12: 'The radius error is about 0.4mm when the external force is 20N'",
        f"peak radius error in {BAND_MM[0]}–{BAND_MM[1]} mm",
        {"Fig. 7.12": r},
        plot,
        kind="matches",
        tolerance=f"{BAND_MM[0]}–{BAND_MM[1]} mm",
        source="the printed 'about 0.4 mm' to its one significant figure (the thesis's surgeon and our eq. 6.17 hand at 20 N differ, so no tighter)",
        rel_error=_r(abs(peak - THESIS_MM) / THESIS_MM, 4),
        mean_hand_force_n=_r(r.mean_hand_force_n(), 2),
    )


def fig7_21(plot=None, seeds: tuple[int, ...] = SEEDS_LARGE) -> dict:
    damp_case = replace(FIG712, strategy=DAMPING)
    joint, damp = run(FIG712), run(damp_case)
    faster = paired(damp_case, FIG712, Run.tangential_speed_mm_s, seeds)
    ease = damp.tangential_speed_mm_s() / max(joint.tangential_speed_mm_s(), 1e-9)
    return _entry(
        "fig7.21",
        "20 mm circle, modified damping (gains of Fig. 6.15, the force filter of Fig. 7.20) against implicit joint control: easier",
        "easier",
        f"speed along the boundary {faster.text('mm/s', 2)}; seed 1 {ease:.1f}× ({damp.tangential_speed_mm_s():.2f} vs {joint.tangential_speed_mm_s():.2f} mm/s)",
        "",
        faster.above_zero(),
        "7.4, Fig. 7.21: 'by modified damping control the manipulator can be operated more easily'",
        "speed along the boundary damping − implicit joint above 0 at the same hand (paired 95 % interval)",
        {"implicit joint (7.12)": joint, "damping (7.21)": damp},
        plot,
        speed_change_mm_s=faster.record(),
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


def checks() -> list[tuple[str, Callable[..., dict]]]:
    return [("ch7.coupling", coupling), ("fig7.12", fig7_12), ("fig7.21", fig7_21), ("fig7.21-error", fig7_21_error)]
