"""The wall's gains against the stability of its sampled loop (docs/wall.md, "Stability of the
wall"): the model along the normal, `knee-ctl stability --wall`, the scenario check, and the
map's verdict against the lockstep simulation."""

from __future__ import annotations

import itertools
import json
import re
from pathlib import Path

import numpy as np
import pytest
from msgspec.structs import replace

from knee_ctl import _native
from knee_ctl.arm.dynamics import ArmDynamics
from knee_ctl.arm.kinematics import Arm
from knee_ctl.config import resolved as rr
from knee_ctl.config import scenario
from knee_ctl.config.errors import ScenarioError
from knee_ctl.control.build import build_interpreter
from knee_ctl.processes.lockstep import LockstepWorld
from knee_ctl.tools import wall_stability as ws
from knee_ctl.wire.messages import COL, StateView

SCENARIOS = sorted(Path("knee_ctl/scenarios").glob("*.toml"))


def _axis(r):
    return ws.worst_axis(r.rig, ws._constraint(r), ws._strategy(r))


def test_the_effective_mass_is_the_response_to_a_normal_force():
    """m_n = 1/(nᵀ J M⁻¹ Jᵀ n): a force f along n accelerates the cutter along n by f/m_n (from
    the host's model of the rig's M(q) of eq. 6.12), and the lightest direction is the largest
    eigenvalue of J M⁻¹ Jᵀ."""
    r = scenario.load()
    dyn, q = ArmDynamics.from_rig(r.rig), np.array([0.1, 1.4, 0.0])
    j = Arm(dyn.l1_m, dyn.l2_m).jacobian(q)
    for angle in np.linspace(0, np.pi, 7):
        n = np.array([np.cos(angle), np.sin(angle), 0.0])
        a = ws.normal_axis(r.rig, q, np.zeros(3), n, np.zeros((3, 3)), np.zeros((3, 3)))
        accel = j @ np.linalg.solve(dyn.mass_matrix(q), j.T @ (3.0 * n))  # ẍ at rest under 3 N along n
        assert float(n @ accel) == pytest.approx(3.0 / a.mass_kg, rel=1e-12)
    lightest = 1.0 / np.linalg.eigvalsh(j[:2, :2] @ np.linalg.inv(dyn.mass_matrix(q)[:2, :2]) @ j[:2, :2].T).max()
    masses = [ws.normal_axis(r.rig, q, np.zeros(3), np.array([np.cos(t), np.sin(t), 0.0]), np.zeros((3, 3)), np.zeros((3, 3))).mass_kg for t in np.linspace(0, np.pi, 721)]
    assert min(masses) == pytest.approx(lightest, rel=1e-4)
    # A joint stiffness seen along n: J⁻ᵀ K J⁻¹ in the direction n (Cartesian gains come back).
    kc = np.diag([16200.0, 13.5, 0.0])
    a = ws.normal_axis(r.rig, q, np.zeros(3), np.array([1.0, 0.0, 0.0]), j.T @ kc @ j, np.zeros((3, 3)))
    assert a.strategy_stiffness_n_per_m == pytest.approx(16200.0, rel=1e-9)


def test_the_worst_case_is_the_lightest_boundary_point_and_the_default_gains_are_stable():
    r = scenario.load(None, {"wall": {"enabled": True}})
    axes = ws.boundary_axes(r.rig, ws._constraint(r), ws._strategy(r), 1.0)
    worst = ws.lightest(axes)
    assert worst.mass_kg == min(a.mass_kg for a in axes) and max(a.mass_kg for a in axes) > 1.5 * worst.mass_kg
    assert 0.4 < worst.mass_kg < 0.7
    rho = ws.spectral_radius(worst, ws.sampling_of(r), 2e5, 200.0)
    print(f"\n[wall] m_n {worst.mass_kg:.4f} kg, ρ at the default gains {rho:.4f}")
    assert rho < 1.0
    # ρ rises with the stiffness past the default's, and the edge is where ρ = 1.
    lim = ws.max_stable_stiffness(worst, ws.sampling_of(r), 200.0)
    assert lim.kind == "below" and lim.stiffness_n_per_m is not None and lim.stiffness_n_per_m > 2e5
    ks = np.linspace(2e5, 1e6, 30)
    rhos = [ws.spectral_radius(worst, ws.sampling_of(r), float(k), 200.0) for k in ks]
    assert all(b > a for a, b in itertools.pairwise(rhos))
    assert ws.spectral_radius(worst, ws.sampling_of(r), lim.stiffness_n_per_m * 1.001, 200.0) >= 1.0
    # A shorter Ts2 allows a stiffer wall; half a tick of delay a softer one (the default
    # gains then unstable), and with a whole tick no stiffness holds at this damping.
    s = ws.sampling_of(r)
    fast = ws.max_stable_stiffness(worst, s.at(100e-6), 200.0).stiffness_n_per_m
    late = ws.max_stable_stiffness(worst, replace_sampling(s, delay_ticks=0.5), 200.0).stiffness_n_per_m
    assert fast is not None and late is not None and late < 2e5 < lim.stiffness_n_per_m < fast
    assert ws.max_stable_stiffness(worst, replace_sampling(s, delay_ticks=1.0), 200.0).kind == "nowhere"


def replace_sampling(s: ws.Sampling, **kw) -> ws.Sampling:
    return ws.Sampling(**{**s.__dict__, **kw})


# bone.toml builds its mesh's distance table first (seconds): with the slow tests.
@pytest.mark.parametrize("path", [pytest.param(p, marks=pytest.mark.slow) if p.stem == "bone" else p for p in SCENARIOS], ids=lambda p: p.stem)
def test_every_shipped_scenario_can_turn_its_wall_on(path):
    """Its [wall] as it stands (the defaults where it has none), enabled: stable with its gains."""
    import tomllib

    wall = tomllib.loads(path.read_text()).get("wall", {})
    r = scenario.load(path, {"wall": {**wall, "enabled": True}})
    assert r.interpreter.wall is not None


def test_an_unstable_wall_is_refused_naming_the_field_and_the_largest_stable_value():
    with pytest.raises(ScenarioError) as e:
        scenario.load(None, {"wall": {"enabled": True, "stiffness_n_per_m": 5e5}})
    msg = str(e.value)
    assert msg.startswith("wall.stiffness_n_per_m = 500000: the wall's sampled loop is unstable")
    k_ok = float(re.search(r"the largest stable stiffness at wall.damping_n_s_per_m = 200 is (\d+) N/m", msg).group(1))
    assert 2e5 < k_ok < 5e5
    # The fix it names loads; a little above it does not.
    assert scenario.load(None, {"wall": {"enabled": True, "stiffness_n_per_m": k_ok}}).interpreter.wall is not None
    with pytest.raises(ScenarioError):
        scenario.load(None, {"wall": {"enabled": True, "stiffness_n_per_m": k_ok * 1.01}})
    # A damping with which no stiffness is stable names the damping and one that works.
    with pytest.raises(ScenarioError, match=r"^wall.damping_n_s_per_m = 3000: no wall stiffness is stable with it .* give wall.damping_n_s_per_m = "):
        scenario.load(None, {"wall": {"enabled": True, "damping_n_s_per_m": 3000.0}})
    # The same gains without the wall are not checked; at a faster Ts2 they are stable.
    assert scenario.load(None, {"wall": {"enabled": False, "stiffness_n_per_m": 5e5}}).interpreter.wall is None
    assert scenario.load(None, {"wall": {"enabled": True, "stiffness_n_per_m": 5e5}, "rates": {"ts2_us": 100.0}}).interpreter.wall is not None


def test_the_cli_writes_the_map_with_the_gains_marked(tmp_path):
    from matplotlib.image import imread

    from knee_ctl.cli.main import main

    out = tmp_path / "wall"
    assert main(["stability", "--wall", "--scenario", "knee_ctl/scenarios/wall.toml", "--ts2-us", "625,100", "--out", str(out)]) == 0
    r = json.loads((out / "stability.json").read_text())
    assert imread(out / "stability.png").shape[0] > 300
    rho = np.array(r["spectral_radius"])
    assert rho.shape == (2, 81, 81)
    assert r["scenario_gains"]["stiffness_n_per_m"] == 2e5 and r["per_ts2"][1]["velocity_window_samples"] == 6
    fast, slow = (row["max_stable_stiffness_at_scenario_damping"]["stiffness_n_per_m"] for row in (r["per_ts2"][1], r["per_ts2"][0]))
    assert slow < fast
    # The map's cells agree with the one-point radius and with its stated edge.
    k, b = np.array(r["stiffness_n_per_m"]), np.array(r["damping_n_s_per_m"])
    a = ws.NormalAxis(**{**r["axis"], "point_m": tuple(r["axis"]["point_m"]), "normal": tuple(r["axis"]["normal"]), "q_rad": tuple(r["axis"]["q_rad"])})
    s = ws.Sampling(ts2_s=625e-6, delay_ticks=r["delay_ticks"], velocity_filter_hz=r["velocity_filter_hz"], velocity_window_s=r["velocity_window_s"])
    assert rho[0, 40, 20] == ws.spectral_radius(a, s, float(k[40]), float(b[20]))
    j = int(np.argmin(np.abs(b - 200.0)))
    assert ((rho[0, :, j] < 1) == (k < slow)).all()
    assert main(["stability", "--wall", "--ts2-us", "5000", "--out", str(tmp_path / "bad")]) == 2  # 150 Hz is above half of 200 Hz
    assert main(["stability", "--scenario", "knee_ctl/scenarios/wall.toml", "--out", str(tmp_path / "joint")]) == 2


# --- the map against the lockstep loop ------------------------------------------------------


def _frictionless_wall_scenario(tmp_path: Path, ts2_us: float = 625.0, delay_ticks: float = 0.0, share: float = 1.0):
    """The wall strategy on the thesis's rig without Coulomb friction and stiction (the model
    has none: a sticking arm would hold any wall still, stable or not), at a Ts2 and delay; the
    wall soft enough to load (each run sets its own gains past the check). No normal damping:
    it acts only moving out, a switch the linear model cannot hold (the scenario check takes it
    as always on)."""
    text = re.sub(r"stiction_nm = \[[^\]]*\]", "stiction_nm = [0.0, 0.0]", re.sub(r"coulomb_nm = \[[^\]]*\]", "coulomb_nm = [0.0, 0.0]", _native.default_rig_toml()))
    rig = tmp_path / "frictionless.toml"
    rig.write_text(text)
    return scenario.load(
        None,
        {
            "strategy": {"name": "wall", "kp_free": [0.0, 0.0, 0.0], "kd_free": [2.7, 2.7, 300.0], "normal_damping_n_s_per_m": 0.0},
            "rig": {"file": str(rig)},
            "wall": {"enabled": True, "stiffness_n_per_m": 5e4, "hand_force_share": share},
            "rates": {"ts2_us": ts2_us},
            "target": {"compute_delay_ticks": delay_ticks},
        },
    )


def _press(r, k: float, b: float, towards: np.ndarray, force_n: float = 10.0, duration_s: float = 1.5, hand_n_per_m: float = 200.0) -> np.ndarray:
    """Eq. 5.49's spring hand (`hand_n_per_m`, its anchor fixed) pressing the cutter from the
    start toward `towards` with about `force_n`, the wall at (k, b) (past the scenario check,
    to run what it would refuse): every tick's telemetry."""
    hand = rr.SpringHandConfig(stiffness_n_per_m=hand_n_per_m, damping_n_s_per_m=0.0, force_limit_n=force_n + 5.0)
    bare = scenario.with_bare_hand(r, hand)
    target = replace(bare.target, bounds=replace(bare.target.bounds, wall_stiffness_max_n_per_m=k, wall_damping_max_n_s_per_m=b))
    res = replace(bare, target=target, interpreter=replace(bare.interpreter, wall=rr.WallSettings(stiffness_n_per_m=k, damping_n_s_per_m=b)))
    world = LockstepWorld(res)
    interp = build_interpreter(res)
    rows = []
    try:
        start = np.array(interp.arm.forward(StateView(world.sim.state()).q))
        d = np.array([towards[0] - start[0], towards[1] - start[1], 0.0])
        anchor = start + d / np.linalg.norm(d) * (np.linalg.norm(d) + force_n / hand_n_per_m)
        while StateView(world.sim.state()).time_s < duration_s:
            world.sim.set_hand(tuple(anchor), True)
            world.cycle(interp)
            rows.append(world.sim.drain())
    finally:
        world.close()
    return np.vstack(rows)


@pytest.mark.parametrize("factor", [0.8, 1.2])
@pytest.mark.parametrize(
    "ts2_us, delay_ticks, share",
    # 625 µs: the default target (a one-tick velocity window); 100 µs: a 6-tick window; the
    # computation delay's fraction of a tick, half and whole; and the wall with and without
    # its take-up of the hand's measured push (which enters as a force, so the map is the same).
    [(625.0, 0.0, 1.0), (625.0, 0.0, 0.0), (100.0, 0.0, 1.0), (625.0, 0.5, 1.0), (100.0, 1.0, 0.0)],
)
def test_the_map_predicts_whether_the_wall_holds_the_cutter_still(tmp_path, ts2_us, delay_ticks, share, factor):
    """Pressing at the lightest boundary point with k at 0.8 and 1.2 × the largest stable
    stiffness at b = 200 N·s/m: where the map says stable the cutter stays on the wall (in
    contact every tick of the last 0.4 s, the force within a few newtons of the hand's); where
    it says unstable the wall's oscillation grows until the cutter bounces off it. The
    passivity controller never acts here (the observer's energy stays above zero after the
    first contact), so it is the bare loop that is seen."""
    r = _frictionless_wall_scenario(tmp_path, ts2_us, delay_ticks, share)
    axis = _axis(r)
    s = ws.sampling_of(r)
    k_max = ws.max_stable_stiffness(axis, s, 200.0).stiffness_n_per_m
    assert k_max is not None
    k = factor * k_max
    rho = ws.spectral_radius(axis, s, k, 200.0)
    tel = _press(r, k, 200.0, np.array(axis.point_m))
    t, f, e = tel[:, COL["time_s"]], tel[:, COL["wall_force_n"]], tel[:, COL["wall_energy_j"]]
    last = f[t > t[-1] - 0.4]
    contact, spread = float(np.mean(last < 0)), float(last.std())
    where = f"Ts2 {ts2_us:g} µs, delay {delay_ticks:g}, share {share:g}: k {k:.0f} N/m (×{factor} of {k_max:.0f}), ρ {rho:.4f}"
    print(f"\n[wall lockstep] {where}: in contact {contact:.2f} of the last 0.4 s, force {last.mean():.2f} ± {spread:.2f} N")
    assert e[np.argmax(f < 0) :].min() > 0.0
    stable = rho < 1.0
    assert stable == (factor < 1.0)
    assert (contact == 1.0 and spread < 4.0) == stable, f"ρ {rho:.4f}: contact {contact:.2f}, spread {spread:.2f} N"


@pytest.mark.parametrize("hand_n_per_m", [2e4, 2e5])
def test_the_take_up_holds_a_stiff_hand_on_the_wall(tmp_path, hand_n_per_m):
    """The take-up feeds the sensed push back a tick late, so a stiff hand closes a loop the
    map does not model. A spring to a fixed anchor is the stiffest a hand can be (one of
    infinite mass behind its grip; a human grasp is a few kN/m): at 10 and 100 times that
    the wall at 0.8 × the map's edge still holds the cutter, in contact every tick of the last
    0.4 s, with the observer's energy never below zero (its controller acts here)."""
    r = _frictionless_wall_scenario(tmp_path, 625.0, 0.0, 1.0)
    axis = _axis(r)
    k_max = ws.max_stable_stiffness(axis, ws.sampling_of(r), 200.0).stiffness_n_per_m
    assert k_max is not None
    tel = _press(r, 0.8 * k_max, 200.0, np.array(axis.point_m), hand_n_per_m=hand_n_per_m)
    t, f, e = tel[:, COL["time_s"]], tel[:, COL["wall_force_n"]], tel[:, COL["wall_energy_j"]]
    last = f[t > t[-1] - 0.4]
    print(f"\n[stiff hand] {hand_n_per_m:.0f} N/m: in contact {np.mean(last < 0):.2f} of the last 0.4 s, force {last.mean():.2f} ± {last.std():.2f} N")
    assert np.all(last < 0), "the cutter left the wall"
    assert last.std() < 4.0
    assert e[np.argmax(f < 0) :].min() >= 0.0
