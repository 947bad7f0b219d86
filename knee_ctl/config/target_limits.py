"""The target's limits: the one place in Python that names them.

The Rust target checks its own configuration (`rust/dsp/src/tick/config.rs`) and every command
(`rust/dsp/src/tick/validate.rs`, CommandBounds); the scenario schema takes its bounds from
here so that the host refuses, with the field's name, what the target would refuse. The fixed
limits come from the extension (`_native.LIMITS`, from `rust/dsp/src/tick/limits.rs`), so
both languages read one table; the command bounds below are the host's policy, sent to the
target in its configuration (CommandBounds), which it then enforces on every command.
"""

from __future__ import annotations

from typing import Final

from knee_ctl import _native

#: Ts2, the inner period the target accepts.
TS2_S_MIN: Final = float(_native.LIMITS["ts2_s_min"])
TS2_S_MAX: Final = float(_native.LIMITS["ts2_s_max"])
#: θ̇'s count-difference window: at most this long, and at most 63 ticks of history (the
#: target's ring of 64 counts, rust/dsp/src/tick/emulation.rs).
VELOCITY_WINDOW_S_MAX: Final = float(_native.LIMITS["velocity_window_s_max"])
VELOCITY_WINDOW_TICKS_MAX: Final = int(_native.LIMITS["velocity_window_ticks_max"])
#: The command watchdog a command may ask for (CommandBounds.watchdog_min_s / watchdog_max_s;
#: the target requires min > LIMITS["watchdog_s_above"]).
WATCHDOG_S_MIN: Final = 2e-3
WATCHDOG_S_MAX: Final = 1.0
#: Per-joint gain bounds of CommandBounds: N·m/rad, N·m·s/rad, N·m/(rad·s) (N/m… for Z).
KP_MAX: Final = (5000.0, 5000.0, 2e5)
KD_MAX: Final = (60.0, 60.0, 5000.0)
KI_MAX: Final = (1e5, 1e5, 1e6)
#: The wall at the inner rate: the stiffest and most damped the target takes (N/m, N·s/m).
WALL_STIFFNESS_N_PER_M_MAX: Final = float(_native.LIMITS["wall_stiffness_n_per_m_max"])
WALL_DAMPING_N_S_PER_M_MAX: Final = float(_native.LIMITS["wall_damping_n_s_per_m_max"])
#: The largest share of the hand's measured outward push the wall takes up at its surface.
WALL_HAND_FORCE_SHARE_MAX: Final = float(_native.LIMITS["wall_hand_force_share_max"])
#: The sharpest bend of the wall's local model, 1/m (a radius of at least 1 mm).
WALL_CURVATURE_PER_M_MAX: Final = float(_native.LIMITS["wall_curvature_per_m_max"])
#: Friction compensation: the largest share of the identified friction the target cancels.
FRICTION_SHARE_MAX: Final = float(_native.LIMITS["friction_share_max"])


def dac_effort_max(effort_per_volt: tuple[float, float, float] | list[float], dac_full_scale_v: float, dac_bits: int) -> tuple[float, float, float]:
    """The largest effort the DAC can command per joint: full scale times the largest code's
    fraction (2^(n−1) − 1)/2^(n−1) of a two's-complement n-bit converter."""
    top = 2 ** (dac_bits - 1)
    e = [float(effort_per_volt[j]) * dac_full_scale_v * (top - 1) / top for j in range(3)]
    return (e[0], e[1], e[2])
