"""Force-control strategies, selectable by name in the scenario file."""

import numpy as np

from knee_ctl.strategies.base import LawParameters, Situation, Strategy
from knee_ctl.strategies.damping import Damping
from knee_ctl.strategies.decoupling import Decoupled
from knee_ctl.strategies.implicit_cartesian import ImplicitCartesian
from knee_ctl.strategies.implicit_joint import ImplicitJoint, ImplicitJointGains

#: Each strategy by the name the scenario file gives it, built from the resolved [strategy].
#: "damping-decoupled" is modified damping with eq. 5.32's decoupling feed-forward (Fig. 6.17);
#: any other strategy gets the same feed-forward with `decoupling = true` (Fig. 6.14).
BUILDERS = {
    ImplicitJoint.name: ImplicitJoint.from_config,
    ImplicitCartesian.name: ImplicitCartesian.from_config,
    Damping.name: Damping.from_config,
    "damping-decoupled": Damping.from_config,
}
NAMES = tuple(BUILDERS)


def build(config: dict) -> Strategy:
    inner = BUILDERS[config["name"]](config)
    if config["name"] == "damping-decoupled" or config.get("decoupling", False):
        from knee_ctl.dynamics import ArmDynamics

        d = Decoupled(
            inner,
            ArmDynamics.from_rig(config["model"]),
            config["ts1_s"],
            friction_fraction=config.get("friction_compensation", 1.0),
            cutting_b_n_s_per_m=config.get("cutting_compensation_n_s_per_m", 0.0),
            ddq_d_filter_s=config.get("decoupling_filter_s", 0.02),
            effort_limit=np.array(config["effort_limit"]) if "effort_limit" in config else None,
        )
        d.name = config["name"]
        return d
    return inner


__all__ = ["BUILDERS", "NAMES", "Damping", "Decoupled", "ImplicitCartesian", "build", "ImplicitJoint", "ImplicitJointGains", "LawParameters", "Situation", "Strategy"]
