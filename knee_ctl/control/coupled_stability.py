"""The coupled arm's sampled inner loop (``knee_stability::coupled``): the two joints sharing the
mass matrix M(q) of 6.12 at a configuration, with full gain matrices (diagonal for a joint-space
strategy, ``Jᵀ K J`` for a Cartesian one), sampled as the per-joint model of ``knee-ctl
stability`` (the thesis's analysis, Figs. 6.10–6.11). M depends on θ2 only, and cos θ2 is even,
so θ2 from 0 to 180° covers every configuration the arm can take for joint-space gains."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from knee_ctl import _native
from knee_ctl.arm.dynamics import ArmDynamics
from knee_ctl.arm.kinematics import Arm
from knee_ctl.arm.rig_model import RigModel

#: The configurations scanned by default, θ2 in degrees (0: stretched, where M is lightest).
THETA2_DEG = tuple(float(x) for x in np.arange(0.0, 181.0, 5.0))


def mass_matrices(arm: ArmDynamics, theta2_rad: float | Sequence[float] | np.ndarray) -> np.ndarray:
    """The arm's 2×2 M(q) at each θ2, shape (k, 2, 2), kg·m²."""
    return np.array([arm.mass_matrix([0.0, float(t), 0.0])[:2, :2] for t in np.atleast_1d(theta2_rad)])


def cartesian_gains(rig: RigModel, q: np.ndarray, k_xy: np.ndarray) -> np.ndarray:
    """A Cartesian gain matrix (2×2, N/m or N·s/m) as the joints feel it at q: ``Jᵀ K J``."""
    j = np.asarray(Arm(rig.arm.l1_m, rig.arm.l2_m).jacobian(q))[:2, :2]
    out: np.ndarray = j.T @ np.asarray(k_xy, float) @ j
    return out


def radii(
    masses: np.ndarray, viscous: Sequence[float] | np.ndarray, kp: np.ndarray, kd: np.ndarray, ts2_s: float, delay_samples: float, velocity_filter_hz: float | None, window: int = 1
) -> np.ndarray:
    """ρ of the coupled loop at each configuration: `masses`, `kp`, `kd` of shape (k, n, n)."""
    out: np.ndarray = _native.coupled_spectral_radii(
        np.ascontiguousarray(masses, float), np.asarray(viscous, float), np.ascontiguousarray(kp, float), np.ascontiguousarray(kd, float), ts2_s, delay_samples, velocity_filter_hz, window
    )
    return out


def joint_space_radii(
    arm: ArmDynamics, theta2_rad: float | Sequence[float] | np.ndarray, kp: tuple[float, float], kd: tuple[float, float], ts2_s: float, delay_samples: float, velocity_filter_hz: float | None
) -> np.ndarray:
    """ρ at each θ2 with joint-space gains (K_p, K_d per joint, N·m/rad and N·m·s/rad)."""
    m = mass_matrices(arm, theta2_rad)
    k = len(m)
    return radii(m, arm.viscous[:2], np.broadcast_to(np.diag(kp), (k, 2, 2)), np.broadcast_to(np.diag(kd), (k, 2, 2)), ts2_s, delay_samples, velocity_filter_hz)


def worst_map(
    arm: ArmDynamics, ts2_s: Sequence[float], kp: Sequence[float], kd: Sequence[float], delay_samples: float, velocity_filter_hz: float | None, theta2_deg: Sequence[float] = THETA2_DEG
) -> tuple[np.ndarray, np.ndarray]:
    """Over the grid (Ts2, K_p, K_d), both joints carrying the same gains: the worst ρ over the
    configurations and the θ2 (degrees) where it is, each of shape (len(ts2), len(kp), len(kd))."""
    th = np.radians(np.asarray(theta2_deg, float))
    rho = np.empty((len(ts2_s), len(kp), len(kd)))
    where = np.empty_like(rho)
    for a, t in enumerate(ts2_s):
        for b, p in enumerate(kp):
            for c, d in enumerate(kd):
                r = joint_space_radii(arm, th, (p, p), (d, d), float(t), delay_samples, velocity_filter_hz)
                i = int(np.argmax(r))
                rho[a, b, c], where[a, b, c] = r[i], float(np.degrees(th[i]))
    return rho, where
