"""The host's interpreter built from a resolved scenario: its arm, constraint, strategy and
configuration, as every driver (the real-time host, the lockstep, the live view) builds it."""

from __future__ import annotations

import numpy as np

from knee_ctl.config.resolved import Resolved
from knee_ctl.config.scenario import build_arm, build_constraint
from knee_ctl.constraint import Constraint
from knee_ctl.control.interpreter import Interpreter, InterpreterConfig


def build_interpreter(resolved: Resolved, constraint: Constraint | None = None) -> Interpreter:
    from knee_ctl import strategies

    strategy = strategies.build(resolved.strategy)
    i = resolved.interpreter
    config = InterpreterConfig(
        delta_r_m=resolved.constraint["delta_r_m"],
        watchdog_s=i.watchdog_s,
        effort_limit=np.array(i.effort_limit),
        cutter=i.cutter,
        wall=i.wall,
        friction=resolved.target.friction is not None,  # the target has a model to use
    )
    return Interpreter(build_arm(resolved), constraint or build_constraint(resolved), strategy, config)
