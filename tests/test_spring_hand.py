"""The spring hand of eq. 5.49 from the scenario file to the simulated rig, in lockstep
(the same checks as the real-time loop's `hand` service)."""

import re

import msgspec
import numpy as np
import pytest

from knee_ctl.config.scenario import SPRING_HAND, Resolved, ScenarioError, encode_json, load, with_spring_hand
from knee_ctl.control.build import build_interpreter
from knee_ctl.processes.lockstep import LockstepWorld
from knee_ctl.wire.messages import StateView


def test_the_scenario_reads_the_spring_hand_with_si_defaults():
    r = load(overrides={"hand": {"model": "eq5.49", "stiffness_n_per_m": 800.0}})
    assert msgspec.to_builtins(r.hand) == {"model": "spring", "stiffness_n_per_m": 800.0, "damping_n_s_per_m": 5.0, "force_limit_n": 15.0}
    with pytest.raises(ScenarioError, match=re.escape("hand.stiffness_n_per_m")):
        load(overrides={"hand": {"model": "spring", "stiffness_n_per_m": -1.0}})
    with pytest.raises(ScenarioError, match=r"\[hand\] has unknown field"):
        load(overrides={"hand": {"model": "spring", "stiffnes_n_per_m": 1.0}})
    r = load(overrides={"hand": {"model": "spring", "force_limit_n": 30.0}})
    assert any("hand.force_limit_n" in w for w in r.warnings)


def test_live_replaces_a_scripted_hand_and_keeps_a_spring_one(default_resolved):
    r, note = with_spring_hand(default_resolved)
    assert r.hand == SPRING_HAND and "eq6.17" in note
    assert default_resolved.hand.model == "eq6.17", "the original is left alone"
    assert with_spring_hand(r) == (r, None)


def test_the_mouse_hand_pulls_the_cutter_in_lockstep(default_resolved):
    r, _ = with_spring_hand(default_resolved)
    world = LockstepWorld(r)
    sim = world.sim
    interp = build_interpreter(r)
    x0 = interp.arm.forward(StateView(sim.state()).q)
    with pytest.raises(ValueError, match=re.escape("hand.anchor_m")):
        sim.set_hand([float("inf"), 0.0, 0.0], True)
    sim.set_hand([x0[0] + 0.03, x0[1], x0[2]], True)  # 30 mm out: beyond the 20 mm boundary
    for _ in range(400):
        world.cycle(interp)
    x = interp.arm.forward(StateView(sim.state()).q)
    r_mm = np.hypot(x[0] - x0[0], x[1] - x0[1]) * 1e3
    # The constraint holds it at its 20 mm boundary (Fig. 7.12), within the thesis's penetration.
    assert 19.0 < r_mm < 20.5, r_mm
    truth = sim.truth()
    assert truth is not None, "a simulated rig has its ground truth"
    assert np.linalg.norm(truth["hand_force_n"]) > 5.0
    sim.set_hand([x0[0] + 0.03, x0[1], x0[2]], False)
    world.cycle(interp)
    truth = sim.truth()
    assert truth is not None and truth["hand_force_n"] == [0.0, 0.0, 0.0]
    world.close()
    # The resolved scenario stays JSON for the run folder, and reads back the same.
    assert msgspec.json.decode(encode_json(r), type=Resolved) == r
