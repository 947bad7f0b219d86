"""Chapter 4 of S.C. Ho (1995) in closed form: the one-DOF system with an artificial motion constraint.

The model (4.1–4.5). A mass ``M`` [kg] is pushed by the surgeon's force ``F_s`` [N] and the
actuator's ``F_r`` [N] against the cutting resistance ``F_c = K_c Ẋ`` (4.2). The inner loop
runs ``F_r = K_p (X_d − X) − K_d Ẋ`` (4.4) so fast that it is continuous; the interpreter
resets ``X_d`` every ``Δt`` [s]. Between resets the closed loop is (4.5)

    M Ẍ + (K_c + K_d) Ẋ + K_p X = F_s + K_p X_d,

with ``K_p`` [N/m], ``K_d`` and ``K_c`` [N·s/m]. We write ``c = K_c + K_d`` (the total
damping), ``a = c / 2M`` [1/s], ``b = √(4 M K_p − c²) / 2M`` [1/s] (under-damped) and
``b* = √(c² − 4 M K_p) / 2M`` [1/s] (over-damped), as the thesis does.

The artificial motion constraint (4.1.1.1 (2)): at each ``NΔt`` the interpreter sets
``X_d(N) = X(N)`` in zones I and II (the spring's stored energy is released, so the loop
behaves as a damper whose strength depends on ``K_p``, ``K_d`` and ``Δt``) and
``X_d(N) = ±X_2`` in zone III (a fixed spring back to the zone II/III boundary).

Every function here is SI. The same formulas hold for the one-link rig of 4.2 with the
rotational analogues: ``M → J`` [kg·m²], ``X → θ`` [rad], ``F_s → F L`` [N·m] (a force at
the tip of a link of length ``L``), ``K_c → B`` [N·m·s/rad] (the motor's viscous damping of
4.80 adds to ``K_d`` exactly as the cutting ratio does), and ``K_p``, ``K_d`` in N·m/rad and
N·m·s/rad: the thesis's controller values times ``K = 0.135 N·m`` per DAC unit (4.71), see
:func:`si_gain`.

The text reached us by OCR; the forms printed there that are wrong are listed in
:data:`CORRECTIONS` with how we know, and we implement the corrected ones. :data:`NOTES` lists
findings about the text's numbers and units that are not equation forms. :data:`EQUATIONS`
names the function that implements each equation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

# --------------------------------------------------------------------------------------------
# The one-link rig of 4.2 (eq. 4.80, Fig. 4.9, 4.71), SI.

#: K of eq. 4.71: N·m of joint torque per controller (DAC input) unit.
K_NM_PER_UNIT = 0.135
#: J of eq. 4.80, kg·m², at the joint.
J_KG_M2 = 0.023
#: B of eq. 4.80, N·m·s/rad.
B_NM_S_PER_RAD = 1.86
#: τ_f of eq. 4.80 (Coulomb friction), N·m.
TAU_F_NM = 0.32
#: τ_s of Fig. 4.9 (static friction), N·m.
TAU_S_NM = 0.41
#: The link's length (4.2), m.
LINK_M = 0.12

#: Below this value of |b|·Δt (or |b*|·Δt) the critical-case formulas are used: their error
#: is of order (bΔt)² ≈ 1e-12, while the general ones lose digits to cancellation there.
_CRITICAL_BDT = 1e-6


def si_gain(controller_units: float) -> float:
    """A controller gain (DAC units per rad, per rad/s, …) in SI: times K (eq. 4.71).

    Eq. 4.71: ``T = K V`` with ``K = K_t K_a K_s = 0.135 N·m`` per DAC input unit, so the
    chapter's ``K_p = 4000`` is ``540 N·m/rad`` and ``K_d = 50`` is ``6.75 N·m·s/rad``.
    """
    return K_NM_PER_UNIT * controller_units


# --------------------------------------------------------------------------------------------
# 4.2, 4.47–4.51: the cutting ratio, the characteristic equation and the gain bounds.


def cutting_force(k_c: float, velocity: float) -> float:
    """Eq. 4.2: the average milling resistance ``F_c = K_c Ẋ`` [N].

    ``k_c`` [N·s/m] is the cutting force ratio, ``velocity`` [m/s] the cutting speed (the
    system's own, Ẋ). In the split-rate design it is simply added to the derivative gain:
    substituting 4.2 into 4.1 gives 4.3, ``M Ẍ + K_c Ẋ = F_r + F_s``, so everywhere below
    the damping is ``c = K_c + K_d``. Dimensions: N·s/m × m/s = N.
    """
    return k_c * velocity


def cutting_force_ratio(force: float, velocity: float) -> float:
    """Eq. 4.2 solved for ``K_c = F_c / Ẋ`` [N·s/m], from a measured resistance [N] at a speed [m/s]."""
    if velocity == 0.0:
        raise ValueError("cutting_force_ratio: the speed must not be zero (K_c = F_c / Ẋ)")
    return force / velocity


def natural_frequency(m: float, kp: float) -> float:
    """Eq. 4.49: ``ω_n = √(K_p / M)`` [rad/s], with ``m`` [kg], ``kp`` [N/m]."""
    _positive("m", m)
    _non_negative("kp", kp)
    return math.sqrt(kp / m)


def damping_ratio(m: float, kp: float, c: float) -> float:
    """Eqs. 4.48–4.50: ``ζ = (K_c + K_d) / (2 √(M K_p))`` (dimensionless).

    From 4.47, ``M S² + c S + K_p = 0`` ⇔ ``S² + 2ζω_n S + ω_n² = 0``: ``2ζω_n = c/M``
    (4.48) and ``ω_n² = K_p/M`` (4.49). ``m`` [kg], ``kp`` [N/m] > 0, ``c = K_c + K_d`` [N·s/m].
    """
    _positive("m", m)
    _positive("kp", kp)
    return c / (2.0 * math.sqrt(m * kp))


def critical_damping_min_kd(m: float, kp: float, kc: float = 0.0) -> float:
    """Eq. 4.50: the least ``K_d`` [N·s/m] for a critically or over-damped loop.

    ``ζ = (K_c + K_d) / (2√(M K_p)) ≥ 1`` ⇔ ``K_d ≥ 2√(M K_p) − K_c``. ``m`` [kg], ``kp``
    [N/m], ``kc`` [N·s/m]. Dimensions: √(kg · kg/s²) = kg/s = N·s/m. (Printed correctly.)
    """
    _positive("m", m)
    _non_negative("kp", kp)
    return 2.0 * math.sqrt(m * kp) - kc


def resonance_max_kp(m: float, omega_r: float) -> float:
    """Eq. 4.51: the largest ``K_p`` [N/m] that keeps ``ω_n ≤ ω_r / 2``.

    ``ω_n = √(K_p/M) ≤ 0.5 ω_r`` ⇔ ``K_p ≤ M ω_r² / 4``, with ``m`` [kg] and ``omega_r``
    [rad/s] the mechanism's lowest resonance. Dimensions: kg/s² = N/m. (Printed correctly.)
    """
    _positive("m", m)
    _non_negative("omega_r", omega_r)
    return 0.25 * m * omega_r * omega_r


def damping_case(m: float, kp: float, c: float, rel_tol: float = 1e-12) -> str:
    """The sign of ``(K_c + K_d)² − 4 M K_p`` (4.9): ``"under"``, ``"critical"`` or ``"over"``.

    ``"critical"`` when the discriminant is within ``rel_tol`` of ``c² + 4 M K_p``. ``m``
    [kg], ``kp`` [N/m], ``c = K_c + K_d`` [N·s/m].
    """
    _positive("m", m)
    _non_negative("kp", kp)
    _non_negative("c", c)
    disc = c * c - 4.0 * m * kp
    if abs(disc) <= rel_tol * (c * c + 4.0 * m * kp):
        return "critical"
    return "over" if disc > 0 else "under"


# --------------------------------------------------------------------------------------------
# 4.7–4.43: one interpreter interval, and the sums over intervals.


@dataclass(frozen=True)
class IntervalMap:
    """The loop over one interval ``Δt`` with ``X_d = X(NΔt)``, from ``V_N = Ẋ(NΔt)`` and ``F_s``:

    ``X((N+1)Δt) − X(NΔt) = g V_N + h F_s`` and ``V_{N+1} = φ V_N + ψ F_s``.

    ``g`` [s], ``phi`` [–], ``h`` [s²/kg = m/N], ``psi`` [s/kg = (m/s)/N]. Always
    ``ψ = g / M`` (the velocity under a unit force step is the displacement after a unit
    velocity, divided by M) and ``h = ∫₀^Δt ψ dt``.
    """

    g: float
    phi: float
    h: float
    psi: float


def interval_map(m: float, kp: float, c: float, dt: float) -> IntervalMap:
    """Eqs. 4.7–4.13, 4.19–4.20, 4.24–4.25, 4.28–4.30, 4.34–4.35, 4.41–4.42: one interval in closed form.

    Symbols: ``m`` = M [kg], ``kp`` = K_p [N/m], ``c`` = K_c + K_d [N·s/m], ``dt`` = Δt [s].

    Derivation. Laplace of 4.5 with the interval's initial ``X_0``, ``Ẋ_0`` (4.6–4.7):
    ``(MS² + cS + K_p) X = F_s/S + K_p X_d/S + (MS + c) X_0 + M Ẋ_0`` — the printed 4.7 drops
    the ``M`` on ``Ẋ_0`` (see CORRECTIONS; 4.9 has it). With ``X_d = X_0`` and ``y = X − X_0``:
    ``Y = (M V_0 + F_s/S) / (MS² + cS + K_p)`` (4.9, 4.27). Inverting, per case:

    * under-damped (4.10–4.13, 4.28–4.30): ``g = e^{−aΔt} sin(bΔt)/b``,
      ``φ = e^{−aΔt}(cos bΔt − (a/b) sin bΔt)`` (the printed 4.11/4.13 have ``1/(2ab)`` for
      ``a/b``), ``h = [1 − e^{−aΔt}(cos bΔt + (a/b) sin bΔt)]/K_p``, ``ψ = e^{−aΔt} sin(bΔt)/(Mb)``;
    * over-damped with ``λ₁ = a − b*``, ``λ₂ = a + b*`` (4.19–4.20, 4.34–4.35):
      ``g = (e^{−λ₁Δt} − e^{−λ₂Δt})/(2b*)``, ``φ = (λ₂e^{−λ₂Δt} − λ₁e^{−λ₁Δt})/(2b*)``,
      ``h = [(1 − e^{−λ₁Δt})/λ₁ − (1 − e^{−λ₂Δt})/λ₂]/(2Mb*)``, ``ψ = g/M`` (the printed
      4.19 and 4.34 garble the exponents); ``λ₁`` is computed as ``K_p/(M λ₂)`` so that
      ``K_p → 0`` (4.21–4.22, 4.36) is exact;
    * critical (4.24–4.25, 4.41–4.42): ``g = Δt e^{−aΔt}``, ``φ = (1 − aΔt)e^{−aΔt}``,
      ``h = [1 − (1 + aΔt)e^{−aΔt}]/(M a²)``, ``ψ = Δt e^{−aΔt}/M``.

    Dimensions: ``a``, ``b``, ``b*``, ``λ`` are 1/s, so every exponent and ``a/b`` is a pure
    number, ``g`` is s and ``ψ`` is s/kg (m/s per N).
    """
    _positive("m", m)
    _non_negative("kp", kp)
    _non_negative("c", c)
    _positive("dt", dt)
    a = c / (2.0 * m)
    disc = c * c - 4.0 * m * kp
    root = math.sqrt(abs(disc)) / (2.0 * m)
    if root * dt < _CRITICAL_BDT:
        x = a * dt
        e = math.exp(-x)
        g = dt * e
        phi = (1.0 - x) * e
        # h = Δt² [1 − (1 + x) e^{−x}] / x², with its series where x is small.
        if x < 1e-3:
            ratio = 0.5 - x / 3.0 + x * x / 8.0 - x**3 / 30.0
        else:
            ratio = (-math.expm1(-x) - x * e) / (x * x)
        return IntervalMap(g=g, phi=phi, h=dt * dt * ratio / m, psi=g / m)
    if disc < 0.0:
        b = root
        e = math.exp(-a * dt)
        s, co = math.sin(b * dt), math.cos(b * dt)
        g = e * s / b
        phi = e * (co - (a / b) * s)
        h = (1.0 - e * (co + (a / b) * s)) / kp
        return IntervalMap(g=g, phi=phi, h=h, psi=g / m)
    bs = root
    lam2 = a + bs
    lam1 = kp / (m * lam2)  # = a − b*, without the cancellation
    e1, e2 = math.exp(-lam1 * dt), math.exp(-lam2 * dt)
    g = (e1 - e2) / (2.0 * bs)
    phi = (lam2 * e2 - lam1 * e1) / (2.0 * bs)

    def integral(lam: float) -> float:  # ∫₀^Δt e^{−λt} dt
        return dt if lam * dt < 1e-300 else -math.expm1(-lam * dt) / lam

    h = (integral(lam1) - integral(lam2)) / (2.0 * m * bs)
    return IntervalMap(g=g, phi=phi, h=h, psi=g / m)


def _geometric(phi: float, what: str) -> float:
    """1 / (1 − φ): the sum 1 + φ + φ² + … of 4.18, 4.32, 4.39, 4.43."""
    if not abs(phi) < 1.0:
        raise ValueError(f"{what}: the velocity ratio per interval is {phi:.6g}; |φ| ≥ 1, so the motion never dies out (no damping and √(K_p/M)·Δt a multiple of π, or no damping and no K_p)")
    return 1.0 / (1.0 - phi)


def _check_case(m: float, kp: float, c: float, want: str, fn: str) -> None:
    got = damping_case(m, kp, c)
    if got != want:
        raise ValueError(f"{fn}: (K_c + K_d)² − 4 M K_p gives the {got}-damped case, not {want}-damped")


def stopping_distance(v0: float, m: float, kp: float, kd: float, dt: float, kc: float = 0.0) -> float:
    """Eqs. 4.16–4.26 in general: distance [m] the loop moves after release at ``v0`` [m/s] with ``F_s = 0``.

    ``m`` [kg], ``kp`` [N/m], ``kd``, ``kc`` [N·s/m], ``dt`` = Δt [s]; any damping.

    Derivation (4.16–4.17): in zones I–II each interval starts with ``X_d = X`` and no
    force, so it moves ``ΔX_N = g V_N`` and ends with ``V_{N+1} = φ V_N``
    (:func:`interval_map`); ``S = Σ g V_N = g V_0 Σ φ^N = g V_0 / (1 − φ)`` for ``|φ| < 1``.
    It reduces to 4.18 (``K_c = K_d = 0``), 4.23 (``K_p = 0``) and is 4.26 at critical
    damping. Dimensions: s × m/s = m.
    """
    imap = interval_map(m, kp, kc + kd, dt)
    return imap.g * v0 * _geometric(imap.phi, "stopping_distance")


def stopping_distance_underdamped(v0: float, m: float, kp: float, dt: float, kd: float = 0.0, kc: float = 0.0) -> float:
    """Eq. 4.18 (and its general under-damped form, 4.12–4.13 summed): stopping distance [m].

    ``v0`` [m/s] the speed at release, ``m`` [kg], ``kp`` [N/m], ``dt`` = Δt [s], ``kd``,
    ``kc`` [N·s/m] with ``(K_c + K_d)² < 4 M K_p``.

    ``S = g V_0 / (1 − φ)`` with ``g = e^{−aΔt} sin(bΔt)/b`` (4.12) and the corrected
    ``φ = e^{−aΔt}(cos bΔt − (a/b) sin bΔt)`` (4.13). With ``K_c = K_d = 0`` (``a = 0``,
    ``b = ω = √(K_p/M)``, 4.14–4.15) this is the printed 4.18,
    ``S = (V_0/ω) sin(ωΔt) / (1 − cos ωΔt) = (V_0/ω) cot(ωΔt/2)``; for ``ωΔt ≪ 1`` it is
    ``2 M V_0 / (K_p Δt)``: the reset spring acts as a damper of ``K_p Δt / 2``. Valid for
    ``ωΔt`` not a multiple of π (the velocity keeps its sign only for ``ωΔt < π/2``).
    Dimensions: (m/s)/(1/s) = m.
    """
    _check_case(m, kp, kc + kd, "under", "stopping_distance_underdamped")
    return stopping_distance(v0, m, kp, kd, dt, kc)


def stopping_distance_overdamped(v0: float, m: float, kd: float, kc: float = 0.0, kp: float = 0.0, dt: float | None = None) -> float:
    """Eq. 4.23 (and its general over-damped form, 4.19–4.20 summed): stopping distance [m].

    ``v0`` [m/s], ``m`` [kg], ``kd``, ``kc`` [N·s/m], and optionally ``kp`` [N/m] with
    ``(K_c + K_d)² > 4 M K_p`` and then ``dt`` = Δt [s].

    With ``K_p = 0`` the loop is a pure damper (4.21–4.22: ``g = (M/c)(1 − e^{−cΔt/M})``,
    ``φ = e^{−cΔt/M}``) and the sum telescopes to the printed 4.23, ``S = M V_0 / (K_c + K_d)``,
    whatever Δt. With ``K_p > 0``: ``S = g V_0/(1 − φ)`` with the over-damped ``g``, ``φ``
    of :func:`interval_map`. Dimensions: kg·(m/s)/(kg/s) = m.
    """
    c = kc + kd
    if kp == 0.0:
        _positive("kc + kd", c)
        _positive("m", m)
        return m * v0 / c
    if dt is None:
        raise ValueError("stopping_distance_overdamped: give dt (Δt) when kp > 0")
    _check_case(m, kp, c, "over", "stopping_distance_overdamped")
    return stopping_distance(v0, m, kp, kd, dt, kc)


def stopping_distance_critical(v0: float, m: float, kd: float, dt: float, kc: float = 0.0) -> float:
    """Eq. 4.26: stopping distance [m] at critical damping, ``K_p = (K_c + K_d)² / 4M`` (implied).

    ``v0`` [m/s], ``m`` [kg], ``kd``, ``kc`` [N·s/m], ``dt`` = Δt [s]; ``a = (K_c + K_d)/2M``.

    From 4.24–4.25, ``g = Δt e^{−aΔt}``, ``φ = (1 − aΔt) e^{−aΔt}``, so
    ``S = V_0 Δt e^{−aΔt} / (1 − e^{−aΔt} + aΔt e^{−aΔt})`` (printed correctly). It is the
    common limit of the under- and over-damped forms as ``b, b* → 0``. Dimensions: m/s × s = m.
    """
    _positive("m", m)
    _positive("dt", dt)
    a = (kc + kd) / (2.0 * m)
    e = math.exp(-a * dt)
    return v0 * dt * e / _geometric_denominator(1.0 - e + a * dt * e, "stopping_distance_critical")


def _geometric_denominator(den: float, what: str) -> float:
    if not den > 0.0:
        raise ValueError(f"{what}: 1 − φ = {den:.6g}; with no damping the motion never dies out")
    return den


def steady_velocity(f: float, m: float, kp: float, kd: float, dt: float, kc: float = 0.0) -> float:
    """Eqs. 4.30–4.43 in general: the steady velocity ``V_f`` [m/s] at the interpreter's instants under a constant ``f`` [N].

    ``V_f = lim Ẋ(NΔt)``, starting from rest in zones I–II; ``m`` [kg], ``kp`` [N/m], ``kd``,
    ``kc`` [N·s/m], ``dt`` [s], any damping.

    Derivation (4.32, 4.39): each interval adds the force response ``ψ F`` to the decayed
    transient ``φ V_N``: ``V_{N+1} = φ V_N + ψ F``, so ``V_N = ψ F (1 − φ^N)/(1 − φ) →
    ψ F / (1 − φ)``. This is the speed sampled at ``NΔt`` (what 4.33 defines); the mean speed
    over an interval differs when ``K_p > 0``, see :func:`steady_mean_velocity`. Dimensions:
    s/kg × N = m/s.
    """
    imap = interval_map(m, kp, kc + kd, dt)
    return imap.psi * f * _geometric(imap.phi, "steady_velocity")


def steady_mean_velocity(f: float, m: float, kp: float, kd: float, dt: float, kc: float = 0.0) -> float:
    """The mean speed [m/s] in the periodic steady state under a constant ``f`` [N] (derived here, not printed).

    In the steady state every interval starts at ``V_f`` (:func:`steady_velocity`) and moves
    ``g V_f + h F`` (:func:`interval_map`), so the mean speed — the slope of the position
    trace — is ``(g V_f + h F)/Δt``. With ``K_c = K_d = 0`` it is exactly ``2F/(K_p Δt)``
    (``g ψ/(1 − cos) + h = (1 + cos ωΔt)/K_p + (1 − cos ωΔt)/K_p``): the reset spring is a
    damper of ``K_p Δt / 2`` [N·s/m]. With ``K_p = 0`` it equals ``V_f = F/c``.
    """
    imap = interval_map(m, kp, kc + kd, dt)
    vf = imap.psi * f * _geometric(imap.phi, "steady_mean_velocity")
    return (imap.g * vf + imap.h * f) / dt


def steady_velocity_underdamped(f: float, m: float, kp: float, dt: float, kd: float = 0.0, kc: float = 0.0) -> float:
    """Eq. 4.33 corrected (and the general under-damped 4.30 + 4.32): ``V_f`` [m/s] under a constant ``f`` [N].

    ``m`` [kg], ``kp`` [N/m], ``dt`` [s], ``kd``, ``kc`` [N·s/m] with ``(K_c + K_d)² < 4MK_p``.

    ``V_f = ψF/(1 − φ) = F e^{−aΔt} sin bΔt / (M b [1 − e^{−aΔt}(cos bΔt − (a/b) sin bΔt)])``.
    With ``K_c = K_d = 0`` (4.31–4.33): ``V_f = F/√(M K_p) · sin(ωΔt)/(1 − cos ωΔt)``, ``ω = √(K_p/M)``.
    The printed 4.31 and 4.33 have ``F_s/√(K_p/M)``, whose unit is N·s, not m/s: 4.30's
    ``F_s/(Mb)`` with ``b = √(K_p/M)`` is ``F_s/√(M K_p)`` (see CORRECTIONS).
    """
    _check_case(m, kp, kc + kd, "under", "steady_velocity_underdamped")
    return steady_velocity(f, m, kp, kd, dt, kc)


def steady_velocity_overdamped(f: float, m: float, kd: float, kc: float = 0.0, kp: float = 0.0, dt: float | None = None) -> float:
    """Eq. 4.40 (and the general over-damped 4.35 + 4.39): ``V_f`` [m/s] under a constant ``f`` [N].

    ``m`` [kg], ``kd``, ``kc`` [N·s/m]; optionally ``kp`` [N/m] with ``(K_c+K_d)² > 4MK_p``
    and then ``dt`` [s]. With ``K_p = 0`` (4.36–4.39): ``ψ = (1 − e^{−cΔt/M})/c``,
    ``φ = e^{−cΔt/M}``, so ``V_f = F_s / (K_c + K_d)`` (printed correctly), whatever Δt: a
    plain dashpot. Dimensions: N/(N·s/m) = m/s.
    """
    c = kc + kd
    if kp == 0.0:
        _positive("kc + kd", c)
        return f / c
    if dt is None:
        raise ValueError("steady_velocity_overdamped: give dt (Δt) when kp > 0")
    _check_case(m, kp, c, "over", "steady_velocity_overdamped")
    return steady_velocity(f, m, kp, kd, dt, kc)


def steady_velocity_critical(f: float, m: float, kd: float, dt: float, kc: float = 0.0) -> float:
    """Eq. 4.43: ``V_f`` [m/s] under a constant ``f`` [N] at critical damping (``K_p = (K_c+K_d)²/4M`` implied).

    From 4.42, ``ψ = Δt e^{−aΔt}/M`` and ``φ = (1 − aΔt)e^{−aΔt}``:
    ``V_f = (F_s/M) Δt e^{−aΔt} / (1 − e^{−aΔt} + aΔt e^{−aΔt})`` (printed correctly),
    ``a = (K_c + K_d)/2M``; ``m`` [kg], ``kd``, ``kc`` [N·s/m], ``dt`` [s]. Dimensions:
    N/kg × s = m/s.
    """
    _positive("m", m)
    _positive("dt", dt)
    a = (kc + kd) / (2.0 * m)
    e = math.exp(-a * dt)
    return f / m * dt * e / _geometric_denominator(1.0 - e + a * dt * e, "steady_velocity_critical")


# --------------------------------------------------------------------------------------------
# 4.44–4.46, 4.85: zone III.


def zone3_steady_error(f: float, kp: float) -> float:
    """Eqs. 4.44–4.46: the steady distance [m] past the boundary in zone III under a constant ``f`` [N].

    In zone III ``X_d = X_2`` is held, so the final-value theorem applies to 4.44:
    ``X_s = lim sX(S) = X_2 + F_s/K_p`` (4.45) and ``X_error = X_s − X_2 = F_s/K_p`` (4.46;
    the printed left side ``X_1 − X_2`` is a slip, see CORRECTIONS). ``kp`` [N/m] > 0.
    Dimensions: N/(N/m) = m. For the link: ``F L / (K K_p)`` [rad].
    """
    _positive("kp", kp)
    return f / kp


def zone3_error_bound_with_friction(f: float, kp: float, tau_f: float, lever: float = 1.0) -> float:
    """Eq. 4.85: ``e_ss ≤ (τ_f + F L) / K_p`` [rad], the largest steady error with Coulomb friction.

    ``f`` [N] at the tip of a lever ``lever`` = L [m], ``tau_f`` [N·m], ``kp`` [N·m/rad]
    (``K·K_p`` in the thesis's controller units). The link stops wherever the spring's
    torque ``K_p e`` is within ``τ_f`` of the load's ``F L``; the worst is approaching back
    from beyond, where friction helps the load: ``K_p e = F L + τ_f``.
    """
    _positive("kp", kp)
    return (tau_f + f * lever) / kp


# --------------------------------------------------------------------------------------------
# 4.52–4.65: modified damping control.


def desired_velocity(f_s: float, k_f: float) -> float:
    """Eqs. 4.52 corrected and 4.62: the motion command ``Ẋ_d = K_f F_s`` [m/s].

    ``f_s`` [N] the sensed guiding force, ``k_f`` [m/(N·s)] the desired admittance; the
    thesis designs ``K_f = c/K_d`` (4.61–4.62) so that ``K_d K_f = c`` is dimensionless. The
    printed 4.52 has ``F_r`` (the actuator's output) for ``F_s``; the text before it and
    4.55's ``K_d K_f F_s`` term need ``F_s``.
    """
    return k_f * f_s


def zone3_force_gain(f_s: float, x: float, kd: float, c: float) -> float:
    """The second eq. 4.65 (the zone III rule of 4.1.2.1 (ii)): ``K_f`` [m/(N·s)].

    ``K_f = −1/K_d`` when ``F_s X ≥ 0`` (pushing outward: ``1 + K_d K_f = 0`` cancels the
    steady error of 4.65), ``K_f = c/K_d`` when ``F_s X < 0`` (pulling back in, easily).
    ``f_s`` [N], ``x`` [m] measured from the constraint's centre, ``kd`` [N·s/m] > 0, ``c``
    the zone I–II constant of 4.61. (4.1.2.1 prints ``F_r X``; the rule is on ``F_s``.)
    """
    _positive("kd", kd)
    return -1.0 / kd if f_s * x >= 0.0 else c / kd


def steady_velocity_modified_damping(f: float, m: float, kp: float, kd: float, kf: float, dt: float, kc: float = 0.0) -> float:
    """Eqs. 4.55–4.60: ``V_f`` [m/s] under modified damping control in zones I–II.

    ``f`` = F_s [N], ``m`` [kg], ``kp`` [N/m], ``kd``, ``kc`` [N·s/m], ``kf`` = K_f
    [m/(N·s)], ``dt`` [s]. The law 4.54 with ``Ẋ_d = K_f F_s`` adds ``K_d K_f F_s`` to the
    force (4.55), so everything of :func:`steady_velocity` holds with ``(1 + K_d K_f) F_s``:
    ``V_f = (1 + K_d K_f) ψ F_s / (1 − φ)``. Under-damped (4.56, corrected): ``φ`` is
    ``e^{−aΔt}(cos bΔt − (a/b) sin bΔt)``, not the printed ``e^{−(a/2)Δt}(cos bΔt − (a/2b) sin bΔt)``;
    4.57 (``K_c = K_d = 0``) needs ``√(M K_p)`` like 4.33; 4.58 (over-damped), 4.59
    (``K_p = 0``: ``(1 + K_d K_f)F_s/(K_c + K_d)``) and 4.60 (critical) are printed correctly.
    """
    return (1.0 + kd * kf) * steady_velocity(f, m, kp, kd, dt, kc)


def zone3_steady_error_modified_damping(f: float, kp: float, kd: float, kf: float) -> float:
    """Eqs. 4.63–4.65: the zone III steady error [m] under modified damping, ``(1 + K_d K_f) F_s / K_p``.

    With ``X_d = X_2`` held and ``Ẋ_d = K_f F_s`` constant, 4.63's final value is
    ``X_s = X_2 + (1 + K_d K_f) F_s/K_p`` (4.64), so ``X_s − X_2 = (1 + K_d K_f) F_s/K_p``
    (4.65, printed correctly); zero for ``K_f = −1/K_d``. ``f`` [N], ``kp`` [N/m], ``kd``
    [N·s/m], ``kf`` [m/(N·s)]; ``K_d K_f`` is dimensionless, so the unit is m.
    """
    _positive("kp", kp)
    return (1.0 + kd * kf) * f / kp


# --------------------------------------------------------------------------------------------
# The interpreter's decision algorithm (4.1.1.1 (2), 4.1.2.1; not numbered).


def desired_position(x: float, x2: float) -> float:
    """The interpreter's rule every Δt (4.1.1.1 (2)): ``X_d(N) = X(N)`` in zones I–II, ``±X_2`` in zone III.

    ``x`` [m or rad] the position at ``NΔt``, ``x2`` > 0 the zone II/III boundary; the
    constraint is symmetric about 0 (zone III is ``|X| ≥ X_2``).
    """
    _positive("x2", x2)
    if abs(x) >= x2:
        return math.copysign(x2, x)
    return x


# --------------------------------------------------------------------------------------------
# 4.71–4.84: the one-link rig's identification.


def damped_frequency(j: float, b: float, kp: float, kd: float = 0.0) -> float:
    """Eqs. 4.76 and 4.83: ``ω_d = √((4 J K_p − (K_d + B)²) / 4J²)`` [rad/s] of the position loop.

    ``j`` = J [kg·m²], ``b`` = B [N·m·s/rad], ``kp`` = K K_p [N·m/rad], ``kd`` = K K_d
    [N·m·s/rad] (SI gains: see :func:`si_gain`). From 4.74 / 4.81,
    ``ω_d = ω_n √(1 − ξ²)`` with ``ω_n = √(K_p/J)`` (4.82) and ξ of 4.84. (Printed correctly;
    the text's "143 Hz and 151 Hz" are rad/s, see NOTES.)
    """
    _positive("j", j)
    under = 4.0 * j * kp - (kd + b) ** 2
    if under <= 0.0:
        raise ValueError("damped_frequency: the loop is not under-damped, it does not vibrate")
    return math.sqrt(under / (4.0 * j * j))


def pd_damping_ratio(j: float, b: float, kp: float, kd: float = 0.0) -> float:
    """Eqs. 4.75 and 4.84: ``ξ = (K_d + B) / (2√(J K_p))`` of the position loop (SI gains as in :func:`damped_frequency`)."""
    _positive("j", j)
    _positive("kp", kp)
    return (kd + b) / (2.0 * math.sqrt(j * kp))


def step_response_coulomb(t: float, theta_d: float, j: float, b: float, kp: float, tau_f: float, kd: float = 0.0) -> float:
    """Eq. 4.78 corrected: θ(t) [rad] of the PD loop after a step ``theta_d`` from rest, during the first half cycle.

    ``J θ̈ + (B + K_d) θ̇ + K_p θ = K_p θ_d − τ_f`` while ``θ̇ > 0`` (4.72, and 4.81 with the
    friction's sign mended), ``0 ≤ t ≤ π/ω_d``; ``j`` [kg·m²], ``b`` [N·m·s/rad], ``kp``
    [N·m/rad], ``kd`` [N·m·s/rad], ``tau_f`` [N·m]. With ``A = θ_d − τ_f/K_p``:
    ``θ = A − A e^{−ξω_n t} sin(ω_d t + φ)/√(1 − ξ²)`` and ``φ = tan⁻¹(√(1 − ξ²)/ξ) = cos⁻¹ ξ``
    (θ(0) = 0 needs ``sin φ = √(1 − ξ²)``; the printed 4.78 has ``tan⁻¹(ξ/√(1 − ξ²))``).
    Assumes the step breaks away (``K_p θ_d > τ_s``).
    """
    xi = pd_damping_ratio(j, b, kp, kd)
    if not xi < 1.0:
        raise ValueError("step_response_coulomb: the loop must be under-damped (ξ < 1)")
    wn = math.sqrt(kp / j)
    wd = wn * math.sqrt(1.0 - xi * xi)
    if not 0.0 <= t <= math.pi / wd * (1.0 + 1e-12):
        raise ValueError(f"step_response_coulomb: t = {t} is outside the first half cycle [0, π/ω_d = {math.pi / wd:.6g}]")
    amp = theta_d - tau_f / kp
    phi = math.acos(xi)
    return amp - amp * math.exp(-xi * wn * t) * math.sin(wd * t + phi) / math.sqrt(1.0 - xi * xi)


def step_overshoot_coulomb(theta_d: float, j: float, b: float, kp: float, tau_f: float, kd: float = 0.0) -> float:
    """Eq. 4.79: the overshoot ``θ(π/ω_d) − θ_d`` [rad] (≤ 0: none) of the step of :func:`step_response_coulomb`.

    At ``t = π/ω_d``, ``sin(π + φ) = −√(1 − ξ²)``, so ``θ = A (1 + e^{−ξπ/√(1−ξ²)})`` and
    ``θ − θ_d = (θ_d − τ_f/K_p) e^{−ξπ/√(1−ξ²)} − τ_f/K_p`` (printed correctly; ``K_p`` here is
    the SI ``K K_p``).
    """
    xi = pd_damping_ratio(j, b, kp, kd)
    if not xi < 1.0:
        raise ValueError("step_overshoot_coulomb: the loop must be under-damped (ξ < 1)")
    return (theta_d - tau_f / kp) * math.exp(-xi * math.pi / math.sqrt(1.0 - xi * xi)) - tau_f / kp


# --------------------------------------------------------------------------------------------
# Bookkeeping.


def _positive(name: str, v: float) -> None:
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} = {v}: must be a positive number")


def _non_negative(name: str, v: float) -> None:
    if not (math.isfinite(v) and v >= 0.0):
        raise ValueError(f"{name} = {v}: must be zero or positive")


#: The function implementing each equation (several equations share one function).
EQUATIONS: dict[str, Callable[..., object]] = {
    "4.2": cutting_force,
    "4.7": interval_map,
    "4.9": interval_map,
    "4.10": interval_map,
    "4.11": interval_map,
    "4.12": interval_map,
    "4.13": interval_map,
    "4.16": stopping_distance,
    "4.18": stopping_distance_underdamped,
    "4.19": interval_map,
    "4.20": interval_map,
    "4.23": stopping_distance_overdamped,
    "4.24": interval_map,
    "4.25": interval_map,
    "4.26": stopping_distance_critical,
    "4.28": interval_map,
    "4.29": interval_map,
    "4.30": interval_map,
    "4.31": steady_velocity_underdamped,
    "4.32": steady_velocity,
    "4.33": steady_velocity_underdamped,
    "4.34": interval_map,
    "4.35": interval_map,
    "4.39": steady_velocity,
    "4.40": steady_velocity_overdamped,
    "4.41": interval_map,
    "4.42": interval_map,
    "4.43": steady_velocity_critical,
    "4.46": zone3_steady_error,
    "4.48": damping_ratio,
    "4.49": natural_frequency,
    "4.50": critical_damping_min_kd,
    "4.51": resonance_max_kp,
    "4.52": desired_velocity,
    "4.55": steady_velocity_modified_damping,
    "4.56": steady_velocity_modified_damping,
    "4.57": steady_velocity_modified_damping,
    "4.58": steady_velocity_modified_damping,
    "4.59": steady_velocity_modified_damping,
    "4.60": steady_velocity_modified_damping,
    "4.62": desired_velocity,
    "4.65": zone3_steady_error_modified_damping,
    "4.71": si_gain,
    "4.76": damped_frequency,
    "4.78": step_response_coulomb,
    "4.79": step_overshoot_coulomb,
    "4.81": step_response_coulomb,
    "4.83": damped_frequency,
    "4.84": pd_damping_ratio,
    "4.85": zone3_error_bound_with_friction,
}

#: Printed forms that are wrong, the forms implemented, and how we know.
CORRECTIONS: list[dict[str, str]] = [
    {
        "eq": "4.7",
        "printed": "X(S) = … + {[MS + (K_c + K_d)]X_0 + Ẋ_0} / (MS² + (K_c + K_d)S + K_p)",
        "corrected": "X(S) = … + {[MS + (K_c + K_d)]X_0 + M Ẋ_0} / (MS² + (K_c + K_d)S + K_p)",
        "how": "Laplace of MẌ is M(S²X − SX_0 − Ẋ_0); M Ẋ_0 has the unit of the other numerator terms "
        "(kg·m/s), Ẋ_0 alone does not; 4.9 (M V_0) follows only from the corrected form. 4.55 repeats the slip.",
    },
    {
        "eq": "4.11",
        "printed": "Ẋ(t) = V_0 e^{−at} (cos bt − (1/(2ab)) sin bt)",
        "corrected": "Ẋ(t) = V_0 e^{−at} (cos bt − (a/b) sin bt)",
        "how": "the derivative of 4.10, (V_0/b)(−a e^{−at} sin bt + b e^{−at} cos bt); 1/(2ab) has the unit s², "
        "a/b is a pure number; only a/b gives the critical limit 4.25 as b → 0 and matches an ODE solution (test).",
    },
    {
        "eq": "4.13",
        "printed": "Ẋ(Δt)/V_0 = e^{−aΔt} (cos bΔt − (1/(2ab)) sin bΔt)",
        "corrected": "Ẋ(Δt)/V_0 = e^{−aΔt} (cos bΔt − (a/b) sin bΔt)",
        "how": "4.11 at t = Δt (same slip); the stopping distance with the printed ratio misses an ODE solution by far (test).",
    },
    {
        "eq": "4.19",
        "printed": "X(t) = X_0 + (V_0/2b*) [e^{−a−b*t} − e^{−(a+b*)t}]",
        "corrected": "X(t) = X_0 + (V_0/2b*) [e^{−(a−b*)t} − e^{−(a+b*)t}]",
        "how": "the roots of MS² + (K_c + K_d)S + K_p are −(a ∓ b*); e^{−a} of a quantity in 1/s is meaningless; "
        "X(0) = X_0 and the printed (correct) 4.20 is the derivative only of the corrected form.",
    },
    {
        "eq": "4.31",
        "printed": "(ΔẊ)_F = F_s / √(K_p/M) · sin(√(K_p/M) Δt)",
        "corrected": "(ΔẊ)_F = F_s / √(M K_p) · sin(√(K_p/M) Δt)",
        "how": "4.30 is F_s/(M b) e^{−aΔt} sin bΔt; with a = 0, b = √(K_p/M), M b = √(M K_p). The printed form has the "
        "unit N·s, not m/s; it agrees with the ODE only for M = 1 kg (test: dimensional scaling).",
    },
    {
        "eq": "4.33",
        "printed": "V_f = F_s / √(K_p/M) · sin(√(K_p/M)Δt) / [1 − cos(√(K_p/M)Δt)]",
        "corrected": "V_f = F_s / √(M K_p) · sin(√(K_p/M)Δt) / [1 − cos(√(K_p/M)Δt)]",
        "how": "4.31 corrected summed by 4.32; N/√(kg²/s²) = m/s; a split-rate ODE solution agrees within 1e-6 (test).",
    },
    {
        "eq": "4.34",
        "printed": "X(t) = X_0 + (F_s/M) [M/K_p − e^{−a−b*t}/(2b*(a−b*)) + e^{−a+b*t}/(2b*(a+b*))]",
        "corrected": "X(t) = X_0 + (F_s/M) [M/K_p − e^{−(a−b*)t}/(2b*(a−b*)) + e^{−(a+b*)t}/(2b*(a+b*))]",
        "how": "partial fractions of F_s/(S · M(S + a − b*)(S + a + b*)); X(0) = X_0 and the printed (correct) 4.35 is its derivative only with these exponents.",
    },
    {
        "eq": "4.46",
        "printed": "X_error = X_1 − X_2 = F_s/K_p",
        "corrected": "X_error = X_s − X_2 = F_s/K_p",
        "how": "4.45 gives X_s − X_2; X_1 is the zone I/II boundary, unrelated to the load; 4.65 prints X_s − X_2.",
    },
    {
        "eq": "4.52",
        "printed": "Ẋ_d = K_f F_r",
        "corrected": "Ẋ_d = K_f F_s",
        "how": "the sentence before defines the guiding force as F_s; 4.55's K_d K_f F_s term and 4.62 need F_s "
        "(F_r is the actuator's output, which depends on Ẋ_d). 4.1.2.1's 'F_r X ≥ 0' is the same slip.",
    },
    {
        "eq": "4.56",
        "printed": "V_f = (1 + K_dK_f)F_s e^{−aΔt} sin bΔt / (M b [1 − e^{−(a/2)Δt}(cos bΔt − (a/2b) sin bΔt)])",
        "corrected": "V_f = (1 + K_dK_f)F_s e^{−aΔt} sin bΔt / (M b [1 − e^{−aΔt}(cos bΔt − (a/b) sin bΔt)])",
        "how": "V_f = ψF/(1 − φ) with φ the velocity ratio of 4.13 (corrected) and a = (K_c + K_d)/2M as stated; the "
        "printed denominator halves a twice; an ODE solution of the modified-damping loop agrees only with the corrected one (test).",
    },
    {
        "eq": "4.57",
        "printed": "V_f = F_s / √(K_p/M) · sin(√(K_p/M)Δt) / [1 − cos(√(K_p/M)Δt)]",
        "corrected": "V_f = F_s / √(M K_p) · sin(√(K_p/M)Δt) / [1 − cos(√(K_p/M)Δt)]",
        "how": "4.56 with K_c = K_d = 0 (so 1 + K_dK_f = 1): the same missing M as 4.33.",
    },
    {
        "eq": "4.78",
        "printed": "φ = tan⁻¹(ξ / √(1 − ξ²))",
        "corrected": "φ = tan⁻¹(√(1 − ξ²) / ξ) = cos⁻¹ ξ",
        "how": "θ(0) = 0 (4.77) needs sin φ = √(1 − ξ²); the printed φ = sin⁻¹ ξ gives θ(0) = A(1 − ξ/√(1 − ξ²)) ≠ 0; the corrected form matches an ODE solution with Coulomb friction (test).",
    },
    {
        "eq": "4.81",
        "printed": "Jθ̈ + (B + KK_d)θ̇ + KK_pθ = KK_pθ_d + τ_f sgn(θ̇)",
        "corrected": "Jθ̈ + (B + KK_d)θ̇ + KK_pθ = KK_pθ_d − τ_f sgn(θ̇)",
        "how": "friction opposes the motion: 4.67 has +τ_f sgn θ̇ on the load side, and 4.72–4.73 have −τ_f for θ̇ > 0; 4.79 (used with this loop in 4.2.1.2) is derived with −τ_f.",
    },
]

#: Findings about the chapter's numbers and units that are not equation forms.
NOTES: list[dict[str, str]] = [
    {
        "where": "4.80",
        "note": "T is the joint torque in N·m (J in kg·m², B in N·m·s/rad, τ_f in N·m as the text says), not DAC units. "
        "With K = 0.135 N·m per unit multiplying the gains, the chapter's numbers agree: ξ = 0.67 needs K_d ≈ 21 units "
        "(text: 23; in DAC units it would be 11), ω_d at K_p = 4000 is 148 rad/s (text: 143; DAC units: 415 rad/s), "
        "20 N at the tip gives 2.4/540 = 0.0044 rad (text: 0.0045) and τ_s/L = 3.4 N (text: about 3.5 N).",
    },
    {
        "where": "4.2.1.1 (II)",
        "note": "'ω_d is about 143 Hz and 151 Hz' are rad/s: in Hz, 4.76 would make J about 35 times smaller than 0.023 kg·m². The two "
        "values are not exactly consistent with one (J, B) pair (4.76 then needs B² < 0); the model gives 148 and 167 rad/s.",
    },
    {
        "where": "4.2.2",
        "note": "'the sampling times of the inner and outer loop were 2.0 ms and 0.21 ms' are swapped: the inner (DSP) loop "
        "is the fast one (0.21 ms) and the interpreter's Δt is 2.0 ms (split rate, 4.1.1; chapter 7: Ts2 ≈ 0.63 ms < Ts1).",
    },
    {
        "where": "4.23",
        "note": "the second line's sum carries an extra V_0 (M V_0/(K_c + K_d)(1 − e^{…}) Ẋ(nΔt)); the third line drops it and the result S = M V_0/(K_c + K_d) is right.",
    },
    {
        "where": "4.2.3",
        "note": "the constants c = 0.15, 0.05, −0.005 cannot be the dimensionless K_dK_f of 4.61 (c = −0.005 would leave "
        "99.5 % of the zone III error of 4.65, the text reports 0.001 rad against 0.0045 rad). They fit F_s read in "
        "gram-weight and K_dK_fF_s added in DAC units: 1 + c·(0.135/0.00981)/L = 1 + 114.7c, i.e. 0.43 for c = −0.005 "
        "(0.0019 rad without friction, ≈ 0.0013 rad with τ_f helping) and 18× force amplification in zone I. An inference.",
    },
]
