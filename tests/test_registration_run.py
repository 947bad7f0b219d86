"""Registration in a lockstep run: before the first cycle the bone is touched where it truly
is, the host fits the plan to it from the touches and the bone model alone, and either moves
the constraint by the fit or keeps the cutter disarmed (the safety rule); the summary gets
the registration's figures and the cut is scored against the plan where the bone truly is."""

from __future__ import annotations

import numpy as np
import pytest

from knee_ctl import _native
from knee_ctl.config.scenario import ScenarioError, load
from knee_ctl.processes.lockstep import run_sim, simulate
from knee_ctl.registration import Rigid
from knee_ctl.wire.messages import COL

CUTTER_ON = _native.STATE_FLAGS["CUTTER_ON"]

#: An adult tibia under the cutter's start, its plateau 8 mm below it, displaced by the rig.
TIBIA = {
    "model": "material",
    "voxel_mm": 0.2,
    "workpiece": {"kind": "tibia", "position_mm": [150.0, 157.0, -8.0], "shaft_length_mm": 0.0},
    "displacement": {"kind": "given", "rotation_deg": [2.0, -3.0, 2.5], "translation_mm": [3.0, -2.5, 1.5]},
}


def _scenario(**registration) -> dict:
    return {"duration_s": 0.05, "cutting": TIBIA, "registration": registration, "peripherals": {"can": "none"}}


@pytest.fixture(scope="module")
def registered(tmp_path_factory):
    out = tmp_path_factory.mktemp("registered")
    res = load(None, _scenario())
    return res, run_sim(res, res.duration_s, out), out


@pytest.mark.slow
def test_a_registered_run_finds_the_bone_within_half_a_millimetre(registered):
    _, summary, _ = registered
    reg = summary["registration"]
    assert reg["passed"] and reg["points"] == 20 and reg["landmarks"] == 4
    assert reg["tre_max_mm"] < 0.5 and reg["tre_rms_mm"] <= reg["tre_max_mm"]
    assert reg["fit_rms_mm"] < 0.3 and reg["checkpoint_mm"] < 1.0
    est, true = (np.asarray(reg[k]["matrix"]) for k in ("estimated", "true"))
    assert np.abs(est[:3, 3] - true[:3, 3]).max() < 0.5e-3
    # The cut is scored (against the plan where the bone is); the cutter was armed.
    assert "cut" in summary


@pytest.mark.slow
def test_the_run_moves_the_plan_by_the_fit():
    res = load(None, _scenario())
    registered: dict = {}
    _, _, interp = simulate(res, 0.01, registered=registered)
    outcome = registered["outcome"]
    assert outcome.passed and interp.config.cutter
    # The constraint in force is the plan moved by the fit: a point of the plan's frame maps
    # where the fitted correction puts it.
    c = outcome.correction
    assert isinstance(c, Rigid) and interp.constraint.__class__.__name__ == "Placed"
    np.testing.assert_allclose(interp.constraint.origin, c.translation_m, atol=1e-12)


@pytest.mark.slow
def test_a_refused_registration_keeps_the_cutter_disarmed():
    """The safety rule: a fit outside the scenario's bounds is refused in one line, and the
    cutter is never powered in the run, whatever the handpiece asks."""
    res = load(None, _scenario(fit_rms_max_mm=0.001))
    registered: dict = {}
    tel, _, interp = simulate(res, 0.2, registered=registered)
    outcome = registered["outcome"]
    assert not outcome.passed and outcome.reason.startswith("registration: the fit's RMS is ")
    assert "registration.fit_rms_max_mm = 0.001" in outcome.reason and "\n" not in outcome.reason
    assert not interp.config.cutter
    assert not np.any(tel[:, COL["flags"]].astype(int) & CUTTER_ON)


@pytest.mark.slow
def test_the_cutter_runs_when_registration_passes():
    res = load(None, _scenario())
    tel, _, _ = simulate(res, 0.2, registered={})
    assert np.any(tel[:, COL["flags"]].astype(int) & CUTTER_ON)


def test_registration_needs_a_bone():
    with pytest.raises(ScenarioError, match=r"^registration: needs a bone to touch"):
        load(None, {"registration": {}})


@pytest.mark.slow
def test_a_bump_after_the_fit_is_found_stale_at_the_checkpoint_and_redone():
    """A loose clamp: the bone moves 2 mm after the first fit. Its checkpoint, touched after
    the fit, lies about 2 mm from where the fit puts it: refused (the cutter stays disarmed),
    and the registration is redone on the bone where it now is, which passes."""
    res = load(None, _scenario(bump_translation_mm=[2.0, 0.0, 0.0]))
    registered: dict = {}
    _, _, interp = simulate(res, 0.01, registered=registered)
    outcome = registered["outcome"]
    first, redone = outcome.summary["attempts"]
    assert not first["passed"] and first["refused"].startswith("registration: the checkpoint lies ")
    assert 1.0 < first["checkpoint_mm"] < 3.0
    assert outcome.summary["stale_detected"]
    assert redone["passed"] and redone["tre_max_mm"] < 0.5 and redone["checkpoint_mm"] < 1.0
    assert outcome.passed and interp.config.cutter


@pytest.mark.slow
def test_a_stale_registration_leaves_the_cutter_disarmed_until_redone_passes():
    """The same bump, with a bound the redone fit cannot meet: the cutter is never armed."""
    res = load(None, _scenario(bump_translation_mm=[2.0, 0.0, 0.0], fit_rms_max_mm=0.001))
    registered: dict = {}
    _, _, interp = simulate(res, 0.01, registered=registered)
    assert all(not a["passed"] for a in registered["outcome"].summary["attempts"])
    assert not interp.config.cutter


@pytest.mark.slow
def test_knee_ctl_sweep_varies_the_registrations_points_and_tabulates_its_figures(tmp_path):
    from importlib import resources
    from pathlib import Path

    from knee_ctl.tools.sweep import sweep

    scenario = Path(str(resources.files("knee_ctl").joinpath("scenarios/register_tibia.toml")))
    rows = sweep(scenario, {"registration.surface_points": [10, 20]}, 0.02, 1, tmp_path)
    shown = [{k: v for k, v in r.items() if k.startswith("registration") or k == "error"} for r in rows]
    assert [r["registration_points"] for r in rows] == [10, 20], shown
    assert all(r["error"] is None and r["registration_passed"] and r["registration_tre_max_mm"] < 1.0 for r in rows), shown
    assert "registration_tre_max_mm" in (tmp_path / "sweep.csv").read_text().splitlines()[0]


@pytest.mark.slow
def test_the_report_shows_the_registration_and_where_its_error_falls_on_the_plan(registered):
    from knee_ctl.run_folder.registration_plot import FILE_NAME, error_field
    from knee_ctl.run_folder.report import verdicts, write_report

    res, summary, out = registered
    page = write_report(out).read_text()
    assert (out / FILE_NAME).is_file() and FILE_NAME in page
    shown = {v.name: v for v in verdicts(summary)}
    assert shown["registration"].ok is True and shown["registration"].shown.startswith("passed")
    assert shown["TRE max"].shown == f"{summary['registration']['tre_max_mm']:g} mm"
    # The map is the fit's error against the truth: at the plan's surface points (inside the
    # region it draws) it reaches the summary's figures, which come from the same two poses.
    reg = summary["registration"]
    est, true = (np.asarray(reg[k]["matrix"]) for k in ("estimated", "true"))
    w = res.cutting.workpiece
    nominal = Rigid.from_pose(w.position_m, w.rotation_rad)
    here = error_field(est, true, nominal, np.array([[0.15, 0.157, -0.008]]))[0]
    assert 0.0 < here * 1e3 < 2.0 * reg["tre_max_mm"] + 0.1


def test_the_error_field_is_a_rigid_motions_error():
    from scipy.spatial.transform import Rotation

    from knee_ctl.run_folder.registration_plot import error_field

    nominal = Rigid.from_pose((0.1, 0.2, -0.01), (0.0, 0.0, 0.3))
    true = nominal.to_json()["matrix"]
    pts = np.random.default_rng(3).uniform(-0.05, 0.05, (200, 3)) + np.array([0.1, 0.2, -0.01])
    # A translation of the fit is the same error everywhere.
    offset = np.array([0.3e-3, -0.4e-3, 0.0])
    shifted = Rigid(nominal.rotation, tuple(np.asarray(nominal.translation_m) + offset))
    e = error_field(np.asarray(shifted.to_json()["matrix"]), np.asarray(true), nominal, pts)
    assert np.allclose(e, 0.5e-3, atol=1e-12)
    # A turn of the fit about the bone's origin: no error there, growing as the distance from its axis.
    turned = Rigid(Rotation.from_rotvec([0.0, 0.0, 1e-3]) * nominal.rotation, nominal.translation_m)
    e = error_field(np.asarray(turned.to_json()["matrix"]), np.asarray(true), nominal, pts)
    radial = np.hypot(*(pts[:, :2] - np.array([0.1, 0.2])).T)
    assert np.allclose(e, 2 * np.sin(0.5e-3) * radial, rtol=1e-6, atol=1e-12)
    assert error_field(np.asarray(turned.to_json()["matrix"]), np.asarray(true), nominal, np.array([[0.1, 0.2, 0.0]]))[0] < 1e-12
