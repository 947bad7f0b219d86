"""The wall's gains against the stability of its sampled loop (docs/wall.md, "Stability of the
wall"): ``knee-ctl stability --wall`` and the scenario check on ``[wall]``.

Along the plane's normal n the cutter is an effective mass (the arm's operational-space inertia
seen by a force along n, M(q) of eq. 6.12 with the Z axis)::

    m_n = 1 / (nᵀ J M⁻¹ Jᵀ n)

— a force f along n accelerates the cutter along n by exactly ``nᵀ J M⁻¹ Jᵀ n · f``, whatever it
does along the tangent, so for the wall alone the normal motion is this one mass. Past the
plane the strategy's zone-III joint stiffness acts too, from the same measured θ, and the
rig's viscous friction; they are seen along n as ``nᵀ J⁻ᵀ K J⁻¹ n`` (the force along n per unit
displacement, or velocity, along n). The strategy's damping b_s is computed the same way but
left out of the loop: the target takes up the law's outward push while the wall pushes, so b_s
damps the cutter moving out but not rebounding in, and the map takes the worse case. The wall ``−(k δ + b v)`` then closes the sampled loop of
``knee_stability`` (ZOH, the target's computation delay, its velocity window and filter), in
Rust with faer. The worst case is the lightest: the boundary point (sampled along the
constraint's zone II/III outline) where m_n is smallest.

Left out of the model: the passivity controller (it is what holds an unstable wall in check,
by taking its energy), friction (Coulomb, stiction; it dissipates), the DAC's and encoder's
quantisation, the tangential coupling of the strategy's gains, and the wall's max (the model is
the wall while it pushes). The wall's take-up of the measured hand push (``hand_force_share``)
is a force, not a function of δ or v: it moves where the spring starts, not the loop, so it is
not in the model either.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from knee_ctl import _native
from knee_ctl.arm.rig_model import RigModel
from knee_ctl.config import target_limits

#: A wall is refused when its loop's spectral radius reaches this (1: the edge of stability).
WALL_RHO_MAX = 1.0
#: The default [wall] gains (knee_ctl/config/schema.py's Wall), marked on the map.
DEFAULT_STIFFNESS_N_PER_M = 2.0e5
DEFAULT_DAMPING_N_S_PER_M = 200.0
#: Boundary points sampled per outline, and the heights of the outlines.
POINTS_PER_OUTLINE = 120
HEIGHTS = 5


@dataclass(frozen=True)
class NormalAxis:
    """The arm along the wall's normal at one boundary point (SI)."""

    point_m: tuple[float, float, float]
    normal: tuple[float, float, float]
    q_rad: tuple[float, float, float]
    mass_kg: float
    viscous_n_s_per_m: float
    strategy_stiffness_n_per_m: float
    strategy_damping_n_s_per_m: float

    def natives(self) -> tuple[tuple[float, float, float, float], tuple[float, float, float, float]]:
        """The loop with the strategy's damping along n and without it. While the wall pushes,
        the target takes up the law's outward push (rust/dsp/src/tick/wall.rs,
        without_outward_push), so b_s damps a cutter moving out but not one rebounding in; which
        of the two is worse depends on the delay (a delayed damping can destabilise), so the map
        asks for both."""
        with_b = (self.mass_kg, self.viscous_n_s_per_m, self.strategy_stiffness_n_per_m, self.strategy_damping_n_s_per_m)
        return with_b, (*with_b[:3], 0.0)


@dataclass(frozen=True)
class Sampling:
    """How the target samples the wall."""

    ts2_s: float
    delay_ticks: float
    velocity_filter_hz: float | None
    velocity_window_s: float

    @property
    def velocity_window_samples(self) -> int:
        # As knee-dsp's Sensing: the window rounded to whole ticks, 1 to 63.
        return min(max(round(self.velocity_window_s / self.ts2_s), 1), target_limits.VELOCITY_WINDOW_TICKS_MAX)

    def native(self) -> tuple[float, float, float | None, int]:
        return (self.ts2_s, self.delay_ticks, self.velocity_filter_hz, self.velocity_window_samples)

    def at(self, ts2_s: float) -> Sampling:
        """The same target at another Ts2 (the window keeps its time span)."""
        return Sampling(ts2_s=ts2_s, delay_ticks=self.delay_ticks, velocity_filter_hz=self.velocity_filter_hz, velocity_window_s=self.velocity_window_s)


@dataclass(frozen=True)
class StiffnessLimit:
    """The largest stable stiffness at one damping: ``kind`` "below" (``stiffness_n_per_m`` the
    value), "throughout" (stable up to the scanned maximum) or "nowhere"."""

    kind: str
    stiffness_n_per_m: float | None


def normal_axis(rig: RigModel, q: np.ndarray, point_m: np.ndarray, normal: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> NormalAxis:
    """m_n, b_n and the strategy's (k_s, b_s) along ``normal`` at joint position ``q``."""
    from knee_ctl.arm.dynamics import ArmDynamics
    from knee_ctl.arm.kinematics import Arm

    dyn = ArmDynamics.from_rig(rig)
    j = Arm(dyn.l1_m, dyn.l2_m).jacobian(q)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    mass = 1.0 / float(n @ j @ np.linalg.solve(dyn.mass_matrix(q), j.T @ n))
    # A joint-space K seen along n: the Cartesian K_x = J⁻ᵀ K J⁻¹ in the direction n.
    u = np.linalg.solve(j, n)  # J⁻¹ n

    def along(k: np.ndarray) -> float:
        return float(u @ k @ u)

    return NormalAxis(
        point_m=(float(point_m[0]), float(point_m[1]), float(point_m[2])),
        normal=(float(n[0]), float(n[1]), float(n[2])),
        q_rad=(float(q[0]), float(q[1]), float(q[2])),
        mass_kg=mass,
        viscous_n_s_per_m=along(np.diag(dyn.viscous)),
        strategy_stiffness_n_per_m=max(along(kp), 0.0),
        strategy_damping_n_s_per_m=max(along(kd), 0.0),
    )


def boundary_axes(rig: RigModel, constraint: Any, strategy: Any, elbow: float, points_per_outline: int = POINTS_PER_OUTLINE, only_lightest: bool = False) -> list[NormalAxis]:
    """The normal axis at points along the constraint's zone II/III outline, at ``HEIGHTS``
    heights through its monitor region, within the arm's reach. ``strategy`` is the built
    strategy (its zone-III gains are asked at each point, or with ``only_lightest`` at the
    lightest point alone, the one answer then)."""
    from knee_ctl.arm.dynamics import ArmDynamics
    from knee_ctl.arm.kinematics import Arm
    from knee_ctl.tools.zone_stability import boundary_points

    arm = Arm(rig.arm.l1_m, rig.arm.l2_m)
    dyn = ArmDynamics.from_rig(rig)
    found = []  # (m_n, point, normal, q, J)
    for p3, n, q in boundary_points(arm, constraint, elbow, HEIGHTS, points_per_outline):
        jac = arm.jacobian(q)
        if abs(np.linalg.det(jac[:2, :2])) < 1e-4:
            continue  # near the outstretched arm, where m_n along the singular direction is unbounded
        found.append((1.0 / float(n @ jac @ np.linalg.solve(dyn.mass_matrix(q), jac.T @ n)), p3, n, q, jac))
    if only_lightest and found:
        found = [min(found, key=lambda f: f[0])]
    return [_with_gains(rig, constraint, strategy, p, n, q, jac) for _, p, n, q, jac in found]


def _with_gains(rig: RigModel, constraint: Any, strategy: Any, p: np.ndarray, n: np.ndarray, q: np.ndarray, jac: np.ndarray) -> NormalAxis:
    """The normal axis at one boundary point, with the strategy's zone-III gains there as they
    are while the cutter presses out (a gain that acts only moving out, such as the wall
    strategy's normal damping, is in force then)."""
    from knee_ctl.strategies.base import Situation

    past = p + 1e-5 * n
    x = (float(past[0]), float(past[1]), float(past[2]))
    v = 1e-3 * np.asarray(n, dtype=float)  # creeping out along the normal
    dq = np.linalg.lstsq(jac, v, rcond=None)[0]
    law = strategy.parameters(Situation(q=q, dq=dq, x=x, v=jac @ dq, jacobian=jac, force_n=np.zeros(3), query=constraint.query(*past)))
    return normal_axis(rig, q, p, n, np.asarray(law.kp, float), np.asarray(law.kd, float))


def lightest(axes: list[NormalAxis]) -> NormalAxis:
    if not axes:
        raise ValueError("no boundary point of the constraint within the arm's reach")
    return min(axes, key=lambda a: a.mass_kg)


def sampling_of(resolved: Any) -> Sampling:
    t = resolved.target
    return Sampling(ts2_s=t.ts2_s, delay_ticks=t.compute_delay_ticks, velocity_filter_hz=t.velocity_filter_hz, velocity_window_s=t.velocity_window_s)


def worst_axis(rig: RigModel, constraint: Any, strategy: Any, points_per_outline: int = 40) -> NormalAxis:
    """The lightest normal axis over the boundary (coarser than the map's: the scenario check)."""
    return lightest(boundary_axes(rig, constraint, strategy, _elbow(rig), points_per_outline, only_lightest=True))


def _elbow(rig: RigModel) -> float:
    return 1.0 if rig.arm.q0_rad[1] >= 0 else -1.0


def spectral_radius(axis: NormalAxis, sampling: Sampling, stiffness_n_per_m: float, damping_n_s_per_m: float) -> float:
    """The larger of the loop's two spectral radii, with the strategy's damping and without."""
    return max(_native.wall_spectral_radius(a, sampling.native(), stiffness_n_per_m, damping_n_s_per_m) for a in axis.natives())


def max_stable_stiffness(axis: NormalAxis, sampling: Sampling, damping_n_s_per_m: float, stiffness_max_n_per_m: float = target_limits.WALL_STIFFNESS_N_PER_M_MAX, steps: int = 200) -> StiffnessLimit:
    """The largest stiffness stable both with the strategy's damping and without it."""
    found = [StiffnessLimit(*_native.wall_max_stable_stiffness(a, sampling.native(), damping_n_s_per_m, stiffness_max_n_per_m, steps)) for a in axis.natives()]
    if any(f.kind == "nowhere" for f in found):
        return StiffnessLimit("nowhere", None)
    below = [f.stiffness_n_per_m for f in found if f.kind == "below" and f.stiffness_n_per_m is not None]
    return StiffnessLimit("below", min(below)) if below else StiffnessLimit("throughout", None)


def check_wall(axis: NormalAxis, sampling: Sampling, stiffness_n_per_m: float, damping_n_s_per_m: float) -> str | None:
    """None if the wall's loop is stable at the lightest boundary point (ρ < WALL_RHO_MAX);
    else the message naming the field and the fix. One spectral radius when it passes."""
    rho = spectral_radius(axis, sampling, stiffness_n_per_m, damping_n_s_per_m)
    if rho < WALL_RHO_MAX:
        return None
    where = (
        f"(spectral radius {rho:.4f} ≥ {WALL_RHO_MAX:g} at Ts2 = {sampling.ts2_s * 1e6:g} µs, delay {sampling.delay_ticks:g} tick, "
        f"the lightest boundary point m_n = {axis.mass_kg:.3f} kg at ({axis.point_m[0] * 1e3:.1f}, {axis.point_m[1] * 1e3:.1f}) mm; docs/wall.md)"
    )
    lim = max_stable_stiffness(axis, sampling, damping_n_s_per_m, max(stiffness_n_per_m, target_limits.WALL_STIFFNESS_N_PER_M_MAX))
    if lim.kind == "below" and lim.stiffness_n_per_m is not None and lim.stiffness_n_per_m > 0:
        k_ok = math.floor(lim.stiffness_n_per_m * 0.999)
        fix = f"the largest stable stiffness at wall.damping_n_s_per_m = {damping_n_s_per_m:g} is {k_ok:g} N/m; lower it to that or below"
        return f"wall.stiffness_n_per_m = {stiffness_n_per_m:g}: the wall's sampled loop is unstable {where}; {fix}"
    # No stiffness is stable at this damping: suggest the damping that allows the most.
    best = best_damping(axis, sampling)
    hint = f"; give wall.damping_n_s_per_m = {best[0]:.4g} (stable up to {best[1]:.4g} N/m)" if best is not None else ""
    return f"wall.damping_n_s_per_m = {damping_n_s_per_m:g}: no wall stiffness is stable with it {where}{hint}"


def best_damping(axis: NormalAxis, sampling: Sampling, count: int = 60) -> tuple[float, float] | None:
    """(b, its largest stable k) for the b, among ``count`` from 1 N·s/m to the [wall] bound,
    that allows the stiffest wall; None if none does."""
    best = None
    for b in np.geomspace(1.0, target_limits.WALL_DAMPING_N_S_PER_M_MAX, count):
        lim = max_stable_stiffness(axis, sampling, float(b))
        k = target_limits.WALL_STIFFNESS_N_PER_M_MAX if lim.kind == "throughout" else lim.stiffness_n_per_m
        if k is not None and (best is None or k > best[1]):
            best = (float(b), float(k))
    return best


@dataclass(frozen=True)
class WallMap:
    """ρ over (k, b) at each Ts2, for one normal axis."""

    axis: NormalAxis
    sampling: Sampling
    ts2_s: tuple[float, ...]
    stiffness_n_per_m: tuple[float, ...]
    damping_n_s_per_m: tuple[float, ...]
    #: [ts2][k][b]
    spectral_radius: tuple[tuple[tuple[float, ...], ...], ...]


def wall_map(axis: NormalAxis, sampling: Sampling, ts2_s: list[float], stiffness: np.ndarray, damping: np.ndarray) -> WallMap:
    k, b = np.asarray(stiffness, float), np.asarray(damping, float)
    grids = [np.maximum(*(np.asarray(_native.wall_stability_map(a, sampling.at(t).native(), k, b)) for a in axis.natives())) for t in ts2_s]
    return WallMap(
        axis=axis,
        sampling=sampling,
        ts2_s=tuple(float(t) for t in ts2_s),
        stiffness_n_per_m=tuple(float(k) for k in stiffness),
        damping_n_s_per_m=tuple(float(b) for b in damping),
        spectral_radius=tuple(tuple(tuple(float(v) for v in row) for row in g) for g in grids),
    )


def write(out: Path, resolved: Any, ts2_s: list[float], stiffness_max_n_per_m: float, damping_max_n_s_per_m: float, cells: int = 81) -> dict[str, Any]:
    """The map for a resolved scenario at each Ts2: DIR/stability.json and DIR/stability.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    axes_all = boundary_axes(resolved.rig, _constraint(resolved), _strategy(resolved), _elbow(resolved.rig))
    axis = lightest(axes_all)
    sampling = sampling_of(resolved)
    wall = resolved.interpreter.wall
    k0 = wall.stiffness_n_per_m if wall is not None else DEFAULT_STIFFNESS_N_PER_M
    b0 = wall.damping_n_s_per_m if wall is not None else DEFAULT_DAMPING_N_S_PER_M
    stiffness = np.linspace(0.0, stiffness_max_n_per_m, cells)
    damping = np.linspace(0.0, damping_max_n_s_per_m, cells)
    m = wall_map(axis, sampling, ts2_s, stiffness, damping)
    per_ts2 = []
    from knee_ctl.tools import zone_stability as zs

    for t in ts2_s:
        s = sampling.at(t)
        lim = max_stable_stiffness(axis, s, b0, stiffness_max_n_per_m)
        # The rule the scenario's check applies (safety.coupled_stability): the strategy's
        # zone-III gains in the coupled arm's loop at every boundary configuration.
        coupled = zs.zone_iii(resolved.rig, _constraint(resolved), _strategy(resolved), t, s.delay_ticks, s.velocity_filter_hz, s.velocity_window_s)
        per_ts2.append(
            {
                "ts2_s": t,
                "velocity_window_samples": s.velocity_window_samples,
                "rho_at_scenario_gains": spectral_radius(axis, s, k0, b0),
                "rho_at_default_gains": spectral_radius(axis, s, DEFAULT_STIFFNESS_N_PER_M, DEFAULT_DAMPING_N_S_PER_M),
                "max_stable_stiffness_at_scenario_damping": {"kind": lim.kind, "stiffness_n_per_m": lim.stiffness_n_per_m},
                "coupled_zone_iii": None
                if coupled is None
                else {
                    "spectral_radius": coupled.spectral_radius,
                    "stable": coupled.spectral_radius < zs.RHO_MAX,
                    "point_m": coupled.point_m,
                    "q_rad": coupled.q_rad,
                    "configurations": coupled.configurations,
                    "message": None if coupled.spectral_radius < zs.RHO_MAX else coupled.message(),
                },
            }
        )
    masses = [a.mass_kg for a in axes_all]
    result = {
        "model": "the wall along its normal at the lightest boundary point (docs/wall.md, Stability of the wall)",
        "scenario_gains": {"stiffness_n_per_m": k0, "damping_n_s_per_m": b0, "enabled": wall is not None},
        "default_gains": {"stiffness_n_per_m": DEFAULT_STIFFNESS_N_PER_M, "damping_n_s_per_m": DEFAULT_DAMPING_N_S_PER_M},
        "axis": {
            "mass_kg": axis.mass_kg,
            "viscous_n_s_per_m": axis.viscous_n_s_per_m,
            "strategy_stiffness_n_per_m": axis.strategy_stiffness_n_per_m,
            "strategy_damping_n_s_per_m": axis.strategy_damping_n_s_per_m,
            "point_m": axis.point_m,
            "normal": axis.normal,
            "q_rad": axis.q_rad,
        },
        "boundary_points": len(axes_all),
        "mass_kg_range": [min(masses), max(masses)],
        "delay_ticks": sampling.delay_ticks,
        "velocity_filter_hz": sampling.velocity_filter_hz,
        "velocity_window_s": sampling.velocity_window_s,
        "stiffness_n_per_m": list(m.stiffness_n_per_m),
        "damping_n_s_per_m": list(m.damping_n_s_per_m),
        "ts2_s": list(m.ts2_s),
        "per_ts2": per_ts2,
        "spectral_radius": [[list(r) for r in g] for g in m.spectral_radius],
    }
    (out / "stability.json").write_text(json.dumps(result) + "\n")
    plot(out / "stability.png", plt, m, (k0, b0), per_ts2)
    return result


def _constraint(resolved: Any) -> Any:
    from knee_ctl.constraint.spec import build_from_spec

    return build_from_spec(resolved.constraint)


def _strategy(resolved: Any) -> Any:
    from knee_ctl import strategies

    return strategies.build(resolved.strategy)


def plot(path: Path, plt: Any, m: WallMap, scenario_gains: tuple[float, float], per_ts2: list[dict[str, Any]]) -> None:
    """One panel per Ts2: ρ over (b, k), its ρ = 1 edge, the scenario's and the default gains,
    and the largest stable k at the scenario's b. Coloured by the growth per millisecond,
    ρ^(1 ms/Ts2), so that panels at different Ts2 compare (ρ per tick nears 1 as Ts2 shrinks)."""
    from matplotlib.colors import LogNorm

    k = np.array(m.stiffness_n_per_m) * 1e-3
    b = np.array(m.damping_n_s_per_m)
    fig, axs = plt.subplots(1, len(m.ts2_s), figsize=(5.2 * len(m.ts2_s) + 1.2, 4.6), dpi=110, squeeze=False, layout="constrained")
    im = None
    for i, t in enumerate(m.ts2_s):
        ax = axs[0, i]
        rho = np.array(m.spectral_radius[i])
        per_ms = np.clip(rho ** (1e-3 / t), 0.5, 2.0)
        im = ax.pcolormesh(b, k, per_ms, cmap="RdYlGn_r", norm=LogNorm(vmin=0.5, vmax=2.0), shading="nearest")
        if rho.min() < 1.0 < rho.max():
            ax.contour(b, k, rho, levels=[1.0], colors="k", linewidths=1.3)
        ax.plot([DEFAULT_DAMPING_N_S_PER_M], [DEFAULT_STIFFNESS_N_PER_M * 1e-3], "o", mfc="none", mec="k", ms=10, mew=1.5, label="default gains")
        ax.plot([scenario_gains[1]], [scenario_gains[0] * 1e-3], "x", color="b", ms=9, mew=2, label="scenario's gains")
        lim = per_ts2[i]["max_stable_stiffness_at_scenario_damping"]
        if lim["kind"] == "below":
            ax.plot([scenario_gains[1]], [lim["stiffness_n_per_m"] * 1e-3], "v", color="m", ms=8, label=f"largest stable k: {lim['stiffness_n_per_m'] * 1e-3:.0f} kN/m")
        window = per_ts2[i]["velocity_window_samples"]
        ax.set_title(f"Ts2 = {t * 1e6:g} µs (velocity window {window} tick{'s' if window > 1 else ''}); ρ at the scenario's gains {per_ts2[i]['rho_at_scenario_gains']:.4f}", fontsize=8)
        ax.set_xlabel("wall damping b (N·s/m)")
        ax.set_ylabel("wall stiffness k (kN/m)")
        ax.legend(fontsize=7, loc="upper left")
    fig.colorbar(im, ax=axs.ravel().tolist(), label="growth per ms, ρ^(1 ms/Ts2) (< 1 stable; black line: ρ = 1)")
    a = m.axis
    fig.suptitle(
        f"the wall's sampled loop at the lightest boundary point: m_n = {a.mass_kg:.3f} kg, strategy k_s = {a.strategy_stiffness_n_per_m:.3g} N/m, "
        f"b_s = {a.strategy_damping_n_s_per_m:.3g} N·s/m; delay {m.sampling.delay_ticks:g} tick, filter {m.sampling.velocity_filter_hz:g} Hz",
        fontsize=9,
    )
    fig.savefig(path)
    plt.close(fig)
