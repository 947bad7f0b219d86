"""The wall at the inner rate ([wall], rust/dsp/src/tick/wall.rs), in lockstep: the same target,
interpreter and rig as a real run, on simulated time."""

from __future__ import annotations

import numpy as np
import pytest
from msgspec.structs import replace

from knee_ctl import _native
from knee_ctl.config import scenario
from knee_ctl.processes.lockstep import run_sim
from knee_ctl.run_folder.write import load_telemetry
from knee_ctl.wire.messages import CMD, COL, REJECTIONS, StateView

DURATION_S = 4.0


def _run(tmp_path, strategy: str, wall: bool):
    r = scenario.load(None, {"wall": {"enabled": wall}})
    r = replace(r, strategy=scenario.with_strategy(strategy).strategy)
    out = tmp_path / f"{strategy}-{wall}"
    summary = run_sim(r, DURATION_S, out)
    return summary, load_telemetry(out)


@pytest.mark.parametrize("strategy", ["implicit-joint", "implicit-cartesian", "damping"])
def test_the_wall_keeps_the_cutter_within_a_tenth_of_a_millimetre(tmp_path, strategy):
    """Eq. 6.17's hand pushing out along the 20 mm circle: with the wall, at most 0.1 mm past
    the boundary and less than without it, whatever the strategy; the passivity observer's
    energy never goes below zero, and the wall did work (it was touched)."""
    without, _ = _run(tmp_path, strategy, False)
    with_wall, (columns, tel) = _run(tmp_path, strategy, True)
    print(f"\n[{strategy}] peak penetration {without['max_penetration_mm']:.3f} mm without the wall, {with_wall['max_penetration_mm']:.3f} mm with it")
    assert with_wall["max_penetration_mm"] <= 0.1
    assert with_wall["max_penetration_mm"] < without["max_penetration_mm"]
    assert [e["cause"] for e in with_wall["safe_state_entries"]] == ["stop"]
    energy = tel[:, columns.index("wall_energy_j")]
    force = tel[:, columns.index("wall_force_n")]
    assert energy.min() >= 0.0
    assert (force < 0).any() and energy.max() > 0.0
    assert (force <= 0).all(), "the wall only ever pushes back"


def test_a_wall_the_scenario_did_not_allow_is_refused_by_the_target():
    """The target's bounds come from the scenario: without [wall] a command carrying one is
    refused as wall_out_of_bounds and never applied."""
    allowed = scenario.load(None, {"wall": {"enabled": True}})
    refused = scenario.load()
    interp = scenario.build_interpreter(allowed)
    sim = _native.Lockstep(*scenario.native_args(refused), refused.rates.host_delay_ticks)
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
        interp = scenario.build_interpreter(r)
        sim = _native.Lockstep(*scenario.native_args(r), r.rates.host_delay_ticks)
        cmd = interp.update(StateView(sim.state()), 0.0)
        assert cmd.wall_stiffness_n_per_m == k
        sim.step(cmd.to_vector())
        sim.step(None)
        after = StateView(sim.state())
        assert after.row[COL["commands_rejected"]] == 0, f"k = {k!r}: {REJECTIONS[int(after.row[COL['last_rejection']])]}"


def test_the_interpreter_puts_the_plane_on_the_nearest_boundary_point():
    """The local model: through x + d·n, d the distance inside the boundary, n outward."""
    r = scenario.load(None, {"wall": {"enabled": True}})
    interp = scenario.build_interpreter(r)
    sim = _native.Lockstep(*scenario.native_args(r), r.rates.host_delay_ticks)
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


def test_the_plane_is_taken_where_the_cutter_will_be_half_a_host_period_on():
    """The host's local model holds for a whole period while the cutter slides: the plane is
    the tangent at the boundary point nearest x + v·Ts1/2, not at x."""
    r = scenario.load(None, {"wall": {"enabled": True}})
    interp = scenario.build_interpreter(r)
    assert interp.config.wall is not None and interp.config.wall.lead_s == pytest.approx(r.rates.ts1_s / 2)
    centre = np.array([*r.constraint["centre_m"][:2], 0.0])
    x = centre + np.array([0.0199, 0.0, 0.0])  # 0.1 mm inside the 20 mm circle, on its +x side
    v = np.array([0.0, 0.1, 0.0])  # sliding counter-clockwise at 100 mm/s
    model = interp._wall(tuple(x), v, interp.constraint.query(*x))
    ahead = x + v * interp.config.wall.lead_s
    expect_n = (ahead - centre) / np.linalg.norm(ahead - centre)
    assert np.allclose(model["wall_normal"], expect_n, atol=1e-3)  # the polar table's circle; without the lead n_y = 0
    assert np.allclose(model["wall_point_m"], centre + 0.02 * expect_n, atol=1e-5)  # 10 µm; the lead moves it 250 µm
