"""The coupled arm's analysis (knee_stability::coupled through the binding) checked three ways,
over random gains (joint-space or Cartesian ``Jᵀ K J``), configurations and samplings:

- against a simulation of the linearised sampled loop written here from the physics (the exact
  ZOH of ``M q̈ + B q̇ = u`` by scipy's expm, the law, the filter and the delay step by step),
  independent of the Rust state layout: its growth per sample is ρ;
- against the nonlinear two-link lockstep (the shipped rig with its joints' Coulomb friction and
  stiction off, the zone logic held by a constant command): the two agree on growth or decay;
- the modes of eig(M): equal gains on both joints split the loop into the per-joint model at
  eig(M)'s inertias.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as hs
from scipy.linalg import expm

from knee_ctl import _native
from knee_ctl.arm.dynamics import ArmDynamics
from knee_ctl.arm.rig_model import decode_rig
from knee_ctl.control import coupled_stability as sc
from knee_ctl.thesis import held

RIG = decode_rig(_native.parse_rig(held.frictionless_arm_toml()))
ARM = ArmDynamics.from_rig(RIG)


def _filter(ts2: float, on: bool) -> float | None:
    """The reproductions' velocity filter: 150 Hz, at most 0.4 of the inner rate."""
    return min(150.0, 0.4 / ts2) if on else None


def _gains(theta1: float, theta2: float, cartesian: bool, kp: float, kd: float, skew: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint-space (K_p, K_d on joint 1, scaled by `skew` on joint 2) or Cartesian gains of the
    same order at the joints (K = k/|J|², the y axis scaled by `skew`), as 2×2 joint matrices."""
    if not cartesian:
        return np.diag([kp, kp * skew]), np.diag([kd, kd * skew])
    q = np.array([theta1, theta2, 0.0])
    j2 = float(np.sum(sc.cartesian_gains(RIG, q, np.eye(2)).diagonal())) / 2
    k_xy = np.diag([1.0, skew]) / j2
    return sc.cartesian_gains(RIG, q, kp * k_xy), sc.cartesian_gains(RIG, q, kd * k_xy)


def _linear_growth(mass: np.ndarray, kp: np.ndarray, kd: np.ndarray, ts2: float, delay: int, fc: float | None, samples: int = 2500) -> float:
    """The growth per sample of the linearised loop, simulated: ``M q̈ = u`` with u held over
    each sample (exact, the augmented matrix's exponential), v the one-sample difference, w its
    first-order filter (α = 1 − e^{−2π f_c Ts2}), τ = −K_p q − K_d w applied `delay` samples
    later; from q = (1, −0.7) mrad at rest, renormalised each sample, the slope of log‖x‖ over
    the second half."""
    n = len(mass)
    aug = np.zeros((3 * n, 3 * n))
    aug[:n, n : 2 * n] = np.eye(n)
    aug[n : 2 * n, 2 * n :] = np.linalg.inv(mass)
    e = expm(aug * ts2)
    phi, gamma = e[: 2 * n, : 2 * n], e[: 2 * n, 2 * n :]
    alpha = 1.0 - math.exp(-2 * math.pi * fc * ts2) if fc else 1.0
    x = np.concatenate([[1e-3, -0.7e-3], np.zeros(n)])
    prev, w = x[:n].copy(), np.zeros(n)
    queue = [np.zeros(n) for _ in range(delay)]
    logs, scale = [], 0.0
    for _ in range(samples):
        q = x[:n]
        w = w + alpha * ((q - prev) / ts2 - w)
        prev = q.copy()
        queue.append(-kp @ q - kd @ w)
        u = queue.pop(0)
        x = phi @ x + gamma @ u
        norm = math.sqrt(float(x @ x + prev @ prev + w @ w + sum(float(t @ t) for t in queue)))
        scale += math.log(norm)
        x, prev, w, queue = x / norm, prev / norm, w / norm, [t / norm for t in queue]
        logs.append(scale)
    half = np.asarray(logs[samples // 2 :])
    return float(math.exp(np.polyfit(np.arange(len(half)), half, 1)[0]))


@pytest.mark.slow
@settings(max_examples=40)
@given(
    theta1=hs.floats(-1.0, 1.0),
    theta2=hs.floats(0.15, math.pi - 0.15),
    ts2=hs.floats(3e-4, 3e-3),
    a=hs.floats(0.05, 3.0),
    b=hs.floats(0.01, 1.0),
    skew=hs.floats(0.3, 3.0),
    cartesian=hs.booleans(),
    delay=hs.sampled_from([0, 1]),
    filtered=hs.booleans(),
)
def test_the_radius_is_the_growth_of_the_linearised_loop(theta1, theta2, ts2, a, b, skew, cartesian, delay, filtered):
    # Gains straddling ρ = 1: K_d Ts2 / M_min from 0.05 to 3, K_p Ts2 / K_d from 0.01 to 1.
    mass = sc.mass_matrices(ARM, [theta2])[0]
    kd = a * float(np.linalg.eigvalsh(mass)[0]) / ts2
    kp_m, kd_m = _gains(theta1, theta2, cartesian, b * kd / ts2, kd, skew)
    fc = _filter(ts2, filtered)
    rho = float(sc.radii(mass[None], [0.0, 0.0], kp_m[None], kd_m[None], ts2, float(delay), fc)[0])
    growth = _linear_growth(mass, kp_m, kd_m, ts2, delay, fc)
    # The slope converges as ln(k)/k for a repeated root (here below 1e-3 over 2500 samples).
    assert growth == pytest.approx(rho, rel=3e-3, abs=3e-4), f"ρ {rho:.5f}, simulated growth {growth:.5f}"


@settings(max_examples=40)
@given(theta2=hs.floats(0.05, math.pi - 0.05), ts2=hs.floats(3e-4, 3e-3), a=hs.floats(0.05, 3.0), b=hs.floats(0.01, 1.0), delay=hs.sampled_from([0.0, 0.5, 1.0]), filtered=hs.booleans())
def test_equal_gains_are_the_per_joint_model_at_the_inertias_of_eig_m(theta2, ts2, a, b, delay, filtered):
    mass = sc.mass_matrices(ARM, [theta2])[0]
    lo, hi = np.linalg.eigvalsh(mass)
    kd = a * float(lo) / ts2
    kp = b * kd / ts2
    fc = _filter(ts2, filtered)
    modes = max(float(_native.stability_map(float(m), 0.0, np.array([ts2]), np.array([kp]), np.array([kd]), delay, fc)[0, 0, 0]) for m in (lo, hi))
    coupled = float(sc.joint_space_radii(ARM, [theta2], (kp, kp), (kd, kd), ts2, delay, fc)[0])
    assert coupled == pytest.approx(modes, rel=2e-4)


OFFSET_RAD = held.OFFSET_RAD  # ten encoder counts


def _dac_hold_rad(kp: np.ndarray) -> float:
    """The largest static error the DAC's half-step (on each joint) leaves under K_p, rad."""
    io = RIG.io
    step = 2 * io.dac_full_scale_v / 2**io.dac_bits * np.asarray(io.effort_per_volt[:2])
    return float(np.linalg.norm(np.linalg.inv(kp), 2) * np.linalg.norm(step / 2))


def _lockstep_growth(theta2: float, ts2: float, kp: np.ndarray, kd: np.ndarray, delay: float, fc: float | None, duration_s: float = 0.4) -> tuple[float, float]:
    """The two-link lockstep without the joints' friction, held by a constant command at the
    start (θ1 = 0, θ2) with the gain matrices kp, kd (2×2), started OFFSET_RAD off it on both
    joints (knee_ctl.thesis.held): max |q − q_d| over the last 20 ticks against the offset, and
    the largest |effort|."""
    h = held.two_link(ts2, kp, kd, theta2_rad=theta2, delay=delay, fc=fc, duration_s=duration_s)
    return h.growth, h.effort_nm


@settings(max_examples=20)
@given(
    theta1=hs.just(0.0),
    theta2=hs.floats(0.15, math.pi - 0.15),
    ts2=hs.sampled_from([5e-4, 625e-6, 1e-3, 1.25e-3, 2.5e-3]),
    kd_units=hs.floats(20.0, 120.0),
    kp_units=hs.floats(2000.0, 12000.0),
    skew=hs.floats(0.5, 2.0),
    cartesian=hs.booleans(),
    delay=hs.sampled_from([0.0, 0.5, 1.0]),
)
def test_the_coupled_radius_predicts_growth_or_decay_of_the_nonlinear_lockstep(theta1, theta2, ts2, kd_units, kp_units, skew, cartesian, delay):
    # Gains of the zones' order in the controller's units (0.135 N·m each, 7.3.1).
    kp_m, kd_m = _gains(theta1, theta2, cartesian, kp_units * 0.135, kd_units * 0.135, skew)
    fc = _filter(ts2, True)
    mass = sc.mass_matrices(ARM, [theta2])
    rho = float(sc.radii(mass, [0.0, 0.0], kp_m[None], kd_m[None], ts2, delay, fc)[0])
    # Within 3 % of 1 the growth over the run is too slow to tell from the encoder's counts; and
    # a decay is seen only where the DAC's step held by the softest stiffness is well inside the
    # offset (near the stretched arm a Cartesian stiffness is soft along the singular direction).
    assume(abs(rho - 1.0) > 0.03)
    assume(rho > 1.0 or _dac_hold_rad(kp_m) < 0.1 * OFFSET_RAD)
    # Long enough for ρ's growth or decay to reach 1e6 (the offset's share of the slowest or
    # the growing mode can be small), from 0.4 to 2 s.
    duration = min(2.0, max(0.4, math.log(1e6) / abs(math.log(rho)) * ts2))
    growth, effort = _lockstep_growth(theta2, ts2, kp_m, kd_m, delay, fc, duration)
    # Growing: the effort reaches its 13 N·m limit and the error ends past twice where it
    # started (the limit then caps the growth: a limit cycle, ×2.6 at ρ 1.031 near the stretched
    # arm); decaying: it ends inside half the start (the encoder's count is a tenth of it).
    if rho > 1.0:
        assert growth > 2.0 and effort > 12.9, f"ρ {rho:.3f}: error ×{growth:.3g}, effort {effort:.3g} N·m"
    else:
        assert growth < 0.5 and effort < 12.9, f"ρ {rho:.3f}: error ×{growth:.3g}, effort {effort:.3g} N·m"


@pytest.mark.parametrize(("ts2", "theta2_deg"), [(625e-6, 20.0), (625e-6, 120.0), (1e-3, 150.0), (1e-3, 60.0)])
def test_the_configuration_decides_and_the_lockstep_agrees(ts2, theta2_deg):
    """Zone III's gains on both joints, no delay: at 625 µs the stretched arm (θ2 20°) grows and
    the bent one (120°) decays; at 1 ms 150° decays and 60° grows (ρ 1.19, 0.929, 0.939, 1.25)."""
    th = math.radians(theta2_deg)
    kp, kd = np.diag([1350.0, 1350.0]), np.diag([10.8, 10.8])
    rho = float(sc.joint_space_radii(ARM, [th], (1350.0, 1350.0), (10.8, 10.8), ts2, 0.0, 150.0)[0])
    growth, effort = _lockstep_growth(th, ts2, kp, kd, 0.0, 150.0)
    assert abs(rho - 1.0) > 0.05
    assert (growth > 3.0 and effort > 12.9) == (rho > 1.0), f"ρ {rho:.3f}: error ×{growth:.3g}, effort {effort:.3g} N·m"
    assert (growth < 0.5) == (rho < 1.0), f"ρ {rho:.3f}: error ×{growth:.3g}"


# Safety: scenario validation against the coupled analysis (knee_ctl/tools/zone_stability.py)


def _scenario(ts2_us: float, mode: str | None = None, kd_scale: float = 1.0):
    """The default scenario at another Ts2, its zone III K_d scaled, with a coupled_stability mode."""
    from knee_ctl.config import scenario
    from knee_ctl.config.load import default_scenario_text, parse

    st = dict(parse(default_scenario_text(), "scenario")["strategy"])
    st["kd_boundary"] = [kd_scale * k for k in st["kd_boundary"]]
    overrides: dict = {"rates": {"ts2_us": ts2_us}, "target": {"velocity_window_us": ts2_us}, "strategy": st}
    if mode is not None:
        overrides["safety"] = {"coupled_stability": mode}
    return scenario.load(None, overrides)


def test_unstable_zone_iii_gains_warn_refuse_or_pass_by_the_scenarios_choice():
    from knee_ctl.config.scenario import ScenarioError
    from knee_ctl.tools import zone_stability as zs

    # The default scenario at 625 µs is stable; at 1 ms the same gains are not (its circle
    # keeps θ2 near 78°, where the coupled ρ is 1.09).
    ok = _scenario(625.0)
    assert not any(w.startswith("strategy: zone III") for w in ok.warnings)
    found = zs.of_resolved(ok)
    assert found is not None and found.spectral_radius < 1.0 and found.configurations > 50
    slow = _scenario(1000.0)
    lines = [w for w in slow.warnings if w.startswith("strategy: zone III")]
    assert len(lines) == 1 and "spectral radius 1.0" in lines[0] and "Ts2 = 1000 µs" in lines[0] and "scale strategy.kd_boundary" in lines[0], lines
    with pytest.raises(ScenarioError, match=r'^strategy: zone III.*\(or set safety.coupled_stability = "warn"\)$'):
        _scenario(1000.0, "refuse")
    assert not any(w.startswith("strategy: zone III") for w in _scenario(1000.0, "ignore").warnings)
    # The fix it names is stable: the K_d scale it gives passes, even when refusing.
    scale = float(re.search(r"by (\d\.\d\d) or less", lines[0]).group(1))
    fixed = _scenario(1000.0, "refuse", kd_scale=scale)
    w = zs.of_resolved(fixed)
    assert w is not None and w.spectral_radius < 1.0


def test_the_scenario_check_is_the_coupled_radius_at_its_worst_configuration():
    """The check's worst radius is the binding's at the configuration it names, with the gains
    the target gets there (joint-space: the boundary's K_p, K_d), and the worst of a scan."""
    from knee_ctl.constraint.spec import build_from_spec
    from knee_ctl.tools import zone_stability as zs

    r = _scenario(1000.0, "ignore")
    found = zs.of_resolved(r)
    assert found is not None
    st = r.strategy
    kp, kd = np.diag(st.kp_boundary), np.diag(st.kd_boundary)
    t = r.target
    m = ARM.mass_matrix(list(found.q_rad))
    rho = float(sc.radii(m[None], ARM.viscous, kp[None], kd[None], t.ts2_s, t.compute_delay_ticks, t.velocity_filter_hz)[0])
    assert rho == pytest.approx(found.spectral_radius, rel=1e-9)
    # Nowhere on the boundary is worse: a finer scan of θ2 over the configurations it tried.
    thetas = [q[1] for _, _, q in zs.boundary_configurations(r.rig, build_from_spec(r.constraint), 200)]
    scan = sc.radii(
        np.array([ARM.mass_matrix([0.0, th, 0.0]) for th in thetas]),
        ARM.viscous,
        np.broadcast_to(kp, (len(thetas), 3, 3)),
        np.broadcast_to(kd, (len(thetas), 3, 3)),
        t.ts2_s,
        t.compute_delay_ticks,
        t.velocity_filter_hz,
    )
    assert float(scan.max()) <= found.spectral_radius * (1 + 5e-3)


def test_the_wall_map_follows_the_same_rule(tmp_path, capsys):
    from knee_ctl.cli.main import main

    assert main(["stability", "--wall", "--ts2-us", "625,1000", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "stability.json").read_text())["per_ts2"]
    c625, c1000 = (row["coupled_zone_iii"] for row in rows)
    assert c625["stable"] and c625["message"] is None and c625["spectral_radius"] < 1.0
    assert not c1000["stable"] and c1000["message"].startswith("strategy: zone III") and c1000["spectral_radius"] > 1.0
    assert "unstable (safety.coupled_stability's rule" in capsys.readouterr().err
