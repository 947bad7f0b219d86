"""The wall at the inner rate ([wall], rust/dsp/src/tick/wall.rs), in lockstep: the same target,
interpreter and rig as a real run, on simulated time."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from knee_ctl import _native
from knee_ctl.config import scenario
from knee_ctl.config.load import default_scenario_text, parse
from knee_ctl.control.build import build_interpreter
from knee_ctl.control.interpreter import BEND_CHORD_M_MIN
from knee_ctl.processes.lockstep import run_sim
from knee_ctl.run_folder.write import load_telemetry
from knee_ctl.wire.messages import CMD, COL, REJECTIONS, StateView

DURATION_S = 4.0


def _run(tmp_path, strategy: str, wall: bool):
    """The default scenario with `strategy` and eq. 6.17's hand turning along the boundary
    0.2 mm inside it (a wall holds the cutter on the boundary, where the printed hand would push
    straight out and never along), with or without the wall."""
    hand = {**parse(default_scenario_text(), "default")["hand"], "along_within_mm": 0.2}
    r = scenario.with_strategy(strategy, overrides={"wall": {"enabled": wall}, "hand": hand})
    out = tmp_path / f"{strategy}-{wall}"
    summary = run_sim(r, DURATION_S, out)
    return summary, load_telemetry(out)


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["implicit-joint", "implicit-cartesian", "damping"])
def test_the_wall_keeps_the_cutter_within_a_tenth_of_a_millimetre(tmp_path, strategy):
    """Eq. 6.17's hand pushing out along the 20 mm circle: with the wall, at most 0.1 mm past
    the boundary and less than without it, whatever the strategy, and still sliding along it
    (a wall that stalled the cutter would pass the first two); the passivity observer's energy
    never goes below zero, and the wall did work (it was touched)."""
    without, _ = _run(tmp_path, strategy, False)
    with_wall, (columns, tel) = _run(tmp_path, strategy, True)
    print(
        f"\n[{strategy}] peak penetration {without['max_penetration_mm']:.3f} mm without the wall, {with_wall['max_penetration_mm']:.3f} mm with it; "
        f"along the boundary {without['boundary_speed_mm_s']:.1f} and {with_wall['boundary_speed_mm_s']:.1f} mm/s"
    )
    assert with_wall["max_penetration_mm"] <= 0.1
    assert with_wall["max_penetration_mm"] < without["max_penetration_mm"]
    assert with_wall["boundary_speed_mm_s"] > 0.8 * without["boundary_speed_mm_s"]
    assert [e["cause"] for e in with_wall["safe_state_entries"]] == ["stop"]
    energy = tel[:, columns.index("wall_energy_j")]
    force = tel[:, columns.index("wall_force_n")]
    assert energy.min() >= 0.0
    assert (force < 0).any() and energy.max() > 0.0
    assert (force <= 0).all(), "the wall only ever pushes back"


WALL_SCENARIO = str(resources.files("knee_ctl").joinpath("scenarios", "wall.toml"))


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["implicit-joint", "implicit-cartesian", "damping"])
def test_with_its_friction_compensation_the_wall_slides_no_slower_than_without_it(tmp_path, strategy):
    """The issue's goal on the shipped wall scenario, whose friction compensation works in
    every zone when the wall holds the boundary (zone I only without it): eq. 6.17's hand at a
    20 N peak, and the cutter slides along the boundary at least as fast with the wall as
    without, and within 0.1 mm."""
    tables = parse(Path(WALL_SCENARIO).read_text(), "wall.toml")
    runs = {}
    for wall in (False, True):
        overrides = {"hand": {**tables["hand"], "noise_n": 20.0}, "wall": {**tables["wall"], "enabled": wall}}
        runs[wall] = run_sim(scenario.with_strategy(strategy, WALL_SCENARIO, overrides), DURATION_S, tmp_path / f"{strategy}-{wall}")
    without, with_wall = runs[False], runs[True]
    print(
        f"\n[{strategy}] along the boundary {without['boundary_speed_mm_s']:.1f} mm/s without the wall, {with_wall['boundary_speed_mm_s']:.1f} with it; peak {with_wall['max_penetration_mm']:.3f} mm"
    )
    assert with_wall["boundary_speed_mm_s"] >= without["boundary_speed_mm_s"]
    assert with_wall["max_penetration_mm"] <= 0.1


def test_a_wall_the_scenario_did_not_allow_is_refused_by_the_target():
    """The target's bounds come from the scenario: without [wall] a command carrying one is
    refused as wall_out_of_bounds and never applied."""
    allowed = scenario.load(None, {"wall": {"enabled": True}})
    refused = scenario.load()
    interp = build_interpreter(allowed)
    sim = _native.Lockstep(scenario.native_world(refused), refused.rates.host_delay_ticks)
    state = StateView(sim.state())
    cmd = interp.update(state, 0.0)
    assert cmd.flags & CMD["WALL"]
    sim.step(cmd.to_vector())
    sim.step(None)
    after = StateView(sim.state())
    assert after.row[COL["commands_rejected"]] == 1
    assert REJECTIONS[int(after.row[COL["last_rejection"]])] == "wall_out_of_bounds"


def test_a_wall_at_the_scenarios_own_bound_is_accepted_whatever_its_digits():
    """The target's bound is the scenario's [wall] value read back from JSON: it must be the
    same f64 the command carries (479201.40409469604 read 1 ULP low without serde_json's
    float_roundtrip, and every command was refused as wall_out_of_bounds)."""
    for k in (479201.40409469604, 123456.78901234567, 2.0e5):
        r = scenario.load(None, {"wall": {"enabled": True, "stiffness_n_per_m": k, "damping_n_s_per_m": 200.00000000000003}, "rates": {"ts2_us": 100.0}})
        interp = build_interpreter(r)
        sim = _native.Lockstep(scenario.native_world(r), r.rates.host_delay_ticks)
        cmd = interp.update(StateView(sim.state()), 0.0)
        assert cmd.wall_stiffness_n_per_m == k
        sim.step(cmd.to_vector())
        sim.step(None)
        after = StateView(sim.state())
        assert after.row[COL["commands_rejected"]] == 0, f"k = {k!r}: {REJECTIONS[int(after.row[COL['last_rejection']])]}"


def test_the_interpreter_puts_the_model_on_the_nearest_boundary_point():
    """The local model: through x + d·n, d the distance inside the boundary, n outward."""
    r = scenario.load(None, {"wall": {"enabled": True}})
    interp = build_interpreter(r)
    sim = _native.Lockstep(scenario.native_world(r), r.rates.host_delay_ticks)
    state = StateView(sim.state())
    cmd = interp.update(state, 0.0)
    x = np.array(interp.arm.forward(state.q))
    q = interp.constraint.query(*x)
    np.testing.assert_allclose(np.linalg.norm(cmd.wall_normal), 1.0)
    np.testing.assert_allclose(cmd.wall_point_m, x + q.distance_m * np.array(q.normal), atol=1e-12)
    assert interp.constraint.query(*cmd.wall_point_m).distance_m == pytest.approx(0.0, abs=1e-6)
    assert r.interpreter.wall is not None and cmd.wall_stiffness_n_per_m == r.interpreter.wall.stiffness_n_per_m


def test_the_breakaway_force_is_the_sensors_reading_when_the_cutter_starts_to_move():
    """A ramped hand from rest in zone I: the cutter stays put until the hand beats the rig's
    stiction, then moves; modified damping (the hand force sets the velocity) gives way
    sooner than implicit control, as the thesis found (7.3), and both are well above zero."""
    from knee_ctl.tools.breakaway import breakaway

    implicit = breakaway(scenario.with_strategy("implicit-joint"))
    damping = breakaway(scenario.with_strategy("damping"))
    print(f"\n[breakaway] implicit-joint {implicit.force_n} N, damping {damping.force_n} N")
    assert implicit.force_n is not None and damping.force_n is not None
    assert 0.2 < damping.force_n < implicit.force_n < 10.0
    assert implicit.spring_n == pytest.approx(implicit.force_n, rel=0.1), "the sensor reads the hand's spring"


def test_the_model_is_taken_where_the_cutter_will_be_half_a_host_period_on():
    """The host's local model holds for a whole period while the cutter slides: the plane is
    the tangent at the boundary point nearest x + v·Ts1/2, not at x."""
    r = scenario.load(None, {"wall": {"enabled": True}})
    interp = build_interpreter(r)
    assert interp.config.wall is not None and interp.config.wall.lead_s == pytest.approx(r.rates.ts1_s / 2)
    centre = np.array([*r.constraint["centre_m"][:2], 0.0])
    x = centre + np.array([0.0199, 0.0, 0.0])  # 0.1 mm inside the 20 mm circle, on its +x side
    v = np.array([0.0, 0.1, 0.0])  # sliding counter-clockwise at 100 mm/s
    x_ahead, query, step = interp._ahead(tuple(x), v, interp.constraint.query(*x))
    model = interp._wall(x_ahead, query, step)
    ahead = x + v * interp.config.wall.lead_s
    assert np.allclose(x_ahead, ahead, atol=1e-9), "v is all tangential here"
    # Moving out as well as along: only the tangential part leads (the plane does not run out).
    expect_n = (ahead - centre) / np.linalg.norm(ahead - centre)
    assert np.allclose(model["wall_normal"], expect_n, atol=1e-3)  # the polar table's circle; without the lead n_y = 0
    assert np.allclose(model["wall_point_m"], centre + 0.02 * expect_n, atol=1e-5)  # 10 µm; the lead moves it 250 µm
    x_out, _, _ = interp._ahead(tuple(x), v + np.array([0.05, 0.0, 0.0]), interp.constraint.query(*x))
    assert np.allclose(x_out, ahead, atol=1e-9)


@pytest.mark.parametrize("speed", [0.0, 0.01, 0.2, 1.0])
def test_the_model_bends_with_the_boundary_along_the_slide(speed):
    """The model holds for a period while the cutter slides over a stretch of the boundary: it
    carries the bend of the 20 mm circle along the slide (κ = 1/R, > 0 on its inside, the
    tangent along the slide), so the circle the target renders stays on the boundary over the
    whole stretch, where the tangent plane was outside it by the sagitta (0.156 mm at 1 m/s).
    Standing still, or sliding too little to measure a bend over, it is the plane."""
    r = scenario.load(None, {"wall": {"enabled": True}})
    interp = build_interpreter(r)
    centre = np.array([*r.constraint["centre_m"][:2], 0.0])
    x = centre + np.array([0.0199, 0.0, 0.0])
    v = np.array([0.0, speed, 0.0])
    x_ahead, query, step = interp._ahead(tuple(x), v, interp.constraint.query(*x))
    model = interp._wall(x_ahead, query, step)
    n, t, kappa = (np.asarray(model[k]) for k in ("wall_normal", "wall_tangent", "wall_curvature_per_m"))
    s = float(np.linalg.norm(step))
    print(f"\n[model] {speed} m/s: step {s * 1e3:.3f} mm, κ {float(kappa):.2f} 1/m")
    if 2 * s < BEND_CHORD_M_MIN:
        assert kappa == 0.0 and not np.any(t)
        return
    assert float(kappa) == pytest.approx(1 / 0.02, rel=0.05)
    assert abs(float(t @ n)) < 1e-9 and float(t @ v) > 0
    # The rendered circle against the boundary over the period's slide, and the plane's error.
    p = np.asarray(model["wall_point_m"])
    worst_circle = worst_plane = 0.0
    for a in np.linspace(-1.0, 1.0, 21):
        e = p + a * step
        b = e + interp.constraint.query(*e).distance_m * np.asarray(interp.constraint.query(*e).normal)
        u, w = float(t @ (b - p)), float(n @ (b - p))
        circle = (kappa * (u * u + w * w) + 2 * w) / (1 + np.hypot(kappa * u, 1 + kappa * w))
        worst_circle, worst_plane = max(worst_circle, abs(circle)), max(worst_plane, abs(w))
    print(f"[model] the boundary within {worst_circle * 1e6:.1f} µm of the circle, {worst_plane * 1e6:.1f} µm of the plane")
    assert worst_circle < 0.2 * worst_plane + 2e-6


@pytest.mark.slow
def test_the_wall_takes_up_the_hands_measured_push_at_its_plane(tmp_path):
    """Eq. 5.39's feed-forward at the inner rate ([wall] hand_force_share): a spring alone
    holds eq. 6.17's outward push F only F/k past the plane; taking up the measured push moves
    the spring's rest point F/k in, so along the boundary the cutter stays on the plane. The
    push is taken, not imagined: the wall's force tracks the sensor's outward reading."""
    runs = {}
    for share in (0.0, 1.0):
        r = scenario.load("knee_ctl/scenarios/wall.toml", {"wall": {"enabled": True, "stiffness_n_per_m": 2e5, "hand_force_share": share}})  # whole tables replace
        assert r.target.wall_hand_force_share == share
        out = tmp_path / f"share-{share:g}"
        runs[share] = (run_sim(r, 2.0, out), load_telemetry(out))
    spring, taken = runs[0.0][0], runs[1.0][0]
    print(f"\n[wall share] p99 along the boundary {spring['p99_boundary_penetration_mm']} mm with the spring alone, {taken['p99_boundary_penetration_mm']} mm taking up the push")
    assert taken["p99_boundary_penetration_mm"] < 0.5 * spring["p99_boundary_penetration_mm"]
    assert taken["max_penetration_mm"] < spring["max_penetration_mm"]
    columns, tel = runs[1.0][1]
    force = tel[:, columns.index("wall_force_n")]
    assert (force <= 0).all() and tel[:, columns.index("wall_energy_j")].min() >= 0.0
    pressed = force < -1.0
    assert pressed.mean() > 0.2, "the cutter spent time against the wall"


def test_a_share_beyond_one_is_refused_naming_the_field():
    """Taking up more than the whole push would drive the cutter off a plane the hand is not
    pushing it into: the scenario refuses it at the edge, and the target's own check too."""
    import json

    from knee_ctl.config.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=r"wall\.hand_force_share"):
        scenario.load(None, {"wall": {"enabled": True, "hand_force_share": 1.5}})
    r = scenario.load(None, {"wall": {"enabled": True}})
    bad = json.loads(scenario.native_world(r))
    bad["target"]["wall_hand_force_share"] = 1.5
    with pytest.raises(ValueError, match="wall_hand_force_share"):
        _native.Lockstep(json.dumps(bad), r.rates.host_delay_ticks)


def _sliding_state(interp, x: np.ndarray, v: np.ndarray, wall_force_n: float = 0.0) -> StateView:
    """A state row with the cutter at x moving at v, the wall pushing with `wall_force_n`
    (the servo on, nothing else set)."""
    row = np.zeros(len(COL))
    row[COL["wall_force_n"]] = wall_force_n
    q = np.array(interp.arm.inverse(tuple(x), elbow=1.0))
    row[[COL["q0"], COL["q1"], COL["q2"]]] = q
    row[[COL["dq0"], COL["dq1"], COL["dq2"]]] = np.linalg.solve(interp.arm.jacobian(q), v)
    return StateView(row)


@pytest.mark.parametrize("wall", [False, True])
def test_with_the_wall_the_set_point_is_taken_half_a_host_period_on(wall):
    """θ_d holds for the whole period like the plane: with the wall it is the boundary point
    nearest where the cutter will be half a period on, so zone III's stiffness does not drag a
    sliding cutter back to where the cycle saw it; without the wall, 5.2.1 as printed."""
    r = scenario.load(None, {"wall": {"enabled": wall}})
    interp = build_interpreter(r)
    centre = np.array([*r.constraint["centre_m"][:2], 0.0])
    x = centre + np.array([0.0201, 0.0, 0.0])  # 0.1 mm past the 20 mm circle
    v = np.array([0.0, 0.1, 0.0])  # sliding along it at 100 mm/s
    cmd = interp.update(_sliding_state(interp, x, v), 0.0)
    at = np.array(interp.arm.forward(cmd.q_d))
    seen = centre + 0.02 * (x - centre) / np.linalg.norm(x - centre)
    ahead = x + v * r.rates.ts1_s / 2
    expect = centre + 0.02 * (ahead - centre) / np.linalg.norm(ahead - centre) if wall else seen
    assert np.linalg.norm(at - expect) < 1e-5, f"θ_d at {at}, expected {expect} (the lead moves it 0.25 mm here)"
    # Off the boundary (zone II beyond Δr) θ_d stays where the hand left the cutter, wall or not.
    inside = centre + np.array([0.015, 0.0, 0.0])
    state = _sliding_state(interp, inside, v)
    np.testing.assert_array_equal(interp.update(state, 0.0).q_d, state.q)


def test_with_the_wall_the_law_sees_zone_IIs_last_delta_r_as_the_boundary_where_the_wall_holds_it():
    """The wall holds the cutter on its plane at the boundary, not past it: within 5.2.1's Δr,
    while the wall pushes, the strategy applies its boundary design (here the Cartesian one:
    soft along the tangent), while the recorded zone stays the geometric one. Without the wall,
    or off it (the way back in), zone II's isotropic gains there as printed."""
    gains = {}
    for wall, pushing in ((False, -5.0), (True, 0.0), (True, -5.0)):
        r = scenario.with_strategy("implicit-cartesian", overrides={"wall": {"enabled": wall}})
        interp = build_interpreter(r)
        centre = np.array([*r.constraint["centre_m"][:2], 0.0])
        x = centre + np.array([0.02 - 1e-4, 0.0, 0.0])  # 0.1 mm inside, within Δr = 0.2 mm
        cmd = interp.update(_sliding_state(interp, x, np.zeros(3), pushing), 0.0)
        assert interp.last.zone == 2
        jac = interp.arm.jacobian(np.array(interp.arm.inverse(tuple(x), elbow=1.0)))[:2, :2]
        k_cart = np.linalg.inv(jac.T) @ cmd.kp[:2, :2] @ np.linalg.inv(jac)  # back to x–y
        gains[wall, pushing] = (k_cart[0, 0], k_cart[1, 1])  # normal (x here) and tangent (y)
    for key in ((False, -5.0), (True, 0.0)):
        kn, kt = gains[key]
        assert kt == pytest.approx(kn, rel=1e-6), f"{key}: zone II, isotropic"
    kn, kt = gains[True, -5.0]
    assert kt < 0.5 * kn, "held by the wall, on the boundary: soft along the tangent"


def test_with_the_wall_modified_damping_leaves_the_normal_push_to_it():
    """5.41's θ̇_d2 (the torque −Jᵀ F_n through K_d) and the wall's take-up of the measured
    push are the same cancellation: with both the cutter would be held F/k inside the plane.
    The scenario turns 5.41 off, and says so; with the take-up at 0, 5.41 stays."""
    assert scenario.with_strategy("damping").strategy.normal_feedforward, "5.41 is on by default"
    both = scenario.with_strategy("damping", overrides={"wall": {"enabled": True}})
    assert not both.strategy.normal_feedforward
    assert any(w.startswith("strategy.normal_feedforward") for w in both.warnings)
    kept = scenario.with_strategy("damping", overrides={"wall": {"enabled": True, "hand_force_share": 0.0}})
    assert kept.strategy.normal_feedforward and not kept.warnings
