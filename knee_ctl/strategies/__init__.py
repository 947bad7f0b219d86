"""Force-control strategies, selectable by name in the scenario file."""

from collections.abc import Callable
from typing import Any

from knee_ctl.config.resolved import AnyStrategy
from knee_ctl.strategies.base import LawParameters, Situation, Strategy
from knee_ctl.strategies.damping import Damping
from knee_ctl.strategies.decoupling import Decoupled
from knee_ctl.strategies.implicit_cartesian import ImplicitCartesian
from knee_ctl.strategies.implicit_joint import ImplicitJoint, ImplicitJointGains
from knee_ctl.strategies.wall import FreeWithWall

#: Each strategy by the name the scenario file gives it, built from the resolved [strategy].
#: "damping-decoupled" is modified damping with eq. 5.32's decoupling feed-forward (Fig. 6.17);
#: any other strategy gets the same feed-forward with `decoupling = true` (Fig. 6.14).
#: (Each builder takes its own strategy's configuration class: the scenario picks it by name.)
BUILDERS: dict[str, Callable[[Any], Strategy]] = {
    ImplicitJoint.name: ImplicitJoint.from_config,
    ImplicitCartesian.name: ImplicitCartesian.from_config,
    Damping.name: Damping.from_config,
    "damping-decoupled": Damping.from_config,
    FreeWithWall.name: FreeWithWall.from_config,
}
NAMES = tuple(BUILDERS)


def build(config: AnyStrategy) -> Strategy:
    inner = BUILDERS[config.name](config)
    if config.decoupling:  # always true for "damping-decoupled" (the scenario sees to it)
        from knee_ctl.arm.dynamics import ArmDynamics

        d = Decoupled(
            inner,
            ArmDynamics.from_rig(config.model),
            config.ts1_s,
            config.effort_limit,
            friction_fraction=config.friction_compensation,
            cutting_b_n_s_per_m=config.cutting_compensation_n_s_per_m,
            ddq_d_filter_s=config.decoupling_filter_s,
        )
        d.name = config.name
        return d
    return inner


__all__ = ["BUILDERS", "NAMES", "Damping", "Decoupled", "FreeWithWall", "ImplicitCartesian", "ImplicitJoint", "ImplicitJointGains", "LawParameters", "Situation", "Strategy", "build"]
