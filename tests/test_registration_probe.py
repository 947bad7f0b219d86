"""Touches made by the arm: the rig's probing hand brings the stopped cutter onto the bone, the
host captures each point by its contact rule from the encoders and the force sensor, and the
fit runs on those points in simulated time before the cut (docs/registration.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from knee_ctl import _native
from knee_ctl.config.scenario import ScenarioError, load
from knee_ctl.control.build import build_interpreter
from knee_ctl.processes.lockstep import LockstepWorld, run_sim, simulate
from knee_ctl.registration.probing import SAFE_HEIGHT_M, Capture, ContactRule, touch_by_arm
from knee_ctl.registration.study import KEPT_M
from knee_ctl.registration.surface import Surface
from knee_ctl.wire.messages import COL

CUTTER_ON = _native.STATE_FLAGS["CUTTER_ON"]
SCENARIO = Path(__file__).parent.parent / "knee_ctl" / "scenarios" / "register_tibia.toml"

#: An adult tibia under the cutter's start, displaced by the rig; its ball cutter is the probe.
TIBIA = {
    "model": "material",
    "voxel_mm": 0.2,
    "cutter": {"kind": "ball", "diameter_mm": 2.0},
    "workpiece": {"kind": "tibia", "position_mm": [130.0, 157.0, -12.0], "shaft_length_mm": 0.0},
    "displacement": {"kind": "given", "rotation_deg": [2.0, -3.0, 2.5], "translation_mm": [3.0, -2.5, 1.5]},
}

#: What a captured centre may lie off the true offset surface: the encoders' half count at the
#: tip (joint 1's 31.4 µrad over the arm's 0.32 m reach, 10 µm; Z's 2.5 µm), the contact's
#: deflection under the hand's 12 N (push / K_E1 = 24 µm), the ball's contact read at its 128
#: sample points, the lowest 20° off its pole (it sinks up to r (1 - 15/16) = 63 µm before one
#: meets a face), and the voxelised surface's smoothing by the 12-sample plane that measures
#: the distance (50 µm at 0.2 mm voxels).
BOUND_M = 10e-6 + 24e-6 + 63e-6 + 50e-6


def _scenario(**registration) -> dict:
    return {
        "duration_s": 0.05,
        "cutting": TIBIA,
        "registration": {"touches": "arm", **registration},
        "peripherals": {"can": "none"},
        "safety": {"monitor_margin_mm": 100.0},
    }


def _world(res):
    world = LockstepWorld(res)
    interp = build_interpreter(res)
    w = world.workpiece_start
    truth = Surface.from_grid(w["materials"], w["origin_m"], float(w["voxel_m"]), below_top_m=KEPT_M)
    return world, interp, truth


@pytest.fixture(scope="module")
def touched():
    """Six aims on the true surface, two of them 30 mm out in the air (a touch that meets nothing)."""
    res = load(None, _scenario())
    world, interp, truth = _world(res)
    top = truth.points_m[:, 2].max()
    up = np.flatnonzero((truth.normals[:, 2] > 0.9) & (truth.points_m[:, 2] > top - 3e-3))
    side = np.flatnonzero((np.abs(truth.normals[:, 2]) < 0.2) & (truth.points_m[:, 2] > top - 15e-3))
    rng = np.random.default_rng(3)
    idx = np.concatenate([rng.choice(up, 3, replace=False), rng.choice(side, 1, replace=False)])
    p, n = truth.points_m[idx], truth.normals[idx]
    aims = p + 1e-3 * n
    dirs = -n
    # In the air: 30 mm beside the bone's side point, coming in along the same direction.
    air = aims[-1:] + 30e-3 * n[-1:]
    aims, dirs = np.vstack([aims, air]), np.vstack([dirs, dirs[-1:]])
    got = touch_by_arm(world, interp, res.rates.ts1_s, aims, dirs, dirs, float(top) + SAFE_HEIGHT_M)
    return res, truth, aims, got


@pytest.mark.slow
def test_a_touched_point_lies_on_the_true_surface_within_the_bound(touched):
    _, truth, aims, got = touched
    assert got.met[:4].all(), got.met
    _, signed = truth.closest(got.centres_m[:4], 1e-3)
    assert np.abs(signed).max() < BOUND_M, signed
    # Pressed in, not hovering: the centre lies at or inside the offset surface.
    assert np.median(signed) < 20e-6
    # Each captured near where it was aimed: the joints' stiction holds the cutter short of the
    # hand's path by a millimetre or so (a hand's spring of 5000 N/m against 0.45 N·m).
    assert np.linalg.norm(got.centres_m[:4] - aims[:4], axis=1).max() < 2.0e-3
    assert got.seconds > 0 and got.figures["captured"] == 4


@pytest.mark.slow
def test_a_touch_that_meets_nothing_captures_nothing(touched):
    _, _, _, got = touched
    assert not got.met[4] and np.isnan(got.centres_m[4]).all()


@pytest.mark.slow
def test_the_rule_does_not_fire_in_free_air(touched):
    """The touch in the air is a whole touch in free air: carried up, over and down, settled,
    50 mm of approach, the turn back and the retract. The rule never fires, though the force
    along the approach reaches that of the moving arm's friction and damping."""
    _, _, _, got = touched
    assert not got.met[4]
    assert got.figures["moving_force_max_n"] > 3.0


def test_the_rule_fires_on_force_with_the_tip_at_rest():
    """The rule on its own: a risen force must hold over its hold time with the tip's approach
    at rest."""
    res = load(None, _scenario())
    arm = build_interpreter(res).arm
    q = np.array([0.5, 1.2, -0.01])
    down = (0.0, 0.0, -1.0)
    cap = Capture(ContactRule(), arm, down)
    cap.feed(q, np.array([0.0, 0.0, -5e-3]), [0.0, 0.0, -5.0], 0.005)  # the approach: 5 N at 5 mm/s
    cap.feed(q, np.zeros(3), [0.0, 0.0, -10.0], 0.005)
    assert cap.point_m is None  # one period is under the 20 ms hold
    cap.feed(q, np.array([0.0, 0.0, -3e-3]), [0.0, 0.0, -10.0], 0.005)  # still coming in at 3 mm/s
    for _ in range(3):
        cap.feed(q, np.zeros(3), [0.0, 0.0, -10.0], 0.005)
    assert cap.point_m is None
    cap.feed(q, np.zeros(3), [0.0, 0.0, -10.0], 0.005)
    assert cap.point_m is not None
    np.testing.assert_allclose(cap.point_m, arm.forward(q))
    # Sliding along the bone (the contact has no friction), pressed in: it fires.
    slide = Capture(ContactRule(), arm, down)
    for fz in (-5.0, -10.0, -10.0, -10.0, -10.0):
        slide.feed(q, np.array([0.02, 0.0, -1e-4]), [0.0, 0.0, fz], 0.005)
    assert slide.point_m is not None and slide.speed_m_per_s < 2e-3
    # Under the force, a steady force at rest (stiction holding the cutter), or a pull outward
    # (the hand turning back): none of them fires.
    for forces in ([-5.0, -6.0, -7.0, -7.5], [-9.0] * 10, [-5.0, 0.0, 5.0, 10.0, 12.0, 12.0, 12.0, 12.0]):
        other = Capture(ContactRule(), arm, down)
        for fz in forces:
            other.feed(q, np.zeros(3), [0.0, 0.0, fz], 0.005)
        assert other.point_m is None, forces


@pytest.fixture(scope="module")
def registered(tmp_path_factory):
    res = load(None, _scenario())
    return res, run_sim(res, res.duration_s, tmp_path_factory.mktemp("probed"))


@pytest.mark.slow
def test_an_arm_registered_run_passes_and_keeps_its_fields(registered):
    _, summary = registered
    reg = summary["registration"]
    assert reg["passed"] and reg["touches"] == "arm"
    # Every touch captured, or (a surface point) named as missed and not used.
    assert reg["captured"] + len(reg["missed"]) == 25 and reg["used"] + len(reg["rejected"]) == 20 - len(reg["missed"])
    assert reg["tre_max_mm"] < 0.5 and reg["fit_rms_mm"] < 0.3 and reg["checkpoint_mm"] < 1.0
    for key in ("points", "landmarks", "used", "missed", "rejected", "landmark_rms_mm", "tre_rms_mm", "estimated", "true"):
        assert key in reg, key
    assert reg["touch_s"] > 10.0 and reg["capture_rule"] == ContactRule().to_json()
    assert "cut" in summary


@pytest.mark.slow
def test_the_cutter_stays_off_while_probing_and_runs_once_passed():
    res = load(None, _scenario())
    registered: dict = {}
    tel, _, interp = simulate(res, 0.2, registered=registered)
    assert registered["outcome"].passed and interp.config.cutter
    assert np.any(tel[:, COL["flags"]].astype(int) & CUTTER_ON)
    # The cut's telemetry starts after the touches' simulated time.
    assert tel[0, COL["time_s"]] >= registered["outcome"].summary["touch_s"] - 0.01


@pytest.mark.slow
def test_an_arm_refusal_keeps_the_cutter_disarmed():
    res = load(None, _scenario(fit_rms_max_mm=0.001))
    registered: dict = {}
    tel, _, interp = simulate(res, 0.2, registered=registered)
    assert not registered["outcome"].passed and "registration.fit_rms_max_mm = 0.001" in registered["outcome"].reason
    assert not interp.config.cutter and not np.any(tel[:, COL["flags"]].astype(int) & CUTTER_ON)


@pytest.mark.slow  # the shipped scenario's whole touch sequence (about 350 s of simulated probing): make test-slow
def test_the_displaced_register_tibia_passes_by_the_arm(tmp_path):
    res = load(SCENARIO, None)
    assert res.registration is not None and res.registration.touches == "arm"
    summary = run_sim(res, 0.05, tmp_path)
    reg = summary["registration"]
    assert reg["passed"], reg.get("refused")
    # Within the docs' goal (TRE under 0.5 mm), and the scenario's bounds.
    assert reg["tre_max_mm"] < 0.5 and reg["fit_rms_mm"] < 0.3 and reg["checkpoint_mm"] < 1.0


def test_arm_touches_need_the_ball_the_probe_is():
    s = _scenario()
    s["cutting"] = {**TIBIA, "cutter": {"kind": "ball", "diameter_mm": 6.0}}
    with pytest.raises(ScenarioError, match=r'registration.touches = "arm": .*radius registration.probe_radius_mm = 1 mm'):
        load(None, s)
    with pytest.raises(ScenarioError, match=r"registration\.bump_translation_mm"):
        load(None, _scenario(bump_translation_mm=[2.0, 0.0, 0.0]))
