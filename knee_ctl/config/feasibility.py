"""Whether a scenario's gains can run before it runs: the gains against eqs. 4.50 and 4.51 at
the rig's joint inertias, the wall's sampled loop and the coupled arm's zone-III stability
(each a warning or a refusal, as the scenario's [safety] says)."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from knee_ctl.arm.rig_model import RigModel
from knee_ctl.config import resolved as r
from knee_ctl.config import schema as s
from knee_ctl.config.errors import ScenarioError
from knee_ctl.config.resolved import encode_json
from knee_ctl.constraint import Constraint


def joint_inertias(rig: RigModel, q: list[float]) -> list[float]:
    """The diagonal of M(q) (eq. 6.12) and the Z axis's mass: each joint's own inertia."""
    from knee_ctl.arm.dynamics import ArmDynamics

    return [float(x) for x in np.diag(ArmDynamics.from_rig(rig).mass_matrix(q))]


def gain_bounds(safety: s.Safety, strategy: r.StrategyConfig, rig: RigModel, q0: list[float]) -> list[str]:
    """Eq. 4.50 (K_d ≥ 2√(M K_p) − K_c, no oscillation) and eq. 4.51 (K_p ≤ M ω_r²/4, the loop's
    natural frequency below half the mechanism's resonance) for the boundary gains of each
    joint, with M the joint's inertia at the start configuration. `gain_bounds` = "warn"
    (default: print and go on), "refuse", or "ignore"."""
    from knee_ctl.thesis.closed_form import critical_damping_min_kd, resonance_max_kp

    omega_r = 2 * math.pi * safety.resonance_hz
    viscous = [*rig.arm.viscous_nm_s_per_rad, rig.z_axis.viscous_n_s_per_m]
    found = []
    for j, m in enumerate(joint_inertias(rig, q0)):
        kp, kd = strategy.kp_boundary[j], strategy.kd_boundary[j]
        kd_min = critical_damping_min_kd(m, kp, viscous[j])
        kp_max = resonance_max_kp(m, omega_r)
        if kd < kd_min * (1 - 1e-9):
            found.append(f"strategy.kd_boundary[{j}] = {kd:g} is below eq. 4.50's damping bound {kd_min:.3g} (M = {m:.4g}): joint {j + 1} will oscillate; raise it")
        if kp > kp_max * (1 + 1e-9):
            found.append(f"strategy.kp_boundary[{j}] = {kp:g} is above eq. 4.51's resonance bound {kp_max:.4g} (M = {m:.4g}, resonance {omega_r / 2 / math.pi:g} Hz); lower it")
    if safety.gain_bounds == "refuse" and found:
        raise ScenarioError(found[0] + ' (or set safety.gain_bounds = "warn")')
    return found if safety.gain_bounds == "warn" else []


def wall_stability(wall: s.Wall, volume: Constraint, strategy: r.AnyStrategy, rig: RigModel, target: r.TargetConfig) -> None:
    """[wall]'s gains against the stability of the wall's sampled loop at the scenario's Ts2 and
    computation delay, at the lightest boundary point (docs/wall.md, "Stability of the wall"):
    one spectral radius; refused, naming the field and the largest stable value, at ρ ≥ 1."""
    if not wall.enabled:
        return
    from knee_ctl import strategies
    from knee_ctl.tools import wall_stability as ws

    try:
        axis = ws.worst_axis(rig, volume, strategies.build(strategy))
    except ValueError:
        return  # no boundary point within reach: nothing for the wall to push against
    sampling = ws.Sampling(ts2_s=target.ts2_s, delay_ticks=target.compute_delay_ticks, velocity_filter_hz=target.velocity_filter_hz, velocity_window_s=target.velocity_window_s)
    problem = ws.check_wall(axis, sampling, wall.stiffness_n_per_m, wall.damping_n_s_per_m)
    if problem is not None:
        raise ScenarioError(problem)


#: The coupled check's results by its inputs: runs that differ only in seed, hand or duration
#: (the thesis's checks, sweeps) share one computation.
_COUPLED_CACHE: dict[str, Any] = {}


def coupled_stability(safety: s.Safety, spec: dict[str, Any], volume: Constraint, strategy: r.AnyStrategy, rig: RigModel, target: r.TargetConfig) -> list[str]:
    """Zone III's gains against the coupled arm's sampled loop at every boundary configuration
    within reach (knee_ctl/tools/zone_stability.py): a warning, or with `coupled_stability` =
    "refuse" the scenario refused, at ρ ≥ 1."""
    if safety.coupled_stability == "ignore":
        return []
    from knee_ctl import strategies
    from knee_ctl.tools import zone_stability as zs

    sampling = (target.ts2_s, target.compute_delay_ticks, target.velocity_filter_hz, target.velocity_window_s)
    key = json.dumps([rig, spec, encode_json(strategy), sampling], sort_keys=True, default=str)
    if key not in _COUPLED_CACHE:
        if len(_COUPLED_CACHE) >= 64:
            _COUPLED_CACHE.pop(next(iter(_COUPLED_CACHE)))
        _COUPLED_CACHE[key] = zs.zone_iii(rig, volume, strategies.build(strategy), *sampling)
    found = _COUPLED_CACHE[key]
    if found is None or found.spectral_radius < zs.RHO_MAX:
        return []
    if safety.coupled_stability == "refuse":
        raise ScenarioError(found.message() + ' (or set safety.coupled_stability = "warn")')
    return [found.message()]
