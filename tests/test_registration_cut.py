"""The registered cut: the milling hand mills the plan where the registration put it (its path
moved by the fitted correction, firmware_sim/src/mill.rs's Placement), and the cut is scored
against the plan where the bone truly is. bone_tibial_registered.toml's tibia is displaced by
the rig's draw; without the registration the same hand mills the nominal plan into it."""

from __future__ import annotations

import json
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from knee_ctl.config.load import resolve
from knee_ctl.config.scenario import load
from knee_ctl.control.build import build_interpreter
from knee_ctl.processes.lockstep import LockstepWorld, simulate
from knee_ctl.registration import Rigid
from knee_ctl.registration.procedure import Outcome, place_hand
from knee_ctl.run_folder.workpiece import FILE_NAME as WORKPIECE_NAME
from knee_ctl.run_folder.workpiece import cut_summary

SCENARIO = Path(str(resources.files("knee_ctl").joinpath("scenarios/bone_tibial_registered.toml")))

#: A milling hand in free air: bone_tibial_registered's law without the bone, its hand on a
#: 4 × 4 mm square about the start, one 0.5 mm layer at 20 mm/s, done within 1.5 s.
SMALL_HAND = {"centre_mm": [130.0, 157.0], "half_size_mm": [2.0, 2.0], "top_mm": -1.0, "depth_mm": 0.5, "layer_mm": 0.5, "step_over_mm": 2.0, "feed_mm_s": 20.0, "margin_mm": 0.5, "noise_n": 0.0}


def _data(**over) -> dict:
    """The shipped scenario's data; a table given as None is left out, a dict updates it."""
    data = tomllib.loads(SCENARIO.read_text())
    for k, v in over.items():
        if v is None:
            data.pop(k, None)
        else:
            data[k] = {**data.get(k, {}), **v}
    return data


def _free() -> dict:
    return _data(registration=None, cutting=None, peripherals={"can": "none"}, hand=SMALL_HAND)


def _passed(rotation: Rotation, translation_m: tuple[float, float, float]) -> Outcome:
    return Outcome(True, None, Rigid(rotation, translation_m), {})


def _cutter_after(world: LockstepWorld, interp, seconds: float) -> np.ndarray:
    for _ in range(round(seconds / 0.005)):
        world.cycle(interp)
    return np.asarray(interp.arm.forward(world.state.q))


def test_the_binding_refuses_a_placement_that_is_no_rotation_or_too_far_naming_the_field():
    res = resolve(_free(), SCENARIO.parent)
    world = LockstepWorld(res)
    shear = {"rotation": [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "translation_m": [0.0, 0.0, 0.0]}
    with pytest.raises(ValueError, match=r"^placement\.rotation: not a rotation"):
        world.sim.place_hand(json.dumps(shear))
    far = {"rotation": np.eye(3).tolist(), "translation_m": [0.06, 0.0, 0.0]}
    with pytest.raises(ValueError, match=r"^placement\.translation_m: 0\.06 m, over 0\.05 m"):
        world.sim.place_hand(json.dumps(far))
    with pytest.raises(ValueError, match=r"^placement: .*unknown field"):
        world.sim.place_hand(json.dumps({**far, "translation_mm": [0, 0, 0]}))
    # Another hand has no path to place.
    other = LockstepWorld(load(None, {"peripherals": {"can": "none"}}))
    with pytest.raises(ValueError, match=r"only the milling hand"):
        other.sim.place_hand(json.dumps({**far, "translation_m": [0.0, 0.0, 0.0]}))


def test_a_passed_registration_moves_the_milling_hands_path():
    """A tiny run in free air: the hand's path placed by a turn of 3° about the square's centre
    and 3 mm, 2 mm along x, y leaves the cutter where the unplaced path leaves it, moved so
    (within 0.2 mm: the joints' stiction holds each short of its path's end alike). Placed
    again, the hand starts its pass over; a refused registration places nothing."""
    res = resolve(_free(), SCENARIO.parent)
    plain, placed = LockstepWorld(res), LockstepWorld(res)
    turn, centre, shift = Rotation.from_euler("z", 3.0, degrees=True), np.array([0.13, 0.157, 0.0]), np.array([0.003, 0.002, 0.0])
    t = centre - turn.apply(centre) + shift
    assert place_hand(placed.sim, res.hand, _passed(turn, (float(t[0]), float(t[1]), float(t[2]))))
    assert not place_hand(plain.sim, res.hand, Outcome(False, "refused", None, {}))
    a = _cutter_after(plain, build_interpreter(res), 2.0)
    interp = build_interpreter(res)
    b = _cutter_after(placed, interp, 2.0)
    want = turn.apply(a - centre) + centre + shift
    assert np.linalg.norm(b - want) < 0.2e-3, (a, b, want)
    # Placed again (back where the plan was), the hand starts its pass over and ends where
    # the unplaced one did.
    assert place_hand(placed.sim, res.hand, _passed(Rotation.identity(), (0.0, 0.0, 0.0)))
    again = _cutter_after(placed, interp, 3.0)
    assert np.linalg.norm(again - a) < 0.2e-3, (a, again)


#: A displaced tibia within the scenario's bounds (5 mm and 5°), given rather than drawn so that
#: the raster's first lines, on the plan's −y side, already lie on bone outside the true plan.
GIVEN = {"kind": "given", "rotation_deg": [0.0, 0.0, 3.0], "translation_mm": [0.0, 4.0, 0.0]}
#: 18 s: the hand's 15 mm descent and its first lines through the plateau (cutting from ~13 s).
SHORT_S = 18.0


def _cut(data: dict, out: Path) -> tuple[dict, dict]:
    """A lockstep run of SHORT_S without its recording, its cut scored as `knee-ctl sim`
    scores it (against the plan where the bone truly is): (cut, what simulate kept of the
    registration)."""
    res = resolve(data, SCENARIO.parent)
    registered: dict = {}
    out.mkdir()
    simulate(res, SHORT_S, cut_dir=out, registered=registered)
    return cut_summary(res, registered["true_plan"], out / WORKPIECE_NAME), registered


@pytest.mark.slow
def test_registration_buys_a_cut_within_a_millimetre_where_the_nominal_plan_overcuts(tmp_path):
    """The same displaced bone, cut for 18 s with and without the registration, each scored
    against the plan where the bone truly is: registered, the over-cut stays under 7.5's 1 mm;
    without, the hand mills the nominal plan into the bone, millimetres past the true one
    (measured 0.12 mm against 3.05 mm)."""
    over = {"cutting": {"displacement": GIVEN}, "peripherals": {"can": "none"}}
    a, kept = _cut(_data(**over), tmp_path / "registered")
    b, nominal = _cut(_data(**over, registration=None), tmp_path / "nominal")
    assert kept["outcome"].passed and kept["outcome"].summary["tre_max_mm"] < 0.5 and "outcome" not in nominal
    assert a["removed_mm3"] > 50.0 and b["removed_mm3"] > 20.0, "both cut bone"
    assert a["overcut_max_mm"] < 1.0
    assert b["overcut_max_mm"] > a["overcut_max_mm"] + 2.0, (a["overcut_max_mm"], b["overcut_max_mm"])
