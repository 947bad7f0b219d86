"""Scenario files: the public entry points, and the objects built from a resolved scenario.

The schema is :mod:`knee_ctl.config.schema` (one declaration per field: type, unit, default,
bounds), checked by :mod:`knee_ctl.config.check`, resolved to SI by
:mod:`knee_ctl.config.resolve` into the frozen types of :mod:`knee_ctl.config.resolved`.
"""

from __future__ import annotations

from typing import Any

import msgspec

from knee_ctl.arm.kinematics import Arm
from knee_ctl.config import resolved as r
from knee_ctl.config.errors import ScenarioError
from knee_ctl.config.feasibility import joint_inertias
from knee_ctl.config.load import default_scenario_text, load, read_resolved, resolve, with_strategy, write_resolved
from knee_ctl.config.resolved import Resolved, encode_json
from knee_ctl.config.schema import CONSTRAINT_TYPES, PART_KINDS, SPRING_DAMPING_N_S_PER_M, SPRING_FORCE_LIMIT_N, SPRING_STIFFNESS_N_PER_M
from knee_ctl.config.units import UNITS_PER_VOLT
from knee_ctl.constraint import Constraint
from knee_ctl.constraint.spec import build_from_spec

#: The spring hand of eq. 5.49 that `knee-ctl run --live` uses when the scenario has none.
SPRING_HAND = r.SpringHandConfig(stiffness_n_per_m=SPRING_STIFFNESS_N_PER_M, damping_n_s_per_m=SPRING_DAMPING_N_S_PER_M, force_limit_n=SPRING_FORCE_LIMIT_N)


def with_spring_hand(resolved: Resolved) -> tuple[Resolved, str | None]:
    """The scenario with the mouse's spring hand (eq. 5.49) for the live view: kept if the
    scenario has one, else put in place of its hand. Returns it and a note when replaced."""
    if isinstance(resolved.hand, r.SpringHandConfig):
        return resolved, None
    # Below the target's force trip (2.4 layer 1), so a hard pull with the mouse does not trip it.
    hand = msgspec.structs.replace(SPRING_HAND, force_limit_n=min(SPRING_HAND.force_limit_n, 0.8 * resolved.target.monitor.force_limit_n))
    out = msgspec.structs.replace(resolved, hand=hand)
    return out, (
        f"live view: the scenario's hand ({resolved.hand.model}) is replaced by the mouse's spring hand of eq. 5.49 "
        f"({hand.stiffness_n_per_m:g} N/m, {hand.damping_n_s_per_m:g} N·s/m, at most {hand.force_limit_n:g} N, "
        f'below safety.force_limit_n); set [hand] model = "spring" to choose its values'
    )


def with_bare_hand(resolved: Resolved, hand: r.AnyHand) -> Resolved:
    """The scenario with `hand` and no CAN handpiece (the dead-man counts as held, on both
    ends): the set-up of the lockstep experiments that drive the hand themselves."""
    return msgspec.structs.replace(
        resolved,
        hand=hand,
        peripherals=msgspec.structs.replace(resolved.peripherals, can="none"),
        target=msgspec.structs.replace(resolved.target, handpiece_timeout_s=None),
    )


def build_constraint(resolved: Resolved) -> Constraint:
    """The constraint of a resolved scenario (any type), rebuilt from its SI description."""
    return build_from_spec(resolved.constraint)


def build_arm(resolved: Resolved) -> Arm:
    return Arm(resolved.rig.arm.l1_m, resolved.rig.arm.l2_m)


def native_world(resolved: Resolved, **changes: Any) -> str:
    """The world of `resolved` for the Rust side, one JSON payload (``r.NativeWorld``); `changes`
    replace its parts (target, rig_toml, hand, cutting, seed), as a test or a tool does."""
    world = r.NativeWorld(target=resolved.target, rig_toml=resolved.rig_toml, hand=resolved.hand, cutting=resolved.cutting, seed=int(resolved.seed))
    return encode_json(msgspec.structs.replace(world, **changes) if changes else world)


__all__ = [
    "CONSTRAINT_TYPES",
    "PART_KINDS",
    "SPRING_HAND",
    "UNITS_PER_VOLT",
    "Resolved",
    "ScenarioError",
    "build_arm",
    "build_constraint",
    "default_scenario_text",
    "encode_json",
    "joint_inertias",
    "load",
    "native_world",
    "read_resolved",
    "resolve",
    "with_bare_hand",
    "with_spring_hand",
    "with_strategy",
    "write_resolved",
]
