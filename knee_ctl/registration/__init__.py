"""Registration: where the bone is, from points touched on it, before the plan is cut
(docs/registration.md).

The plan lives in the bone's own frame; the bone's true pose in the base frame differs from
the nominal one, and only the simulator knows it. Touched landmarks, paired with the plan's,
give a first fit (Kabsch); surface points refine it (ICP against the bone model's surface); a
checkpoint touched after the fit checks it."""

from knee_ctl.registration.fit import Fit, FitLimits, RegistrationError, checkpoint_error, fit_landmarks, register, target_error
from knee_ctl.registration.surface import Surface
from knee_ctl.registration.transform import Rigid, displaced, draw_displacement

__all__ = [
    "Fit",
    "FitLimits",
    "RegistrationError",
    "Rigid",
    "Surface",
    "checkpoint_error",
    "displaced",
    "draw_displacement",
    "fit_landmarks",
    "register",
    "target_error",
]
