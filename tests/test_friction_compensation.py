"""Friction compensation in the free zone ([friction_compensation], rust/dsp/src/tick/friction.rs):
the model `knee-ctl identify --friction` measures, the breakaway force it gives, and that it
never drifts. Lockstep: the same target, interpreter and rig as a real run."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest
from msgspec.structs import replace

from knee_ctl.config import resolved as r
from knee_ctl.config import scenario
from knee_ctl.config.scenario import ScenarioError, build_constraint
from knee_ctl.control.build import build_interpreter
from knee_ctl.processes.lockstep import LockstepWorld
from knee_ctl.strategies import NAMES
from knee_ctl.tools.breakaway import breakaway
from knee_ctl.tools.identify_friction import identify_friction
from knee_ctl.wire.messages import CMD, StateView

WALL_SCENARIO = str(resources.files("knee_ctl").joinpath("scenarios", "wall.toml"))


@pytest.fixture(scope="module")
def identified():
    return identify_friction(scenario.load())


def _table(share: float, identified) -> dict:
    j = identified.joints
    return {
        "enabled": True,
        "share": share,
        "coulomb_effort": [x.coulomb_effort for x in j],
        "stiction_effort": [x.stiction_effort for x in j],
    }


def _compensated(share: float, identified, strategy: str = "implicit-joint"):
    base = scenario.load(None, {"friction_compensation": _table(share, identified)})
    return replace(base, strategy=scenario.with_strategy(strategy).strategy)


def test_identify_finds_the_rigs_friction(identified):
    """Within 2 % of the rig file's break-away and sliding levels, and its viscous damping
    within 5 % (Z) or 0.05 N·m·s/rad (the arm's joints, which have none)."""
    for j, (est, true) in enumerate(zip(identified.joints, identified.truth, strict=True)):
        print(f"\njoint {j}: break-away {est.stiction_effort:.4f} ({true.stiction_effort}), sliding {est.coulomb_effort:.4f} ({true.coulomb_effort}), viscous {est.viscous:.4f} ({true.viscous})")
        assert est.stiction_effort == pytest.approx(true.stiction_effort, rel=0.02)
        assert est.coulomb_effort == pytest.approx(true.coulomb_effort, rel=0.02)
        assert est.viscous == pytest.approx(true.viscous, rel=0.05, abs=0.05)


@pytest.mark.parametrize("strategy", NAMES)
def test_the_free_zone_breaks_away_at_half_a_newton_with_compensation(identified, strategy):
    """The issue's goal: at most 0.5 N to start the cutter moving in zone I; without the
    compensation the same ramp takes more than 2 N (the joints' stiction)."""
    without = breakaway(scenario.with_strategy(strategy))
    with_fc = breakaway(_compensated(0.85, identified, strategy))
    print(f"\n[{strategy}] breakaway {without.force_n:.2f} N without, {with_fc.force_n:.2f} N with compensation")
    assert without.force_n is not None and without.force_n > 2.0
    assert with_fc.force_n is not None and with_fc.force_n <= 0.5


def _push_then_let_go(resolved, pull=lambda x: np.array([5e-4, 0.0, 0.0]), push_s: float = 0.5, after_s: float = 0.6, free_zone: bool = True, record_from_s: float | None = None):
    """A spring hand (2000 N/m, at most 5 N) pulls the resting cutter at x by the stretch
    `pull(x)` (m; 1 N along x by default) for `push_s` from 0.2 s, then leaves the handle;
    returns the cutter's positions (m) at each host cycle from `record_from_s` (by default the
    release). `free_zone`: the whole run stays in zone I."""
    record_from_s = 0.2 + push_s if record_from_s is None else record_from_s
    res = scenario.with_bare_hand(resolved, r.SpringHandConfig(stiffness_n_per_m=2000.0, damping_n_s_per_m=0.0, force_limit_n=5.0))
    world = LockstepWorld(res)
    interp = build_interpreter(res)
    after = []
    try:
        while world.state.time_s < 0.2 + push_s + after_s:
            state = StateView(world.sim.state())
            x = np.array(interp.arm.forward(state.q))
            pushing = 0.2 <= state.time_s < 0.2 + push_s
            world.sim.set_hand(tuple(x + pull(x)), pushing)
            if state.time_s >= record_from_s:
                after.append(x)
            world.cycle(interp)
            assert interp.last is not None and (interp.last.zone == 1 or not free_zone), "the experiment stays in the free zone"
    finally:
        world.close()
    return np.array(after)


@pytest.mark.parametrize("share", [0.85, 0.95])
def test_a_cutter_the_hand_lets_go_of_stops_and_a_resting_one_stays(identified, share):
    """No drift: let go after a push, the cutter stops within 0.3 s and then stays (the
    compensation leaves (1 − share) of the sliding friction); the largest share the target
    takes is tried too."""
    res = _compensated(share, identified)
    after = _push_then_let_go(res)
    coast = np.linalg.norm(after[-1] - after[0]) * 1e3
    print(f"\nshare {share}: the cutter coasted {coast:.3f} mm after the release")
    settled = after[round(0.3 / res.rates.ts1_s) :]
    assert np.ptp(settled, axis=0).max() < 1e-6, "still moving 0.3 s after the release"
    assert np.linalg.norm(after[1] - after[0]) > 0, "it was moving when released"


def test_on_the_wall_a_cutter_the_hand_lets_go_of_stops_and_stays():
    """With the wall the compensation works in every zone, since the wall holds the boundary.
    The shipped wall scenario (its table is identify's, below), the `wall` strategy (the
    free zone's gains everywhere): a hand that carries the cutter out to the 20 mm circle and
    slides it along, pressing out, then lets go. The cutter is still within 0.3 s, as in
    zone I, and no further than 0.1 mm past the boundary."""
    res = scenario.with_strategy("wall", WALL_SCENARIO)
    boundary = build_constraint(res)
    outward = _outward(res)

    def pull(x):
        out = outward(x)
        along = np.array([-out[1], out[0], 0.0])
        # Out at 5 N to the wall; there 4.4 N along it and 1.5 N out against it.
        return 2.5e-3 * out if boundary.penetration_many(x[None, :])[0] < -1e-3 else 2.2e-3 * along + 0.75e-3 * out

    after = _push_then_let_go(res, pull, push_s=1.5, free_zone=False)
    past = boundary.penetration_many(after)
    coast = np.linalg.norm(after[-1] - after[0]) * 1e3
    print(f"\nreleased {past[0] * 1e3:+.3f} mm past the boundary; coasted {coast:.3f} mm and came to rest {past[-1] * 1e3:+.3f} mm past it")
    assert abs(past[0]) < 0.1e-3, "the hand had the cutter on the wall"
    assert np.linalg.norm(after[1] - after[0]) > 0, "it was moving when released"
    settled = after[round(0.3 / res.rates.ts1_s) :]
    assert np.ptp(settled, axis=0).max() < 1e-6, "still moving 0.3 s after the release"
    assert past.max() < 0.1e-3


def test_on_the_wall_a_hand_pushing_straight_out_does_not_slide_the_cutter():
    """With the compensation working on the wall, a still joint's compensation of a push into
    the wall must not turn it into a slide along it. A spring hand pressing the cutter straight
    out against the 20 mm circle at 5 N: the cutter, on the wall, creeps less than 10 µm along
    it over the last 0.5 s."""
    res = scenario.with_strategy("wall", WALL_SCENARIO)
    outward = _outward(res)
    held = _push_then_let_go(res, lambda x: 2.5e-3 * outward(x), push_s=1.8, after_s=0.0, free_zone=False, record_from_s=1.5)
    past = build_constraint(res).penetration_many(held)
    creep = float(np.linalg.norm(held[-1] - held[0]))
    print(f"\npressed out at 5 N: {past.mean() * 1e3:+.3f} mm past the boundary, creeping {creep * 1e3:.4f} mm in 0.5 s")
    assert np.all(np.abs(past) < 0.1e-3), "the cutter is on the wall"
    assert creep < 10e-6


def _outward(res):
    """The 20 mm circle's outward direction in the XY plane at the cutter's x."""
    centre = np.array([*res.constraint["centre_m"], 0.0])

    def out(x: np.ndarray) -> np.ndarray:
        rel = (x - centre) * np.array([1.0, 1.0, 0.0])
        norm = np.linalg.norm(rel)
        return rel / norm if norm > 1e-6 else np.array([1.0, 0.0, 0.0])

    return out


def test_with_no_hand_the_compensation_moves_nothing(identified):
    """3 s at rest, no hand, the sensor's noise on: the joints do not move a count."""
    res = _compensated(0.95, identified)
    res = scenario.with_bare_hand(res, r.NoHandConfig())
    world = LockstepWorld(res)
    interp = build_interpreter(res)
    try:
        start = None
        flags = 0
        while world.state.time_s < 3.0:
            cmd = world.cycle(interp)
            flags |= cmd.flags
            if world.state.time_s > 0.05 and start is None:
                start = world.state.q.copy()
        assert flags & CMD["FRICTION"], "the host asked for the compensation"
        assert start is not None and np.array_equal(world.state.q, start)
    finally:
        world.close()


@pytest.mark.parametrize("wall", [False, True])
def test_the_host_asks_for_it_in_zone_one_only_unless_the_wall_holds_the_boundary(identified, wall):
    res = _compensated(0.85, identified)
    if wall:
        res = scenario.load(None, {"friction_compensation": _table(0.85, identified), "wall": {"enabled": True}})
    interp = build_interpreter(res)
    world = LockstepWorld(res)
    try:
        cmd = world.cycle(interp)
        assert cmd.flags & CMD["FRICTION"]
    finally:
        world.close()
    # Past the zone I/II surface the bit is off.
    state = StateView(world.sim.state())
    row = state.row.copy()
    x = np.array(interp.arm.forward(state.q))
    centre = np.array(res.constraint["centre_m"][:2])
    target = centre + 15e-3 * np.array([1.0, 0.0])
    row[list(range(5, 8))] = interp.arm.inverse((target[0], target[1], x[2]), elbow=state.q[1])
    cmd = interp.update(StateView(row), 0.0)
    assert interp.last is not None and interp.last.zone == 2
    assert bool(cmd.flags & CMD["FRICTION"]) == wall


@pytest.mark.parametrize(
    ("table", "field"),
    [
        ({"enabled": True}, "friction_compensation.coulomb_effort"),
        ({"enabled": True, "coulomb_effort": [0.4, 0.4, 3.0], "stiction_effort": [0.3, 0.45, 3.5]}, "friction_compensation.stiction_effort[0]"),
        ({"enabled": True, "share": 1.0, "coulomb_effort": [0.4, 0.4, 3.0], "stiction_effort": [0.45, 0.45, 3.5]}, "share"),
        ({"enabled": True, "velocity_band": [0.0, 0.05, 0.01], "coulomb_effort": [0.4, 0.4, 3.0], "stiction_effort": [0.45, 0.45, 3.5]}, "velocity_band"),
    ],
)
def test_a_bad_table_is_refused_naming_the_field(table, field):
    with pytest.raises(ScenarioError, match=field.replace("[", r"\[")):
        scenario.load(None, {"friction_compensation": table})


def test_the_shipped_wall_scenarios_table_is_what_identify_measures(identified):
    shipped = scenario.load(WALL_SCENARIO)
    model = shipped.target.friction
    assert model is not None and build_interpreter(shipped).config.friction
    for j, est in enumerate(identified.joints):
        assert model.coulomb_effort[j] == pytest.approx(est.coulomb_effort, rel=1e-3)
        assert model.stiction_effort[j] == pytest.approx(est.stiction_effort, rel=1e-3)


def test_breakaway_reports_the_worst_of_its_directions():
    """Each direction is its own ramp (the +x one is breakaway's default), and the worst is the
    largest force, or a direction that never moved."""
    from knee_ctl.tools.breakaway import Breakaway, every_direction, worst

    res = scenario.with_strategy("damping")
    found = every_direction(res, (0.0, 60.0))
    assert [b.direction_deg for b in found] == [0.0, 60.0]
    assert found[0].force_n == pytest.approx(breakaway(res).force_n)
    assert worst(found).force_n == max(b.force_n for b in found)
    stuck = Breakaway("x", None, None, None, 120.0)
    assert worst([*found, stuck]) is stuck
