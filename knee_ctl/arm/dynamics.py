"""The host's model of the arm's dynamics (eqs. 6.6–6.16, 5.19) for the decoupling
feed-forward of eq. 5.32.

Joint coordinates q = [θ1, θ2, z] (rad, rad, m). The model is

    M(q) q̈ + h(q, q̇) + f(q̇) + c(q) = τ + Jᵀ F_s                        (5.19, 6.15)

with M and h from our own Lagrange derivation of the two-link arm of Fig. 6.1 (uniform links of
mass m_i, point masses M_i at the link ends; Table 6.1), which agrees with eq. 6.12 and with the
numbers of 6.16 once the misprints listed in :data:`CORRECTIONS` are mended. The Z ball screw is
a mass on its own axis. The arm moves in the horizontal plane and the Z axis is counterbalanced
(firmware_sim's plant has no gravity), so c(q) = 0. The parameters come from the rig dict that
`knee_ctl.config.scenario` parses (`Resolved.rig`), the same one the simulated plant is built from.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from knee_ctl.arm.kinematics import Vector
from knee_ctl.arm.rig_model import RigModel

#: Misprints in chapter 6's dynamics: printed form, corrected form, how we know.
CORRECTIONS: list[dict[str, str]] = [
    {
        "eq": "6.10",
        "printed": "T = … + [(M_2 + ½m_2) L_2² + (M_2 + ½m_2) L_1 L_2 c_2] θ̇_1 θ̇_2",
        "corrected": "T = … + [(M_2 + ⅓m_2) L_2² + (M_2 + ½m_2) L_1 L_2 c_2] θ̇_1 θ̇_2",
        "how": "expanding 6.7 with 6.9: the second link's own rotation gives I_2 + m_2 L_2²/4 = m_2 L_2²/3 on θ̇_1θ̇_2, as on θ̇_2²; "
        "6.12's M_12 = (M_2 + ⅓m_2)L_2² + … and 6.16's 0.0132 follow only from ⅓ (½ gives 0.0135).",
    },
    {
        "eq": "6.16 (V)",
        "printed": "V_2 = 0.0111 θ̇_1²",
        "corrected": "V_2 = 0.0111 s_2 θ̇_1²",
        "how": "6.12 has (M_2 + ½m_2) L_1 L_2 s_2 θ̇_1²; a centrifugal torque must vanish at θ_2 = 0 (links aligned), and ∂T/∂θ_2 carries −s_2 from c_2 in 6.10.",
    },
    {
        "eq": "6.16 (Jᵀ)",
        "printed": "Jᵀ_12 = 0.13 c_1 + 0.157 c_2",
        "corrected": "Jᵀ_12 = 0.13 c_1 + 0.157 c_12",
        "how": "the transpose of 6.4, whose (2,1) entry is L_1 c_1 + L_2 c_12; with c_2 the Jacobian would not be ∂X/∂θ of 6.1.",
    },
]


#: v_0 of the smoothed Coulomb sign, per joint (rad/s, rad/s, m/s).
FRICTION_SMOOTHING = np.array([0.02, 0.02, 0.002])


@dataclass(frozen=True)
class ArmDynamics:
    """M(q), h(q, q̇) and the friction model of the 3-DOF arm, SI."""

    l1_m: float
    l2_m: float
    link_mass_kg: tuple[float, float]
    point_mass_kg: tuple[float, float]
    z_mass_kg: float
    #: Viscous friction per joint (N·m·s/rad, N·m·s/rad, N·s/m).
    viscous: tuple[float, float, float]
    #: Coulomb friction per joint (N·m, N·m, N), 6.13.
    coulomb: tuple[float, float, float]

    @classmethod
    def from_rig(cls, rig: RigModel) -> ArmDynamics:
        a, z = rig.arm, rig.z_axis
        return cls(
            l1_m=a.l1_m,
            l2_m=a.l2_m,
            link_mass_kg=a.link_mass_kg,
            point_mass_kg=a.point_mass_kg,
            z_mass_kg=z.moving_mass_kg,
            viscous=(a.viscous_nm_s_per_rad[0], a.viscous_nm_s_per_rad[1], z.viscous_n_s_per_m),
            coulomb=(a.coulomb_nm[0], a.coulomb_nm[1], z.coulomb_n),
        )

    @functools.cached_property
    def constants(self) -> tuple[float, float, float]:
        """(α, β, δ) of M(q) = [[α + 2β c_2, δ + β c_2], [δ + β c_2, δ]] (6.12), kg·m²."""
        (m1, m2), (p1, p2), l1, l2 = self.link_mass_kg, self.point_mass_kg, self.l1_m, self.l2_m
        alpha = (p1 + p2 + m1 / 3 + m2) * l1**2 + (p2 + m2 / 3) * l2**2
        beta = (p2 + m2 / 2) * l1 * l2
        delta = (p2 + m2 / 3) * l2**2
        return alpha, beta, delta

    def mass_matrix(self, q: Vector) -> np.ndarray:
        """M(q), eq. 6.12, with the Z axis's mass as the third diagonal entry."""
        alpha, beta, delta = self.constants
        c2 = math.cos(q[1])
        m12 = delta + beta * c2
        return np.array([[alpha + 2 * beta * c2, m12, 0.0], [m12, delta, 0.0], [0.0, 0.0, self.z_mass_kg]])

    def coriolis(self, q: Vector, dq: Vector) -> np.ndarray:
        """h(q, q̇): V(θ) of eq. 6.12 (with 6.16's s_2 restored)."""
        _, beta, _ = self.constants
        s2 = math.sin(q[1])
        return np.array([-beta * s2 * (2 * dq[0] * dq[1] + dq[1] ** 2), beta * s2 * dq[0] ** 2, 0.0])

    @functools.cached_property
    def _friction_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.coulomb), np.array(self.viscous)

    def friction(self, dq: Vector) -> np.ndarray:
        """f(q̇): viscous plus Coulomb (6.13). The Coulomb sign is smoothed, c·tanh(q̇/v_0), so the
        compensation does not chatter at rest; v_0 is FRICTION_SMOOTHING per joint."""
        v = np.asarray(dq, dtype=float)
        c, b = self._friction_arrays
        f: np.ndarray = b * v + c * np.tanh(v / FRICTION_SMOOTHING)
        return f

    def kinetic_energy(self, q: Vector, dq: Vector) -> float:
        """T of eq. 6.7, straight from the geometry of 6.8–6.9 (not from M), for checking M and h."""
        (m1, m2), (p1, p2), l1, l2 = self.link_mass_kg, self.point_mass_kg, self.l1_m, self.l2_m
        t1, t2 = q[0], q[0] + q[1]
        w1, w2 = dq[0], dq[0] + dq[1]
        # Velocities of the link centres (x_i, y_i) and of the point masses (X_i, Y_i), 6.9.
        v_c1 = np.array([-0.5 * l1 * math.sin(t1) * w1, 0.5 * l1 * math.cos(t1) * w1])
        v_p1 = 2 * v_c1
        v_c2 = v_p1 + np.array([-0.5 * l2 * math.sin(t2) * w2, 0.5 * l2 * math.cos(t2) * w2])
        v_p2 = v_p1 + np.array([-l2 * math.sin(t2) * w2, l2 * math.cos(t2) * w2])
        i1, i2 = m1 * l1**2 / 12, m2 * l2**2 / 12
        t = p1 * v_p1 @ v_p1 + p2 * v_p2 @ v_p2 + m1 * v_c1 @ v_c1 + m2 * v_c2 @ v_c2 + i1 * w1**2 + i2 * w2**2
        return 0.5 * float(t) + 0.5 * self.z_mass_kg * float(dq[2]) ** 2

    def inverse(self, q: Vector, dq: Vector, ddq: Vector, f_ext: Vector | None = None, jacobian: np.ndarray | None = None) -> np.ndarray:
        """τ that gives q̈ = `ddq` (5.19): M q̈ + h + f + c − Jᵀ F_ext."""
        tau: np.ndarray = self.mass_matrix(q) @ np.asarray(ddq, dtype=float) + self.coriolis(q, dq) + self.friction(dq)  # c(q) = 0
        if f_ext is not None:
            if jacobian is None:
                raise ValueError("ArmDynamics.inverse: an external force needs the jacobian it acts through")
            tau = tau - jacobian.T @ np.asarray(f_ext, dtype=float)
        return tau

    def forward(self, q: Vector, dq: Vector, tau: Vector, friction: bool = True) -> np.ndarray:
        """q̈ for torque τ (the plant's equation without stiction), for tests."""
        rhs = np.asarray(tau, dtype=float) - self.coriolis(q, dq) - (self.friction(dq) if friction else 0.0)
        ddq: np.ndarray = np.linalg.solve(self.mass_matrix(q), rhs)
        return ddq
