"""Stability of the sampled inner loop: a pure-Python (numpy) reference of ``knee-stability``.

The Rust crate ``rust/stability`` (``knee_stability``) is the implementation the command line
will use once the binding exposes it; this module builds the same discrete closed loop with
numpy, for cross-checking it and for tests. The model (SI units):

One joint ``M θ̈ + B θ̇ = τ`` (M in kg·m², B in N·m·s/rad), a PD law sampled every ``Ts2``
(s) with gains ``K_p`` (N·m/rad) and ``K_d`` (N·m·s/rad)::

    v_k = (θ_k − θ_{k−1}) / Ts2            backward difference of the sampled position
    w_k = w_{k−1} + α (v_k − w_{k−1})      optional low-pass, α = 1 − exp(−2π f_c Ts2)
                                           (knee-dsp's filter); else w_k = v_k
    τ_k = −K_p θ_k − K_d w_k               regulation about θ_d = 0
    u(t) = τ_{k−d}, kTs2 ≤ t < (k+1)Ts2    zero-order hold, d samples of computation delay
                                           (d = 1: a DSP writes the torque at the next tick)

The plant is discretised exactly (:func:`zoh`): with ``a = B/M``, ``A = [[0, 1], [0, −a]]``
has ``A² = −aA``, so ``e^{AT} = I + A(1 − e^{−aT})/a``, and the held torque enters through
``Γ = [(aT − 1 + e^{−aT})/(a²M), (1 − e^{−aT})/(aM)]``; B = 0 is the limit
``Φ = [[1, T], [0, 1]]``, ``Γ = [T²/2M, T/M]``. The loop is then ``z_{k+1} = A_cl z_k`` on
``z_k = [θ_k, θ̇_k, θ_{k−1}, (w_{k−1}), q_0 … q_{d−1}]`` (q_i: the torques already computed,
applied over the next d samples), stable iff the spectral radius of ``A_cl`` is below 1.
:func:`simulate` runs the same loop in the time domain (RK4 of the continuous plant with the
torque held, the law step by step), independently of ``A_cl``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

MAX_DELAY_SAMPLES = 64


class StabilityError(ValueError):
    """A parameter is out of its domain; the message names it."""


@dataclass(frozen=True)
class LoopParams:
    """One joint and its sampled PD law (SI units)."""

    inertia: float  # M, kg·m²
    viscous: float  # B, N·m·s/rad
    kp: float  # K_p, N·m/rad
    kd: float  # K_d, N·m·s/rad
    ts2: float  # Ts2, s
    delay_samples: int = 1  # d; 1 as a DSP
    velocity_filter_hz: float | None = None  # f_c; None: the raw backward difference

    def validate(self) -> None:
        for name, positive in (("inertia", True), ("viscous", False), ("kp", False), ("kd", False), ("ts2", True)):
            _check(name, getattr(self, name), positive)
        if self.velocity_filter_hz is not None:
            _check("velocity_filter_hz", self.velocity_filter_hz, True)
        d = self.delay_samples
        if isinstance(d, bool) or not isinstance(d, int) or not 0 <= d <= MAX_DELAY_SAMPLES:
            raise StabilityError(f"delay_samples = {d!r}: must be a whole number from 0 to {MAX_DELAY_SAMPLES}")

    @property
    def filter_alpha(self) -> float | None:
        if self.velocity_filter_hz is None:
            return None
        return -math.expm1(-2 * math.pi * self.velocity_filter_hz * self.ts2)

    @property
    def state_len(self) -> int:
        return 3 + (self.velocity_filter_hz is not None) + self.delay_samples


def _check(name: str, v: object, positive: bool) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise StabilityError(f"{name} = {v!r}: must be a finite number")
    if positive and v <= 0:
        raise StabilityError(f"{name} = {v}: must be positive")
    if not positive and v < 0:
        raise StabilityError(f"{name} = {v}: must be zero or positive")


def _phi1(x: float) -> float:
    """(1 − e^{−x})/x, limit 1 at 0."""
    return 1.0 if x == 0 else -math.expm1(-x) / x


def _phi2(x: float) -> float:
    """(x − 1 + e^{−x})/x², limit 1/2 at 0 (Taylor series below 0.01, against cancellation)."""
    if abs(x) < 1e-2:
        return 0.5 - x / 6 + x**2 / 24 - x**3 / 120 + x**4 / 720 - x**5 / 5040
    return (x + math.expm1(-x)) / (x * x)


def zoh(inertia: float, viscous: float, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """(Φ, Γ) of ``x_{k+1} = Φ x_k + Γ τ_k`` for ``M θ̈ + B θ̇ = τ`` over ``ts`` s, x = [θ, θ̇]."""
    x = viscous / inertia * ts
    p1 = _phi1(x)
    phi = np.array([[1.0, ts * p1], [0.0, math.exp(-x)]])
    gamma = np.array([ts * ts / inertia * _phi2(x), ts / inertia * p1])
    return phi, gamma


def closed_loop_matrix(p: LoopParams) -> np.ndarray:
    """``A_cl`` with ``z_{k+1} = A_cl z_k`` (state order in the module docstring)."""
    p.validate()
    n, d = p.state_len, p.delay_samples
    phi, gamma = zoh(p.inertia, p.viscous, p.ts2)
    th, om, prev = 0, 1, 2
    filt = 3 if p.velocity_filter_hz is not None else None
    q0 = 3 + (filt is not None)
    w = np.zeros(n)  # w_k over z_k
    alpha = p.filter_alpha
    if filt is not None and alpha is not None:
        w[th], w[prev], w[filt] = alpha / p.ts2, -alpha / p.ts2, 1.0 - alpha
    else:
        w[th], w[prev] = 1.0 / p.ts2, -1.0 / p.ts2
    tau = -p.kd * w
    tau[th] -= p.kp
    u = tau.copy() if d == 0 else np.eye(n)[q0]
    a = np.zeros((n, n))
    a[th] = gamma[0] * u
    a[om] = gamma[1] * u
    a[th, th] += phi[0, 0]
    a[th, om] += phi[0, 1]
    a[om, om] += phi[1, 1]
    a[prev, th] = 1.0
    if filt is not None:
        a[filt] = w
    if d > 0:
        for i in range(d - 1):
            a[q0 + i, q0 + i + 1] = 1.0
        a[q0 + d - 1] = tau
    return a


def eigenvalues(p: LoopParams) -> np.ndarray:
    return np.linalg.eigvals(closed_loop_matrix(p))


def spectral_radius(p: LoopParams) -> float:
    return float(np.max(np.abs(eigenvalues(p))))


def is_stable(p: LoopParams) -> bool:
    return spectral_radius(p) < 1.0


def stability_map(
    inertia: float,
    viscous: float,
    ts2_values: Sequence[float],
    kp_values: Sequence[float],
    kd_values: Sequence[float],
    delay_samples: int = 1,
    velocity_filter_hz: float | None = None,
) -> np.ndarray:
    """Spectral radius over the grid, shape ``(len(ts2), len(kp), len(kd))`` — the same as
    ``knee_stability::map`` (which has ``delay_samples = 1`` and no filter)."""
    out = np.empty((len(ts2_values), len(kp_values), len(kd_values)))
    for i, ts2 in enumerate(ts2_values):
        for j, kp in enumerate(kp_values):
            for k, kd in enumerate(kd_values):
                out[i, j, k] = spectral_radius(LoopParams(inertia, viscous, float(kp), float(kd), float(ts2), delay_samples, velocity_filter_hz))
    return out


def max_stable_ts2(p: LoopParams, ts2_max: float, steps: int = 200) -> float | None:
    """The longest Ts2 ≤ ``ts2_max`` below which the loop is stable (scan, then bisection);
    None if stable at every scanned point. ``p.ts2`` is ignored."""

    def stable(t: float) -> bool:
        return is_stable(replace(p, ts2=t))

    steps = max(steps, 2)
    lo = ts2_max / steps
    if not stable(lo):
        raise StabilityError(f"unstable already at ts2 = {lo}; scan with more steps")
    for i in range(2, steps + 1):
        hi = ts2_max * i / steps
        if not stable(hi):
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if stable(mid) else (lo, mid)
            return lo
        lo = hi
    return None


@dataclass
class Trajectory:
    #: ln ‖z_k‖ for k = 0 … samples (the state is renormalised every sample; the loop is linear).
    log_norm: np.ndarray

    def growth_per_sample(self) -> float:
        """Growth factor per sample: the least-squares slope of ln ‖z_k‖ over the last half
        (≈ the spectral radius once the dominant mode leads; the fit averages out the wobble
        of a complex pair's norm, which end points alone would not)."""
        n = len(self.log_norm) - 1
        k = np.arange(n // 2, n + 1, dtype=float)
        y = self.log_norm[n // 2 :]
        kc = k - k.mean()
        return math.exp(float(np.dot(kc, y - y.mean()) / np.dot(kc, kc)))

    def final_ratio(self) -> float:
        """‖z_N‖ / ‖z_0‖ (inf beyond the float range)."""
        x = float(self.log_norm[-1] - self.log_norm[0])
        return math.inf if x > 709.0 else math.exp(x)


def simulate(p: LoopParams, z0: Sequence[float], samples: int = 2000, substeps: int = 20) -> Trajectory:
    """The sampled loop in the time domain from the state ``z0`` (order as :func:`closed_loop_matrix`):
    the continuous plant by RK4 with ``substeps`` steps per period and the torque held, the
    difference, filter and delay queue step by step — not through ``A_cl``."""
    p.validate()
    z0 = [float(v) for v in z0]
    if len(z0) != p.state_len or not all(math.isfinite(v) for v in z0) or not any(z0):
        raise StabilityError(f"z0: give {p.state_len} finite values, not all zero")
    alpha = p.filter_alpha
    filt = alpha is not None
    theta, omega, theta_prev = z0[0], z0[1], z0[2]
    w_prev = z0[3] if filt else 0.0
    queue = list(z0[3 + filt :])
    m, b, t = p.inertia, p.viscous, p.ts2
    h = t / max(substeps, 1)

    def acc(om: float, tau: float) -> float:
        return (tau - b * om) / m

    def norm() -> float:
        return math.sqrt(theta**2 + omega**2 + theta_prev**2 + w_prev**2 + sum(q * q for q in queue))

    log_norm = np.empty(samples + 1)
    log_norm[0] = math.log(norm())
    log_scale = 0.0
    for k in range(samples):
        v = (theta - theta_prev) / t
        w = w_prev + alpha * (v - w_prev) if alpha is not None else v
        tau = -p.kp * theta - p.kd * w
        queue.append(tau)
        u = queue.pop(0)
        theta_prev, w_prev = theta, w
        for _ in range(max(substeps, 1)):
            x, y = theta, omega
            k1x, k1v = y, acc(y, u)
            k2x, k2v = y + 0.5 * h * k1v, acc(y + 0.5 * h * k1v, u)
            k3x, k3v = y + 0.5 * h * k2v, acc(y + 0.5 * h * k2v, u)
            k4x, k4v = y + h * k3v, acc(y + h * k3v, u)
            theta = x + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
            omega = y + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        n = norm()
        if not (math.isfinite(n) and n > 0):
            raise StabilityError(f"the state norm became {n}")
        log_scale += math.log(n)
        theta, omega, theta_prev, w_prev = theta / n, omega / n, theta_prev / n, w_prev / n
        queue = [q / n for q in queue]
        log_norm[k + 1] = log_scale
    return Trajectory(log_norm)
