"""A scenario's zone-III gains against the coupled arm's sampled loop (``knee_stability::coupled``;
docs/tools.md, "coupled arm"), at every reachable configuration where zone III acts.

Zone III is entered through the constraint's zone II/III boundary, so the configurations are
the arm's at points along that outline (at ``HEIGHTS`` heights through the monitor region, the
arm's elbow as at its start), within reach. At each the built strategy is asked for its gains
just past the boundary with the cutter creeping out, as the target would get them (joint-space
gains as they are; a Cartesian strategy's ``Jᵀ K J`` there; Z with them), and the loop is the
arm's 3×3 M(q) of 6.12 with the rig's viscous friction, sampled as the target samples (Ts2,
computation delay, velocity filter and window). Left out, as in the per-joint map: Coulomb
friction and stiction (they dissipate), the zone logic's switching, the integral, the
quantisation. So a radius ≥ 1 says the gains hold the arm only through what the model leaves
out: a frictionless joint, or gains held by a caller, grow."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from knee_ctl import _native
from knee_ctl.arm.rig_model import RigModel
from knee_ctl.config import target_limits

#: Gains are unstable at this radius (1: the edge of stability).
RHO_MAX = 1.0
#: Boundary points per outline, and the heights of the outlines through the monitor region.
POINTS_PER_OUTLINE = 24
HEIGHTS = 3


@dataclass(frozen=True)
class ZoneStability:
    """The worst configuration's radius, where it is, how many configurations were tried, and
    (when unstable) the largest scale of zone III's K_d, from 1 down by 5 %, that is stable at
    every one of them (None: none down to 5 %)."""

    spectral_radius: float
    point_m: tuple[float, float, float]
    q_rad: tuple[float, float, float]
    configurations: int
    ts2_s: float
    delay_ticks: float
    stable_kd_scale: float | None = None

    def message(self) -> str:
        """The one line for a radius ≥ RHO_MAX: the field, the figure, where, and the fix."""
        p, q = self.point_m, self.q_rad
        fix = (
            f"scale strategy.kd_boundary (or kdc_boundary) by {self.stable_kd_scale:.2f} or less, or shorten rates.ts2_us"
            if self.stable_kd_scale is not None
            else "no smaller K_d is stable: lower strategy.kp_boundary (or kpc_boundary) or shorten rates.ts2_us"
        )
        return (
            f"strategy: zone III's gains are unstable in the coupled arm's sampled loop (spectral radius {self.spectral_radius:.3f} ≥ {RHO_MAX:g} "
            f"at Ts2 = {self.ts2_s * 1e6:g} µs, delay {self.delay_ticks:g} ticks, worst of {self.configurations} boundary configurations at "
            f"({p[0] * 1e3:.1f}, {p[1] * 1e3:.1f}, {p[2] * 1e3:.1f}) mm, θ2 = {math.degrees(q[1]):.0f}°; only friction and the zone logic hold the arm): "
            f"{fix}; `knee-ctl stability` maps it"
        )


def boundary_points(arm: Any, constraint: Any, elbow: float, heights: int, points_per_outline: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(point, outward unit normal, q just past it in zone III) at points along the zone II/III
    outline, at `heights` heights through the monitor region, within `arm`'s reach: where the
    coupled zone-III check and the wall's stability map both look."""
    reg = constraint.monitor_region()
    out = []
    for z in np.linspace(float(reg["z_min_m"]), float(reg["z_max_m"]), heights + 2)[1:-1]:
        for kind, line in constraint.outline(float(z)):
            if kind != "zone II/III" or len(line) == 0:
                continue
            pts = np.asarray(line, float)
            for p in pts[:: max(1, len(pts) // points_per_outline)]:
                p3 = np.array([p[0], p[1], p[2] if len(p) > 2 else z])
                if not arm.reachable(p3[0], p3[1], 1e-3):
                    continue
                n = np.asarray(constraint.query(*p3).normal, float)
                if not np.isfinite(n).all() or np.linalg.norm(n) < 0.5:
                    continue
                n = n / np.linalg.norm(n)
                out.append((p3, n, np.array(arm.inverse(p3 + 1e-5 * n, elbow))))
    return out


def boundary_configurations(rig: RigModel, constraint: Any, points_per_outline: int = POINTS_PER_OUTLINE) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(point, outward normal, q just past it) along the zone II/III outline within reach."""
    from knee_ctl.arm.kinematics import Arm

    elbow = 1.0 if rig.arm.q0_rad[1] >= 0 else -1.0
    return boundary_points(Arm(rig.arm.l1_m, rig.arm.l2_m), constraint, elbow, HEIGHTS, points_per_outline)


def zone_iii(rig: RigModel, constraint: Any, strategy: Any, ts2_s: float, delay_ticks: float, velocity_filter_hz: float | None, velocity_window_s: float) -> ZoneStability | None:
    """The worst coupled radius over the boundary's configurations with the built strategy's
    zone-III gains there; None when no boundary point is within reach."""
    from knee_ctl.arm.dynamics import ArmDynamics
    from knee_ctl.arm.kinematics import Arm
    from knee_ctl.strategies.base import Situation

    dyn = ArmDynamics.from_rig(rig)
    arm = Arm(dyn.l1_m, dyn.l2_m)
    configs = boundary_configurations(rig, constraint)
    if not configs:
        return None
    masses, kps, kds = [], [], []
    for p, n, q in configs:
        jac = arm.jacobian(q)
        past = p + 1e-5 * n
        v = 1e-3 * n  # creeping out along the normal: a gain that acts moving out is in force
        dq = np.linalg.lstsq(jac, v, rcond=None)[0]
        law = strategy.parameters(Situation(q=q, dq=dq, x=(float(past[0]), float(past[1]), float(past[2])), v=jac @ dq, jacobian=jac, force_n=np.zeros(3), query=constraint.query(*past)))
        masses.append(dyn.mass_matrix(q))
        kps.append(np.asarray(law.kp, float))
        kds.append(np.asarray(law.kd, float))
    window = min(max(round(velocity_window_s / ts2_s), 1), target_limits.VELOCITY_WINDOW_TICKS_MAX)
    m, b, kp, kd = np.array(masses), np.asarray(dyn.viscous, float), np.array(kps), np.array(kds)

    def radii(kd_scale: float) -> np.ndarray:
        out: np.ndarray = _native.coupled_spectral_radii(m, b, kp, kd * kd_scale, ts2_s, delay_ticks, velocity_filter_hz, window)
        return out

    rho = radii(1.0)
    i = int(np.argmax(rho))
    scale = None
    if rho[i] >= RHO_MAX:
        scale = next((float(f) for f in np.arange(0.95, 0.04, -0.05) if radii(float(f)).max() < RHO_MAX), None)
    p, _, q = configs[i]
    return ZoneStability(
        spectral_radius=float(rho[i]),
        point_m=(float(p[0]), float(p[1]), float(p[2])),
        q_rad=(float(q[0]), float(q[1]), float(q[2])),
        configurations=len(configs),
        ts2_s=ts2_s,
        delay_ticks=delay_ticks,
        stable_kd_scale=scale,
    )


def of_resolved(resolved: Any) -> ZoneStability | None:
    """:func:`zone_iii` for a resolved scenario (its rig, constraint, strategy and target)."""
    from knee_ctl import strategies
    from knee_ctl.constraint.spec import build_from_spec

    t = resolved.target
    return zone_iii(resolved.rig, build_from_spec(resolved.constraint), strategies.build(resolved.strategy), t.ts2_s, t.compute_delay_ticks, t.velocity_filter_hz, t.velocity_window_s)
