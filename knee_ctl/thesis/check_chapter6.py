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
from dataclasses import dataclass, replace

import numpy as np

from knee_ctl import _native
from knee_ctl.control.dynamics import ArmDynamics
from knee_ctl.thesis.two_link import DAMPING_GAINS, JOINT_GAINS, Case, Run, cartesian_gains, resolve, run

#: 6.2's independent joint control (Fig. 6.4): no cutting force, Ts1 5 ms, Ts2 1 ms.
FIG64 = Case()
#: Fig. 6.6 onwards: the cutting force of eq. 6.18, B = 10 N·s/m.
FIG66 = replace(FIG64, cutting_b=10.0)
#: 6.2's thesis's numbers for Fig. 6.4: about 0.6 mm at A, 0.5 mm at B and C.
THESIS_A_MM, THESIS_BC_MM = 0.6, 0.5
#: Our band for the peak penetration of Fig. 6.4: the thesis's 0.5–0.6 mm within a factor of
#: two either way (its gain profile, Fig. 6.3, is only drawn; ours is a stated choice).
BAND_FIG64_MM = (0.25, 1.2)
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

#: Seeds for the comparisons whose effect is small next to the eq. 6.17 hand's random push
#: (Figs. 6.5, 6.6, 6.17): such a claim is judged on the paired difference over these seeds
#: (same seed, same hand), not on one run.
SEEDS = (1, 2, 3, 4)


@dataclass(frozen=True)
class Paired:
    """measure(claim) − measure(baseline), seed by seed."""

    diffs: tuple[float, ...]

    @property
    def mean(self) -> float:
        return float(np.mean(self.diffs))

    @property
    def se(self) -> float:
        return float(np.std(self.diffs, ddof=1) / np.sqrt(len(self.diffs)))

    def below_zero(self) -> bool:
        """Smaller in the claim: the mean difference is negative by more than two standard errors."""
        return self.mean < -2.0 * self.se

    def above_zero(self) -> bool:
        return self.mean > 2.0 * self.se

    def text(self, unit: str, n: int = 4) -> str:
        each = ", ".join(f"{d:+.{n}f}" for d in self.diffs)
        return f"{self.mean:+.{n}f} ± {self.se:.{n}f} {unit} (seeds {', '.join(map(str, SEEDS))}: {each})"


def paired(claim: Case, baseline: Case, measure: Callable[[Run], float]) -> Paired:
    return Paired(tuple(measure(run(replace(claim, seed=k))) - measure(run(replace(baseline, seed=k))) for k in SEEDS))


def _contact_s(r: Run) -> float:
    return float(r.t[r.contact_index]) if r.contact_index is not None else float("inf")


def _entry(cid: str, what: str, thesis, ours, unit: str, ok: bool, quote: str, band: str, runs: dict[str, Run], plot: Plot | None, **extra) -> dict:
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
    return e


def _r(x: float, n: int = 3) -> float:
    return round(float(x), n)


def fig6_4(plot: Plot | None = None) -> dict:
    r = run(FIG64)
    a, bc = r.overshoot_a_mm(), r.along_max_mm()
    peak = max(a, bc)
    ok = BAND_FIG64_MM[0] <= peak <= BAND_FIG64_MM[1] and a >= bc
    return _entry(
        "fig6.4",
        "independent joint control, Ts1 5 ms, Ts2 1 ms: penetration at A (first contact) and along the boundary (B, C)",
        THESIS_A_MM,
        _r(a),
        "mm",
        ok,
        "Fig. 6.4: 'At position A, the overshoot … is about 0.6mm … At positions B and C, the position error … is about 0.5mm'",
        f"peak in {BAND_FIG64_MM[0]}–{BAND_FIG64_MM[1]} mm and A ≥ B,C (ours: A {a:.3f}, B/C {bc:.3f} mm)",
        {"Fig. 6.4": r},
        plot,
        thesis_bc_mm=THESIS_BC_MM,
        ours_bc_mm=_r(bc),
    )


def fig6_5(plot: Plot | None = None) -> dict:
    light, heavy = run(FIG64), run(replace(FIG64, m2_kg=1.0))
    later = paired(replace(FIG64, m2_kg=1.0), FIG64, _contact_s)
    smaller = paired(replace(FIG64, m2_kg=1.0), FIG64, Run.overshoot_a_mm)
    ok = later.above_zero() and smaller.below_zero()
    return _entry(
        "fig6.5",
        "M2 = 1 kg (inertia about ×2): rise to the boundary slower, overshoot at A slightly smaller",
        "slower, smaller A",
        f"contact later by {later.text('s', 4)}; A changed by {smaller.text('mm')}",
        "",
        ok,
        "Fig. 6.5: 'the rising time … is a little slower … However, the overshoot is slightly decreased'",
        f"over seeds {SEEDS}, paired: first contact later and A smaller, each by more than two standard errors",
        {"M2 0.51 kg": light, "M2 1 kg": heavy},
        plot,
        contact_later_s={"mean": _r(later.mean, 5), "se": _r(later.se, 5)},
        a_change_mm={"mean": _r(smaller.mean, 5), "se": _r(smaller.se, 5)},
    )


def fig6_6(plot: Plot | None = None) -> dict:
    dry, cut = run(FIG64), run(FIG66)
    smaller = paired(FIG66, FIG64, Run.overshoot_a_mm)
    ok = smaller.below_zero()
    return _entry(
        "fig6.6",
        "cutting force B·RAND·Ẋ, B = 10 N·s/m (eq. 6.18): smaller overshoot at A",
        "A smaller",
        f"A changed by {smaller.text('mm')}",
        "mm",
        ok,
        "Fig. 6.6: 'the position error at point A is reduced … the cutting force provides additional resistance'",
        f"over seeds {SEEDS}, paired: A with cutting smaller than without by more than two standard errors",
        {"no cutting (6.4)": dry, "B = 10 (6.6)": cut},
        plot,
        a_change_mm={"mean": _r(smaller.mean, 5), "se": _r(smaller.se, 5)},
    )


def fig6_7_8(plot: Plot | None = None) -> dict:
    runs = {f"Ts1 {t:g} ms": run(replace(FIG66, ts1_ms=t)) for t in (5.0, 10.0, 20.0)}
    rs = list(runs.values())
    rough = [r.roughness() for r in rs]
    a = [r.overshoot_a_mm() for r in rs]
    speed = [r.tangential_speed_mm_s() for r in rs]
    ok = rough[0] < rough[1] < rough[2] and a[0] < a[1] < a[2] and speed[0] > speed[1] > speed[2]
    return _entry(
        "fig6.7-6.8",
        "Ts1 = 5, 10, 20 ms: jerkier along the boundary, larger error at A, slower",
        "jerkier, larger A, slower",
        f"roughness {rough[0]:.2f}/{rough[1]:.2f}/{rough[2]:.2f}, A {a[0]:.3f}/{a[1]:.3f}/{a[2]:.3f} mm, speed {speed[0]:.2f}/{speed[1]:.2f}/{speed[2]:.2f} mm/s",
        "",
        ok,
        "Figs. 6.7, 6.8: 'the movement … becomes less smooth along the boundary … the position error becomes higher at position A … The velocity … is also slower'",
        "all three monotone in Ts1 (roughness: RMS of the speed along the boundary about its 0.1 s mean, over the mean)",
        runs,
        plot,
    )


def is_unstable(r) -> bool:
    """Fig. 6.11's detector: the penetration grows past the zone II width, or the target's
    position monitor stops the robot."""
    return r.max_mm() > FIG64.zone2_mm or r.safe_cause == "position"


def fig6_11(plot: Plot | None = None) -> dict:
    """Instability, two ways. (1) Lockstep at Ts1 = 5 ms with Ts2 = Ts1 = 5 ms (the thesis's
    extreme case: one inner tick per host period, the command landing one tick after the state
    it used; `rates.allow_equal_rates`, lockstep only) against Ts2 = 1 ms: unstable = the
    penetration grows past the zone II width / the position monitor stops the robot. (2) The
    sampled loop's spectral radius (rust/stability: joint 1's inertia at θ2 = 90°, zone III
    gains, one sample of computation delay) at Ts2 = 5 ms and at 1 ms: > 1 is unstable."""
    case = replace(FIG66, duration_s=2.0)
    fast, slow = run(case), run(replace(case, ts2_us=5000.0))
    fast_cause, slow_cause = fast.safe_cause, slow.safe_cause
    model = ArmDynamics.from_rig(resolve(FIG64).rig)
    m11 = float(model.mass_matrix([0.0, np.pi / 2, 0.0])[0, 0])
    kp, kd = JOINT_GAINS["kp_boundary"][0] * 0.135, JOINT_GAINS["kd_boundary"][0] * 0.135
    rho = _native.stability_map(m11, 0.0, np.array([1e-3, 5e-3]), np.array([kp]), np.array([kd]), 1, None)[:, 0, 0]
    unstable = is_unstable(slow)
    stable = fast.max_mm() < 1.0 and not is_unstable(fast)
    ok = unstable and stable and rho[1] > 1.0 > rho[0]
    return _entry(
        "fig6.11",
        "Ts2 = Ts1 = 5 ms unstable, Ts2 = 1 ms stable",
        "unstable",
        f"{'unstable' if unstable else 'stable'}: peak {slow.max_mm():.2f} mm, stopped by '{slow_cause}'; ρ(5 ms) = {rho[1]:.3f}, ρ(1 ms) = {rho[0]:.3f}",
        "",
        ok,
        "Fig. 6.11: 'in the extreme case when T_s2 = 0.005, which is equal to T_s1, the system becomes unstable'",
        "lockstep Ts2 5 ms: peak > zone II width (5 mm) or the position monitor trips, Ts2 1 ms: peak < 1 mm; and ρ(5 ms) > 1 > ρ(1 ms)",
        {"Ts2 1 ms (Ts1 5 ms)": fast, "Ts2 = Ts1 = 5 ms": slow},
        plot,
        spectral_radius={"ts2_1ms": _r(rho[0], 4), "ts2_5ms": _r(rho[1], 4)},
        stopped_by={"ts2_1ms": fast_cause, "ts2_5ms": slow_cause},
    )


def fig6_12_14(plot: Plot | None = None) -> dict:
    joint = run(FIG66)
    cart = run(replace(FIG66, strategy=CARTESIAN))
    dec = run(replace(FIG66, strategy={**CARTESIAN, "decoupling": True, "cutting_compensation_n_s_per_m": 5.0}))
    ok = cart.max_mm() < joint.max_mm() and dec.tangential_speed_mm_s() > cart.tangential_speed_mm_s()
    return _entry(
        "fig6.12-6.14",
        "Cartesian stiffness and damping (5.31) against independent joints: less error; with decoupling (5.32) faster",
        "less error; faster",
        f"peak {cart.max_mm():.3f} vs {joint.max_mm():.3f} mm; speed {dec.tangential_speed_mm_s():.2f} (decoupled) vs {cart.tangential_speed_mm_s():.2f} mm/s",
        "",
        ok,
        "Figs. 6.12–6.14: 'position error in Fig. 6.12 is less than that in Fig. 6.4' … 'with feedforward decoupling … The movement … is faster'",
        "peak penetration Cartesian < joint, and speed along the boundary decoupled > not",
        {"joint (6.6)": joint, "Cartesian (6.13)": cart, "Cartesian + decoupling (6.14)": dec},
        plot,
    )


def fig6_15(plot: Plot | None = None) -> dict:
    joint = run(FIG66)
    damp = run(replace(FIG66, strategy=DAMPING))
    held = run(replace(FIG66, strategy={**DAMPING, "normal_feedforward": True}))
    # Easier to operate: faster along the boundary for the same hand force.
    ease = damp.tangential_speed_mm_s() / max(joint.tangential_speed_mm_s(), 1e-9)
    ok = ease > 2.0
    return _entry(
        "fig6.15",
        "modified damping (K_f 0.02/0.01, K_p to 20000, K_d 10 in zone I): easier to move than implicit joint control",
        "easier",
        f"{ease:.1f}× faster along the boundary ({damp.tangential_speed_mm_s():.2f} vs {joint.tangential_speed_mm_s():.2f} mm/s) "
        f"at hand force {damp.mean_hand_force_n():.1f} vs {joint.mean_hand_force_n():.1f} N",
        "",
        ok,
        "Fig. 6.15: 'the manipulator is easier to operate and the position error is also smaller'",
        "speed along the boundary over the implicit joint control's > 2 at the same hand (the error is fig6.15-error)",
        {"implicit joint (6.6)": joint, "damping, no θ̇_d2 (6.15)": damp, "damping with θ̇_d2": held},
        plot,
        with_normal_feedforward=held.summary(),
    )


def fig6_15_error(plot: Plot | None = None) -> dict:
    """The second half of Fig. 6.15's claim, kept apart because ours does not reproduce it."""
    joint = run(FIG66)
    damp = run(replace(FIG66, strategy=DAMPING))
    held = run(replace(FIG66, strategy={**DAMPING, "normal_feedforward": True}))
    ok = damp.max_mm() < joint.max_mm()
    return _entry(
        "fig6.15-error",
        "modified damping: smaller position error than implicit joint control",
        "smaller",
        f"peak {damp.max_mm():.3f} mm vs {joint.max_mm():.3f} mm (with θ̇_d2: {held.max_mm():.3f} mm, but it stalls at {held.tangential_speed_mm_s():.2f} mm/s)",
        "mm",
        ok,
        "Fig. 6.15: 'the position error is also smaller by performing the modified damping control algorithm'",
        "peak penetration damping (no θ̇_d2) < implicit joint. Ours: larger, because the cutter slides ~7× faster along the boundary and the error grows with speed; "
        "with θ̇_d2 (5.41) the error is smaller, but eq. 6.17's hand then pushes straight out at the boundary and the cutter stalls",
        {"implicit joint (6.6)": joint, "damping, no θ̇_d2": damp, "damping with θ̇_d2": held},
        plot,
    )


def fig6_16(plot: Plot | None = None) -> dict:
    plain_case = replace(FIG66, strategy=DAMPING)
    integ_case = replace(FIG66, strategy={**DAMPING, **INTEGRAL})
    plain, integ = run(plain_case), run(integ_case)
    mean = paired(integ_case, plain_case, Run.mean_zone3_mm)
    peak = paired(integ_case, plain_case, Run.max_mm)
    ok = mean.below_zero()
    return _entry(
        "fig6.16",
        "modified damping with integral action (zone III beyond 0.05 mm, clamped 0.5 N·m): smaller position error",
        "smaller",
        f"mean penetration changed by {mean.text('mm')}; peak by {peak.text('mm', 3)}",
        "mm",
        ok,
        "Fig. 6.16: 'It can be seen that position error is reduced by the integral gain'",
        f"over seeds {SEEDS}, paired: the mean penetration while sliding along the boundary smaller with the integral than without by more than two standard errors",
        {"damping (6.15)": plain, "damping + integral (6.16)": integ},
        plot,
        mean_change_mm={"mean": _r(mean.mean, 5), "se": _r(mean.se, 5)},
    )


def fig6_17(plot: Plot | None = None) -> dict:
    heavy = replace(FIG66, m2_kg=2.0)
    plain = replace(heavy, strategy=DAMPING)
    # f* of 5.32 is 6.15's F = τ_fric + τ_c: friction and the cutting force's mean (B/2 of 6.18).
    decoupled = replace(heavy, strategy={**DAMPING, "name": "damping-decoupled", "cutting_compensation_n_s_per_m": 5.0})
    damp, dec = run(plain), run(decoupled)
    no_cut = run(replace(heavy, strategy={**DAMPING, "name": "damping-decoupled"}))
    # How much the result depends on the low-pass before θ̈_d (knee_ctl/strategies/decoupling.py).
    filt = {ms: run(replace(decoupled, strategy={**decoupled.strategy, "decoupling_filter_ms": ms})).max_mm() for ms in (0.0, 10.0, 40.0)}
    error = paired(decoupled, plain, Run.max_mm)
    rough = paired(decoupled, plain, Run.roughness)
    ok = error.below_zero()
    return _entry(
        "fig6.17",
        "M2 = 2 kg: modified damping with nonlinear decoupling (5.32) against without: smaller error (and smoother)",
        "smaller, smoother",
        f"peak error changed by {error.text('mm', 3)}; roughness by {rough.text('', 3)}",
        "mm",
        ok,
        "Fig. 6.17: 'the movement of the manipulator is more smooth and the position error is also smaller by using the decoupling method'",
        f"over seeds {SEEDS}, paired: peak penetration decoupled (full f*: friction and mean cutting force; θ̇_d low-passed over "
        "20 ms before θ̈_d) smaller than without by more than two standard errors; smoothness reported, not required. Seed 1: "
        f"{dec.max_mm():.3f} vs {damp.max_mm():.3f} mm; without the cutting term in f* {no_cut.max_mm():.3f} mm; with the low-pass "
        f"at 0 / 10 / 40 ms {filt[0.0]:.3f} / {filt[10.0]:.3f} / {filt[40.0]:.3f} mm",
        {"damping, M2 2 kg": damp, "damping-decoupled, M2 2 kg": dec, "decoupled without τ_c*": no_cut},
        plot,
        smoother=rough.below_zero(),
        peak_change_mm={"mean": _r(error.mean), "se": _r(error.se)},
        roughness_change={"mean": _r(rough.mean), "se": _r(rough.se)},
        peak_without_cutting_term_mm=_r(no_cut.max_mm()),
        peak_by_filter_ms={f"{ms:g}": _r(v) for ms, v in filt.items()},
    )


def checks() -> list[tuple[str, Callable[..., dict]]]:
    return [
        ("fig6.4", fig6_4),
        ("fig6.5", fig6_5),
        ("fig6.6", fig6_6),
        ("fig6.7-6.8", fig6_7_8),
        ("fig6.11", fig6_11),
        ("fig6.12-6.14", fig6_12_14),
        ("fig6.15", fig6_15),
        ("fig6.15-error", fig6_15_error),
        ("fig6.16", fig6_16),
        ("fig6.17", fig6_17),
    ]
