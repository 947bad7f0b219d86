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


def identify_simulated(kp: float = 100.0, steps_rad: tuple[float, ...] = (0.04, 0.12), ts2_s: float = 200e-6) -> tuple[Identified, dict]:
    """Runs the step experiments on the simulated one-link rig (its own friction, its own
    quantised encoder and DAC, no load) and fits them; returns the estimate and the rig's truth."""
    import json

    from knee_ctl import _native
    from knee_ctl.thesis.one_dof import rig_toml

    data = []
    for step in steps_rad:
        case = OneDofCase(kp=kp, kd=0.0, ts2_s=ts2_s, dt_s=10 * ts2_s, theta_d_rad=step, friction=True, ideal_io=False, duration_s=0.4)
        tel = run(case)
        rt, rth = rising_part(tel)
        data.append((step - tel[0, COL["q0"]], rt, rth))
    rig = json.loads(_native.parse_one_dof_rig(rig_toml(OneDofCase(kp=kp, kd=0.0, friction=True, ideal_io=False))))
    truth = {"j_kg_m2": rig["link"]["inertia_kg_m2"], "b_nm_s_per_rad": rig["link"]["viscous_nm_s_per_rad"], "tau_f_nm": rig["link"]["coulomb_nm"]}
    return fit(data, kp), truth


def identify_log(path, kp: float, step_rad: float | None = None) -> Identified:
    """From a recorded run's telemetry (a run folder or telemetry.npz): joint 0's response to
    the step in θ_d it holds (or `step_rad`)."""
    from pathlib import Path

    from knee_ctl.run_folder.write import load_telemetry

    p = Path(path)
    _, tel = load_telemetry(p if p.is_dir() else p.parent)
    step = step_rad if step_rad is not None else float(tel[-1, COL["q_d0"]] - tel[0, COL["q0"]])
    rt, rth = rising_part(tel)
    return fit([(step, rt, rth)], kp)
