"""``knee-ctl identify``: a joint's inertia J, viscous damping B and Coulomb friction τ_f
from step responses (4.2.1, eqs. 4.72–4.79), on the simulated one-link rig or a recorded log.

The experiment is the thesis's: a proportional loop (K_p, no K_d) steps θ_d from rest. While
the joint moves forward (up to the first peak) it obeys J θ̈ + B θ̇ + K_p θ = K_p θ_d − τ_f
(4.72), whose solution is eq. 4.78 (corrected phase). Two step sizes separate τ_f (it shifts
the final value by τ_f/K_p whatever the step) from J and B (they set ω_d and the decay); the
three are fitted by least squares to both rises at once.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from knee_ctl.thesis.closed_form import step_response_coulomb
from knee_ctl.thesis.one_dof import OneDofCase, run
from knee_ctl.wire.messages import COL, STATE


@dataclass(frozen=True)
class Identified:
    j_kg_m2: float
    b_nm_s_per_rad: float
    tau_f_nm: float
    rms_residual_rad: float


def rising_part(tel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The response from the step to its first peak (where 4.72 holds: θ̇ > 0): from the first
    driven tick (the step's instant, SERVO_ON), to the maximum (an under-damped step's first
    overshoot is its largest)."""
    driven = np.nonzero(tel[:, COL["flags"]].astype(np.int64) & STATE["SERVO_ON"])[0]
    if len(driven) == 0:
        raise ValueError("identify: the log has no driven tick (the servo never came on)")
    start = int(driven[0])
    t, th = tel[start:, COL["time_s"]], tel[start:, COL["q0"]]
    peak = int(np.argmax(th))
    return t[: peak + 1] - t[0], th[: peak + 1] - th[0]


def fit(steps: list[tuple[float, np.ndarray, np.ndarray]], kp: float, guess: tuple[float, float, float] = (0.01, 1.0, 0.1)) -> Identified:
    """Least squares of eq. 4.78 over the rising parts of `steps` = [(θ_d − θ_0, t, θ − θ_0)]."""
    from scipy.optimize import least_squares

    def residual(p: np.ndarray) -> np.ndarray:
        j, b, tau = np.exp(p[0]), np.exp(p[1]), p[2]
        out = []
        for step, t, th in steps:
            wd = math.sqrt(max(kp / j - (b / (2 * j)) ** 2, 1e-12))
            tt = np.minimum(t, math.pi / wd)
            try:
                model = np.array([step_response_coulomb(x, step, j, b, kp, tau) for x in tt])
            except ValueError:
                model = np.full_like(th, 1e3)
            out.append(model - th)
        return np.concatenate(out)

    p0 = np.array([math.log(guess[0]), math.log(guess[1]), guess[2]])
    sol = least_squares(residual, p0, x_scale="jac")
    j, b, tau = float(np.exp(sol.x[0])), float(np.exp(sol.x[1])), float(sol.x[2])
    return Identified(j, b, tau, float(np.sqrt(np.mean(sol.fun**2))))


class IdentifyError(ValueError):
    """The experiment cannot be run at this gain, or the log holds no step response."""


#: The largest step tried, rad (the thesis stepped by 0.01 rad; larger steps rise over more samples).
STEP_MAX_RAD = 0.12
#: The peak command K_p·step stays below this fraction of the DAC's full scale (the loop must
#: stay linear: a clipped command is not eq. 4.72's K_p(θ_d − θ)).
DAC_HEADROOM = 0.9
#: The small step is this fraction of the large one (two sizes separate τ_f from J and B).
STEP_RATIO = 1 / 3
#: The small step must span this many encoder counts, and break away with this margin over stiction.
STEP_MIN_COUNTS = 50
STICTION_MARGIN = 2.0


def step_sizes(kp: float, rig: dict) -> tuple[float, float]:
    """The two steps θ_d − θ_0 (rad) the DAC can hold at `kp` (its peak command K_p·step, at
    the step's instant, within DAC_HEADROOM of full scale) that the encoder resolves and that
    break away from stiction; IdentifyError when no such pair exists."""
    from knee_ctl.config.target_limits import dac_effort_max

    io, link = rig["io"], rig["link"]
    effort = dac_effort_max(io["effort_per_volt"], io["dac_full_scale_v"], io["dac_bits"])[0]
    hi = min(STEP_MAX_RAD, DAC_HEADROOM * effort / kp)
    lo = STEP_RATIO * hi
    counts = lo * io["encoder_counts_per_unit"][0]
    if counts < STEP_MIN_COUNTS:
        kp_max = DAC_HEADROOM * effort * STEP_RATIO * io["encoder_counts_per_unit"][0] / STEP_MIN_COUNTS
        raise IdentifyError(
            f"--kp {kp:g}: the largest step the DAC holds ({effort:.3g} N·m full scale) is {hi:.3g} rad, "
            f"so the small one spans {counts:.0f} encoder counts (need {STEP_MIN_COUNTS}); give K_p ≤ {kp_max:.0f} N·m/rad"
        )
    stiction = max(link.get("stiction_nm", 0.0), link["coulomb_nm"]) if link.get("friction", True) else 0.0
    if kp * lo < STICTION_MARGIN * stiction:
        kp_min = STICTION_MARGIN * stiction / (STEP_RATIO * STEP_MAX_RAD)
        raise IdentifyError(f"--kp {kp:g}: the small step's command {kp * lo:.3g} N·m does not break away from stiction ({stiction:g} N·m) with margin; give K_p ≥ {kp_min:.0f} N·m/rad")
    return lo, hi


#: The rise to the first peak (π/ω_d) is sampled at least this many times (Ts2 is shortened for high gains).
RISE_SAMPLES = 200


def identify_simulated(kp: float = 100.0, steps_rad: tuple[float, ...] | None = None, ts2_s: float | None = None, progress: Callable[[str], None] | None = None) -> tuple[Identified, dict]:
    """Runs the step experiments on the simulated one-link rig (its own friction, its own
    quantised encoder and DAC, no load) and fits them; returns the estimate and the rig's truth.
    The steps (default: `step_sizes`) keep the command inside the DAC's range at any gain."""
    import json

    from knee_ctl import _native
    from knee_ctl.thesis.one_dof import rig_toml

    say = progress or (lambda _: None)
    rig = json.loads(_native.parse_one_dof_rig(rig_toml(OneDofCase(kp=kp, kd=0.0, friction=True, ideal_io=False))))
    steps = steps_rad if steps_rad is not None else step_sizes(kp, rig)
    if ts2_s is None:  # π/ω_n of the undamped loop, in RISE_SAMPLES ticks, from the target's shortest Ts2 to 200 µs
        from knee_ctl.config.target_limits import TS2_S_MIN

        ts2_s = min(200e-6, max(TS2_S_MIN, math.pi * math.sqrt(rig["link"]["inertia_kg_m2"] / kp) / RISE_SAMPLES))
    data = []
    for k, step in enumerate(steps):
        say(f"step {k + 1} of {len(steps)}: θ_d = {step:.4g} rad at K_p = {kp:g} N·m/rad (peak command {kp * step:.3g} N·m), Ts2 = {ts2_s * 1e6:.0f} µs")
        case = OneDofCase(kp=kp, kd=0.0, ts2_s=ts2_s, dt_s=10 * ts2_s, theta_d_rad=step, friction=True, ideal_io=False, duration_s=0.4)
        tel = run(case)
        rt, rth = rising_part(tel)
        data.append((step - tel[0, COL["q0"]], rt, rth))
    truth = {"j_kg_m2": rig["link"]["inertia_kg_m2"], "b_nm_s_per_rad": rig["link"]["viscous_nm_s_per_rad"], "tau_f_nm": rig["link"]["coulomb_nm"]}
    say(f"fitting eq. 4.78 to {sum(len(t) for _, t, _ in data)} samples of {len(data)} rises")
    return checked(fit(data, kp), data), truth


def checked(est: Identified, steps: list[tuple[float, np.ndarray, np.ndarray]]) -> Identified:
    """The fit, refused when it cannot describe the data (eq. 4.72 with J, B, τ_f ≥ 0)."""
    size = min(abs(s) for s, _, _ in steps)
    if est.tau_f_nm < 0:
        raise IdentifyError(f"the fit gives a negative Coulomb friction ({est.tau_f_nm:.3g} N·m): the rises do not follow eq. 4.72 (a clipped command, or a load?)")
    if est.rms_residual_rad > 0.05 * size:
        raise IdentifyError(f"the fit misses the rises by {est.rms_residual_rad:.3g} rad rms ({100 * est.rms_residual_rad / size:.0f} % of the step): they do not follow eq. 4.72")
    return est


def identify_log(path, kp: float, step_rad: float | None = None, progress: Callable[[str], None] | None = None) -> Identified:
    """From a recorded run's telemetry (a run folder or telemetry.npz): joint 0's response to
    the step in θ_d it holds (or `step_rad`). IdentifyError, naming why, when it holds none:
    no driven tick, θ_d not one step from rest, a joint that does not follow it, too short a
    rise to fit."""
    from pathlib import Path

    from knee_ctl.config import input_bounds as inputs
    from knee_ctl.run_folder.read import check_npz
    from knee_ctl.run_folder.write import load_telemetry

    p = Path(path)
    folder = p if p.is_dir() else p.parent
    if (folder / "telemetry.npz").is_file():
        check_npz(folder / "telemetry.npz")  # its arrays' declared sizes, before any is read
    elif (folder / "telemetry.partial").is_file() and (folder / "telemetry.partial").stat().st_size > inputs.RUN_TABLE_MAX_BYTES:
        raise IdentifyError(f"{folder / 'telemetry.partial'}: larger than the {inputs.RUN_TABLE_MAX_BYTES // inputs.MIB} MiB a run's table may be")
    try:
        _, tel = load_telemetry(folder)
    except Exception as e:  # noqa: BLE001 (a damaged file raises any of a dozen types: zlib, zipfile, json, ...)
        raise IdentifyError(f"{folder}: its telemetry cannot be read ({inputs.one_line(str(e))})") from None
    if tel.ndim != 2 or len(tel) < 3:
        raise IdentifyError(f"the log holds {len(tel)} ticks; a step response needs a run of at least a few hundred")
    driven = np.nonzero(tel[:, COL["flags"]].astype(np.int64) & STATE["SERVO_ON"])[0]
    if len(driven) == 0:
        raise IdentifyError("the log has no driven tick (the servo never came on)")
    start = int(driven[0])
    qd, q, t = tel[start:, COL["q_d0"]], tel[start:, COL["q0"]], tel[start:, COL["time_s"]]
    step = step_rad if step_rad is not None else float(qd[-1] - q[0])
    if not np.isfinite(step) or abs(step) < 1e-4:
        raise IdentifyError(f"θ_d does not step: it ends {step:.3g} rad from where the joint started (a step response needs a step of 1e-4 rad or more)")
    if np.ptp(qd) > 0.01 * abs(step):
        moved = int(np.argmax(np.abs(qd - qd[0]) > 0.01 * abs(step)))
        raise IdentifyError(f"θ_d is not one step: it moves by {np.ptp(qd):.3g} rad after the start (first at t = {t[moved]:.3f} s); identify needs a constant θ_d from the first driven tick")
    speed = np.diff(q[:2]) / np.diff(t[:2]) if len(t) > 1 else np.zeros(1)
    if abs(float(speed[0])) * 0.01 > 0.01 * abs(step):
        raise IdentifyError(f"the joint is moving at the step ({float(speed[0]):.3g} rad/s): a step response starts from rest")
    sign = 1.0 if step > 0 else -1.0
    flipped = tel.copy()
    flipped[:, COL["q0"]] *= sign
    rt, rth = rising_part(flipped)
    if len(rt) < 10:
        raise IdentifyError(f"the rise to the first peak has {len(rt)} samples; the fit needs 10 or more (a longer run, a shorter Ts2 or a lower K_p)")
    if rth[-1] < 0.5 * abs(step):
        raise IdentifyError(f"the joint does not follow the step: it rises {rth[-1]:.3g} rad of {abs(step):.3g} rad")
    data = [(abs(step), rt, rth)]
    if progress is not None:
        progress(f"fitting eq. 4.78 to the rise of {len(rt)} samples after the step of {step:.4g} rad at t = {t[0]:.3f} s")
    return checked(fit(data, kp), data)
