"""The registration's accuracy over many seeds, the fit run on simulated touches (lockstep in
the sense of deterministic, without the arm: each seed's touches are computed from the bone
where it truly is, :mod:`knee_ctl.registration.touches`).

Per seed: a true pose drawn within the bounds, the bone voxelised there by the rig's own code,
landmarks and surface points touched, the fit, a checkpoint, and the TRE over the planned cut
surface against the true pose."""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from msgspec.structs import replace

from knee_ctl.registration.fit import FitLimits, RegistrationError, checkpoint_error, register, target_error
from knee_ctl.registration.surface import Surface
from knee_ctl.registration.touches import ProbeModel, approach, capture, landmark_touches, reachable, spread
from knee_ctl.registration.transform import Points, Rigid, displaced, draw_displacement

#: The bone's surface is made for its top 40 mm: the exposed part the probe touches (25 mm)
#: and the planned cut, with room for the 5 degrees a displacement may tilt it.
KEPT_M = 40e-3


@dataclass(frozen=True)
class StudyCase:
    landmarks: int = 4
    surface_points: int = 20
    max_mm: float = 5.0
    max_deg: float = 5.0
    probe: ProbeModel = field(default_factory=ProbeModel)
    #: The planned cut surface for the TRE: the bone's section this far under its frame's
    #: origin (a resection plane; the tibia's origin is the plateau's centre at its surface).
    cut_depth_m: float = 8e-3


def voxelise(cutting: Any) -> dict[str, Any]:
    """The rig's voxels of a material-model cutting config (resolved), made by the rig."""
    from knee_ctl import _native
    from knee_ctl.config.scenario import load, native_world

    res = load(None)
    sim = _native.Lockstep(native_world(res, cutting=cutting, seed=1), 1)
    w = sim.workpiece()
    if w is None:
        raise ValueError("the rig made no workpiece")
    return w


def with_pose(cutting: Any, pose: Rigid) -> Any:
    p, r = pose.pose()
    return replace(cutting, workpiece=replace(cutting.workpiece, position_m=p, rotation_rad=r))


class Bone:
    """The bone model in its own frame (from the rig's voxels at the nominal pose), its planned
    cut surface, and where a probe may touch it."""

    def __init__(self, cutting: Any, case: StudyCase) -> None:
        self.cutting = cutting
        self.nominal = Rigid.from_pose(cutting.workpiece.position_m, cutting.workpiece.rotation_rad)
        w = voxelise(cutting)
        self.model = Surface.from_grid(w["materials"], w["origin_m"], float(w["voxel_m"]), to_bone=self.nominal.inverse(), below_top_m=KEPT_M)
        cut_z = -case.cut_depth_m
        # Touch what the cut removes, 2 mm clear of the cut plane, from above or the side.
        self.eligible = reachable(self.model) & (self.model.points_m[:, 2] > cut_z + 2e-3)
        # The cut plane's section of the bone: the surface samples about it, pulled onto it.
        near = self.model.points_m[np.abs(self.model.points_m[:, 2] - cut_z) < float(w["voxel_m"])]
        self.targets = np.column_stack([near[:, 0], near[:, 1], np.full(len(near), cut_z)])


def true_world(bone: Bone, case: StudyCase, seed: int) -> tuple[Rigid, Surface]:
    """The seed's true pose, within the case's bounds, and the bone's surface there (base
    frame), from the rig's voxels at that pose."""
    rot, tr = draw_displacement(np.random.default_rng(seed), case.max_mm, case.max_deg)
    true = displaced(bone.nominal, rot, tr)
    w = voxelise(with_pose(bone.cutting, true))
    return true, Surface.from_grid(w["materials"], w["origin_m"], float(w["voxel_m"]), below_top_m=KEPT_M)


def one_seed(bone: Bone, case: StudyCase, seed: int, world: tuple[Rigid, Surface] | None = None) -> dict[str, Any]:
    """One registration on simulated touches: its figures, or why it was refused."""
    true, truth = world or true_world(bone, case, seed)
    rng = np.random.default_rng([seed, case.landmarks, case.surface_points, int(case.probe.noise_m * 1e9)])
    sites = spread(bone.model, case.landmarks + case.surface_points + 1, rng, bone.eligible)
    lm_sites, sf_sites, cp_site = sites[: case.landmarks], sites[case.landmarks : -1], sites[-1]
    landmarks = landmark_touches(true, lm_sites, bone.model, case.probe, rng)
    # The hand goes where the plan says the site is (the nominal pose) and moves the probe in
    # along the plan's normal there until it meets the bone.
    local = np.vstack([sf_sites, cp_site])
    _, idx = bone.model.tree.query(local)
    aim = bone.nominal.apply(local)
    inward = -np.asarray(bone.nominal.rotation.apply(bone.model.normals[idx]))
    centres, met, _ = approach(truth, aim, inward, case.probe.radius_m)
    met[-1] = True  # the checkpoint is a divot, seated wherever the bone is
    touched = capture(np.where(met[:, None], centres, aim), truth, case.probe, rng)[met]
    out: dict[str, Any] = {"seed": seed, "true": true.to_json()}
    try:
        fit = register(bone.model, _model_landmarks(bone, lm_sites, case), landmarks, touched[:-1], case.probe.radius_m, FitLimits())
    except RegistrationError as e:
        return {**out, "refused": str(e)}
    tre_max, tre_rms = target_error(fit.transform, true, bone.targets)
    return {
        **out,
        "fit_rms_mm": fit.fit_rms_m * 1e3,
        "landmark_rms_mm": fit.landmark_rms_m * 1e3,
        "checkpoint_mm": checkpoint_error(fit.transform, _divot(bone, cp_site, case), true.apply(_divot(bone, cp_site, case)[None, :])[0]) * 1e3,
        "tre_max_mm": tre_max * 1e3,
        "tre_rms_mm": tre_rms * 1e3,
        "used": len(fit.used),
        "iterations": fit.iterations,
        "estimated": fit.transform.to_json(),
    }


def run_study(cutting: Any, seeds: int, landmarks: int, points: list[int], noise_mm: list[float], progress: bool = False) -> dict[str, Any]:
    """Every (points, noise) case over the same seeds (each seed's true world made once)."""

    base = StudyCase(landmarks=landmarks)
    bone = Bone(cutting, base)
    cases = [(n, z) for z in noise_mm for n in points]
    rows: dict[tuple[int, float], list[dict[str, Any]]] = {c: [] for c in cases}
    for seed in range(seeds):
        world = true_world(bone, base, seed)
        for n, z in cases:
            case = replace_case(base, surface_points=n, probe=ProbeModel(noise_m=z * 1e-3))
            rows[(n, z)].append(one_seed(bone, case, seed, world))
        if progress:
            logging.getLogger(__name__).info("seed %d/%d", seed + 1, seeds)
    return {
        "method": "the fit on simulated touches (knee_ctl.registration.touches), the bone voxelised by the rig at each seed's true pose",
        "landmarks": landmarks,
        "max_mm": base.max_mm,
        "max_deg": base.max_deg,
        "probe_radius_mm": base.probe.radius_m * 1e3,
        "cut_depth_mm": base.cut_depth_m * 1e3,
        "cases": [{"surface_points": n, "noise_mm": z, "summary": summarise(rows[(n, z)]), "seeds": rows[(n, z)]} for n, z in cases],
    }


def replace_case(case: StudyCase, **changes: Any) -> StudyCase:
    from dataclasses import replace as dc_replace

    return dc_replace(case, **changes)


def write_plot(study: dict[str, Any], path: Any) -> None:
    """TRE (max over the planned cut, per seed: median and p95) against the surface points,
    one line per noise."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 4.0), dpi=110)
    for z in sorted({c["noise_mm"] for c in study["cases"]}):
        cs = sorted((c for c in study["cases"] if c["noise_mm"] == z), key=lambda c: c["surface_points"])
        n = [c["surface_points"] for c in cs]
        ax.plot(n, [c["summary"]["tre_max_p95_mm"] for c in cs], "o-", label=f"p95, noise {z:g} mm")
        ax.plot(n, [c["summary"]["tre_max_median_mm"] for c in cs], "s--", alpha=0.7, label=f"median, noise {z:g} mm")
    ax.axhline(0.5, color="k", lw=0.8, ls=":", label="goal: p95 0.5 mm")
    ax.set_xlabel("surface points")
    ax.set_ylabel("TRE over the planned cut, max per seed (mm)")
    ax.set_title(f"{study['landmarks']} landmarks, bone displaced up to {study['max_mm']:g} mm and {study['max_deg']:g}°")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _model_landmarks(bone: Bone, sites: Points, case: StudyCase) -> Points:
    """The plan's landmarks as the probe's centre touches them: on the offset model."""
    _, idx = bone.model.tree.query(sites)
    return np.asarray(sites + case.probe.radius_m * bone.model.normals[idx])


def _divot(bone: Bone, site: Points, case: StudyCase) -> Points:
    """The checkpoint, a divot at `site`: where the ball's centre seats in it, bone frame."""
    _, idx = bone.model.tree.query(site.reshape(1, 3))
    return np.asarray(site.reshape(3) + case.probe.radius_m * bone.model.normals[int(np.asarray(idx).reshape(-1)[0])])


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in rows if "refused" not in r]
    tre = np.array([r["tre_max_mm"] for r in ok]) if ok else np.array([np.nan])
    return {
        "seeds": len(rows),
        "refused": len(rows) - len(ok),
        "tre_max_p95_mm": float(np.percentile(tre, 95)),
        "tre_max_median_mm": float(np.median(tre)),
        "tre_rms_median_mm": float(np.median([r["tre_rms_mm"] for r in ok])) if ok else float("nan"),
        "fit_rms_median_mm": float(np.median([r["fit_rms_mm"] for r in ok])) if ok else float("nan"),
        "checkpoint_max_mm": float(max(r["checkpoint_mm"] for r in ok)) if ok else float("nan"),
    }


def dumps(obj: Any) -> str:
    return json.dumps(obj, indent=2)
