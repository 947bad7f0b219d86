"""Registration in a run: before cutting, the bone is touched, the fit is made and checked, and
the host either moves the plan by the fitted transform or keeps the cutter disarmed.

Two sides, kept apart. The world's (the simulated rig's grid at the bone's true pose, which
only the simulator has): the touches, made by :mod:`knee_ctl.registration.touches` as the
scripted probe makes them, and the scoring against the true pose. The host's: the bone model
(the plan's, voxelised at the nominal pose by the rig's own code, as a CT segmentation would
give it), the fit, the checks against the scenario's bounds, and what follows from them.

The safety rule: the cutter is armed only by a registration that passed. A refused one leaves
the interpreter's cutter bit off for the run (:func:`apply_to_host`), whatever the handpiece
asks."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from dataclasses import replace as dc_replace
from typing import Any

import numpy as np
from msgspec.structs import replace
from scipy.spatial.transform import Rotation

from knee_ctl.registration.fit import FitLimits, RegistrationError, checkpoint_error, register, target_error
from knee_ctl.registration.probing import SAFE_HEIGHT_M, Touched
from knee_ctl.registration.study import KEPT_M, voxelise
from knee_ctl.registration.surface import Surface
from knee_ctl.registration.touches import ProbeModel, approach, capture, landmark_sites, landmark_touches, reachable, spread
from knee_ctl.registration.transform import Points, Rigid

#: How much of the bone, from its top, the incision exposes to the probe.
EXPOSED_M = 25e-3

#: The arm's touches: (aims, the hand's approach directions, the host's, safe height; base frame, m)
#: to what was captured.
Arm = Callable[[Points, Points, Points, float], Touched]


@dataclass(frozen=True)
class Outcome:
    """What the registration decided: `passed`, or `reason` (one line); `correction` the
    base-frame motion of the plan (fitted pose after the nominal's inverse)."""

    passed: bool
    reason: str | None
    correction: Rigid | None
    summary: dict[str, Any]


def bone_model(cutting: Any) -> tuple[Rigid, Surface]:
    """The plan's bone: its nominal pose and its surface in its own frame, voxelised by the
    rig at the nominal pose (no displacement)."""
    nominal = Rigid.from_pose(cutting.workpiece.position_m, cutting.workpiece.rotation_rad)
    w = voxelise(replace(cutting, displacement=None))
    return nominal, Surface.from_grid(w["materials"], w["origin_m"], float(w["voxel_m"]), to_bone=nominal.inverse(), below_top_m=KEPT_M)


def register_run(resolved: Any, world: dict[str, Any], constraint: Any, arm: Arm | None = None) -> Outcome:
    """The registration phase of a run. `world` is the rig's workpiece at the start (its grid
    and true pose: the world's side only); `constraint` the plan as stated (nominal). With
    `arm` (registration.touches = "arm"), the touches are made by the rig's probing hand and
    captured by the host's contact rule; without, computed (touches.py).

    With a scripted bump (a loose clamp), the bone moves after the first fit and before its
    checkpoint is touched: the checkpoint finds the registration stale, the cutter stays
    disarmed, and the registration is redone on the bone where it now is."""
    reg = resolved.registration
    nominal, model = bone_model(resolved.cutting)
    probe = ProbeModel(radius_m=reg.probe_radius_m, landmark_sigma_m=reg.landmark_sigma_m, noise_m=reg.noise_m)
    rng = np.random.default_rng([resolved.seed, 0x2E9])
    targets = _planned_cut(model, nominal, constraint)
    # The world's side: the bone where it is at the start of the run.
    now = (Rigid.from_pose(world["true_position_m"], world["true_rotation_rad"]), Surface.from_grid(world["materials"], world["origin_m"], float(world["voxel_m"]), below_top_m=KEPT_M))
    attempts = []
    if reg.bump_translation_m is not None or reg.bump_rotation_rad is not None:
        # Before the bump it lay where the bump's inverse puts it.
        turn = Rotation.from_rotvec(reg.bump_rotation_rad or (0.0, 0.0, 0.0))
        move = np.asarray(reg.bump_translation_m or (0.0, 0.0, 0.0))
        pose = now[0]
        before = Rigid(turn.inv() * pose.rotation, tuple(float(v) for v in np.asarray(pose.translation_m) - move))  # type: ignore[arg-type]
        w = voxelise(replace(resolved.cutting, displacement=None, workpiece=_at(resolved.cutting.workpiece, before)))
        attempts.append(_attempt(reg, probe, rng, model, nominal, targets, (before, Surface.from_grid(w["materials"], w["origin_m"], float(w["voxel_m"]), below_top_m=KEPT_M)), now))
    attempts.append(_attempt(reg, probe, rng, model, nominal, targets, now, now, arm))
    last = attempts[-1]
    summary = dict(last.summary)
    if len(attempts) > 1:
        summary.update(attempts=[a.summary for a in attempts], stale_detected=not attempts[0].passed)
    return Outcome(last.passed, last.reason, last.correction, summary)


def _at(workpiece: Any, pose: Rigid) -> Any:
    p, r = pose.pose()
    return replace(workpiece, position_m=p, rotation_rad=r)


def _attempt(
    reg: Any, probe: ProbeModel, rng: np.random.Generator, model: Surface, nominal: Rigid, targets: Points, touched_on: tuple[Rigid, Surface], checked_on: tuple[Rigid, Surface], arm: Arm | None = None
) -> Outcome:
    """One registration: the touches on the bone as `touched_on` has it, the checkpoint on it
    as `checked_on` has it (the world's side), the fit and its checks (the host's), the TRE
    against `checked_on`'s pose, where the bone is when the cut begins."""
    true, truth = touched_on
    # The exposed bone: its upper 25 mm, reachable from above or the side.
    eligible = reachable(model) & (model.points_m[:, 2] > float(model.points_m[:, 2].max()) - EXPOSED_M)
    sites = spread(model, reg.landmarks + reg.surface_points + 1, rng, eligible)
    lm_sites, sf_sites, cp_site = sites[: reg.landmarks], sites[reg.landmarks : -1], sites[-1:]
    _, idx = model.tree.query(sf_sites)
    _, cp_idx = model.tree.query(cp_site)
    cp_normal = model.normals[int(np.asarray(cp_idx).reshape(-1)[0])]
    cp_planned = cp_site[0] + probe.radius_m * cp_normal
    made: dict[str, Any] = {"touches": "computed"}
    cp_missed = False
    blocked = np.zeros(reg.surface_points, dtype=bool)
    if arm is None:
        lm_touched = landmark_touches(true, lm_sites, model, probe, rng)
        centres, met, blocked = approach(truth, nominal.apply(sf_sites), -np.asarray(nominal.rotation.apply(model.normals[idx])), probe.radius_m)
        touched = capture(centres[met], truth, probe, rng)
        # The checkpoint is a divot in the bone, away from the cut: the ball seats in it, its
        # centre a radius out along the surface's normal, wherever the bone now is.
        checkpoint = checked_on[0].apply(cp_planned[None, :])[0] + rng.normal(scale=probe.noise_m or 1e-12, size=3)
    else:
        # The world's side: the hand comes in on each landmark where the eye finds it on the
        # bone, on each surface point where the plan puts it, and on the checkpoint's divot,
        # each along its surface's inward normal; its centre is aimed a radius out.
        # Each comes in along the surface's normal smoothed over its neighbours (a sample's own
        # is a voxel face's, off by up to 45°).
        lm_p, _ = landmark_sites(lm_sites, model, probe, rng)
        lm_n, sf_n, cp_n = model.normal_at(lm_p), model.normal_at(sf_sites), model.normal_at(cp_site)
        rot = true.rotation
        aims = np.vstack([true.apply(lm_p + probe.radius_m * lm_n), nominal.apply(sf_sites + probe.radius_m * sf_n), true.apply(cp_site + probe.radius_m * cp_n)])
        dirs = -np.vstack([rot.apply(lm_n), nominal.rotation.apply(sf_n), rot.apply(cp_n)])
        # The host knows each approach as the plan has it: the model's normal at the planned site.
        host_dirs = -np.asarray(nominal.rotation.apply(np.vstack([model.normal_at(lm_sites), sf_n, cp_n])))
        safe_z = float(nominal.apply(model.points_m)[:, 2].max()) + SAFE_HEIGHT_M
        got = arm(aims, dirs, host_dirs, safe_z)
        # The host's side: what its rule captured, plus the scenario's added noise.
        c = got.centres_m + (rng.normal(scale=probe.noise_m, size=got.centres_m.shape) if probe.noise_m > 0 else 0.0)
        n_lm, n_sf = reg.landmarks, reg.surface_points
        lm_touched = c[:n_lm][got.met[:n_lm]]
        met = got.met[n_lm : n_lm + n_sf]
        touched = c[n_lm : n_lm + n_sf][met]
        checkpoint, cp_missed = c[-1], not bool(got.met[-1])
        made = got.figures
    # A probe that met nothing captured nothing: named, and not used.
    why = "the probe met nothing where the plan puts the bone" if arm is None else "the contact rule captured nothing (it met nothing, or slid along the bone)"
    over = "its way in meets the bone before its aim (an overhang, where the bone truly is)"
    missed = [f"surface point {i}: {over if blocked[i] else why}; not used" for i in np.flatnonzero(~met)]

    # The host's side: the fit from the touches and the model alone.
    _, lm_idx = model.tree.query(lm_sites)
    planned_lm = lm_sites + probe.radius_m * model.normals[lm_idx]
    out: dict[str, Any] = {"landmarks": reg.landmarks, "points": reg.surface_points, "missed": missed, "probe_radius_mm": reg.probe_radius_m * 1e3, "true": checked_on[0].to_json(), **made}
    try:
        fit = register(model, planned_lm, lm_touched, touched, probe.radius_m, FitLimits())
        if cp_missed:
            raise RegistrationError("registration: the probe met nothing at the checkpoint (the bone is not where the fit can check it); register again")
    except RegistrationError as e:
        return Outcome(False, str(e), None, {**out, "passed": False, "refused": str(e)})
    if arm is None:
        cp = checkpoint_error(fit.transform, cp_planned, checkpoint)
    else:
        # The rig's bone has no divot to seat the ball: the arm's checkpoint is a point on the
        # surface, checked by its distance from the fitted bone (along the normal).
        cp = float(abs(model.closest(fit.transform.inverse().apply(checkpoint.reshape(1, 3)), probe.radius_m)[1][0]))
    tre_max, tre_rms = target_error(fit.transform, checked_on[0], targets)
    summary = {
        **out,
        "used": len(fit.used),
        "rejected": [{"index": i, "distance_mm": round(d * 1e3, 3), "why": why} for i, d, why in fit.rejected],
        "fit_rms_mm": round(fit.fit_rms_m * 1e3, 4),
        "landmark_rms_mm": round(fit.landmark_rms_m * 1e3, 4),
        "checkpoint_mm": round(cp * 1e3, 4),
        "tre_max_mm": round(tre_max * 1e3, 4),
        "tre_rms_mm": round(tre_rms * 1e3, 4),
        "tre_over": f"{len(targets)} points of the bone's surface inside the plan",
        "estimated": fit.transform.to_json(),
    }
    reason = None
    if fit.fit_rms_m > reg.fit_rms_max_m:
        reason = f"registration: the fit's RMS is {fit.fit_rms_m * 1e3:.3f} mm, over registration.fit_rms_max_mm = {reg.fit_rms_max_m * 1e3:g}; touch the bone again"
    elif cp > reg.checkpoint_max_m:
        reason = (
            f"registration: the checkpoint lies {cp * 1e3:.3f} mm from where the fit puts it, over registration.checkpoint_max_mm = {reg.checkpoint_max_m * 1e3:g} "
            "(the bone moved, or the fit is wrong); register again"
        )
    if reason is not None:
        return Outcome(False, reason, None, {**summary, "passed": False, "refused": reason})
    return Outcome(True, None, nominal.inverse().then(fit.transform), {**summary, "passed": True})


def _planned_cut(model: Surface, nominal: Rigid, constraint: Any) -> Points:
    """The bone's surface samples (bone frame) inside the plan (zones I-II of the nominal
    constraint): the surface the cut changes, over which the TRE is taken. All samples if the
    plan reaches none."""
    zones = np.asarray(constraint.zones_many(nominal.apply(model.points_m)))
    inside = model.points_m[zones <= 2]
    return inside if len(inside) >= 10 else model.points_m


def placed(constraint: Any, motion: Rigid) -> Any:
    """The constraint moved rigidly in the base frame by `motion`."""
    from knee_ctl.constraint.frame import Placed

    return Placed(constraint, motion.translation_m, motion.rotation.as_matrix())


def apply_to_host(interp: Any, outcome: Outcome) -> None:
    """Between cycles, before the first: the plan moved by the fit, or the cutter disarmed."""
    if outcome.passed and outcome.correction is not None:
        interp.constraint = placed(interp.constraint, outcome.correction)
    else:
        disarm(interp)


def place_hand(sim: Any, hand: Any, outcome: Outcome) -> bool:
    """The world's side of a passed registration: the simulated surgeon's milling hand follows
    the plan where the fit put it (its raster moved by the correction, as the navigation display
    shows it), its pass starting from where the cutter then is. Other hands are left as they
    are; returns whether it moved one."""
    from knee_ctl.config.resolved import MillHandConfig

    if not (outcome.passed and outcome.correction is not None and isinstance(hand, MillHandConfig)):
        return False
    c = outcome.correction
    sim.place_hand(json.dumps({"rotation": c.rotation.as_matrix().tolist(), "translation_m": list(c.translation_m)}))
    return True


def disarm(interp: Any) -> None:
    """The interpreter never sets the cutter bit again in this run."""
    interp.config = dc_replace(interp.config, cutter=False)


def true_plan(constraint: Any, cutting: Any, world: dict[str, Any]) -> Any:
    """The plan where the bone really is, for scoring the cut (the world's side)."""
    nominal = Rigid.from_pose(cutting.workpiece.position_m, cutting.workpiece.rotation_rad)
    true = Rigid.from_pose(world["true_position_m"], world["true_rotation_rad"])
    return placed(constraint, nominal.inverse().then(true))
