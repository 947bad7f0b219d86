"""The scenario's [cutting] resolved: the cutter, the workpiece (a block, a procedural bone or a
mesh, voxelised before the first tick) within the grid's budget and the arm's reach, its
displacement from the plan and the registration."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np

from knee_ctl import _native
from knee_ctl.arm.kinematics import Arm
from knee_ctl.config import input_bounds as inputs
from knee_ctl.config import resolved as r
from knee_ctl.config import schema as s
from knee_ctl.config.errors import ScenarioError
from knee_ctl.config.resolved import encode_json
from knee_ctl.config.units import vec3
from knee_ctl.constraint import GeometryError

if TYPE_CHECKING:
    from knee_ctl.config.workpiece_cache import MeshWorkpiece


def _workpiece(w: s.BlockWorkpiece | s.FemurWorkpiece | s.TibiaWorkpiece) -> r.AnyWorkpiece:
    pose = {"position_m": vec3([x * 1e-3 for x in w.position_mm]), "rotation_rad": vec3([math.radians(a) for a in w.rotation_deg])}
    if isinstance(w, s.BlockWorkpiece):
        return r.BlockConfig(size_m=vec3([x * 1e-3 for x in w.size_mm]), material=w.material, position_m=pose["position_m"], rotation_rad=pose["rotation_rad"])
    most = s._CUT["cortical_max_m"] * w.scale  # the cortex scales with the bone
    if w.cortical_thickness_mm * 1e-3 > most:
        raise ScenarioError(f"cutting.workpiece.cortical_thickness_mm = {w.cortical_thickness_mm:g}: must be at most {most * 1e3:g} mm at scale {w.scale:g} (10 mm times the scale); make it thinner")
    kind = r.FemurConfig if isinstance(w, s.FemurWorkpiece) else r.TibiaConfig
    return kind(
        scale=w.scale,
        cortical_thickness_m=w.cortical_thickness_mm * 1e-3,
        shaft_length_m=w.shaft_length_mm * 1e-3,
        position_m=pose["position_m"],
        rotation_rad=pose["rotation_rad"],
    )


def _cutter(c: s.Cutter) -> r.AnyCutter:
    if isinstance(c, s.EndMill):
        return r.EndMillConfig(diameter_m=c.diameter_mm * 1e-3, flute_length_m=c.flute_length_mm * 1e-3, flutes=c.flutes)
    return r.BallConfig(diameter_m=c.diameter_mm * 1e-3, flutes=c.flutes)


def resolve_registration(g: s.Registration | None, cutting: r.AnyCutting) -> r.RegistrationConfig | None:
    """[registration] in SI; it registers a bone, so it needs the material model's femur or tibia."""
    if g is None:
        return None
    if not isinstance(cutting, r.MaterialCuttingConfig) or isinstance(cutting.workpiece, r.BlockConfig | r.GridConfig):
        raise ScenarioError('registration: needs a bone to touch; set [cutting] model = "material" with a [cutting.workpiece] kind = "femur" or "tibia", or remove [registration]')
    if g.touches == "arm":
        cutter = cutting.cutter
        if not isinstance(cutter, r.BallConfig) or abs(cutter.radius_m - g.probe_radius_mm * 1e-3) > 1e-9:
            raise ScenarioError(
                f'registration.touches = "arm": the cutter\'s tip is the probe, so it must be a ball of radius registration.probe_radius_mm = {g.probe_radius_mm:g} mm; '
                f'set [cutting.cutter] kind = "ball", diameter_mm = {2 * g.probe_radius_mm:g}, or touches = "computed"'
            )
        if g.bump_translation_mm is not None or g.bump_rotation_deg is not None:
            raise ScenarioError('registration.bump_translation_mm / bump_rotation_deg: the arm touches the rig\'s bone, which does not move during a run; use touches = "computed" for a bump')
    return r.RegistrationConfig(
        touches=g.touches,
        landmarks=g.landmarks,
        surface_points=g.surface_points,
        probe_radius_m=g.probe_radius_mm * 1e-3,
        landmark_sigma_m=g.landmark_sigma_mm * 1e-3,
        noise_m=g.noise_mm * 1e-3,
        fit_rms_max_m=g.fit_rms_max_mm * 1e-3,
        checkpoint_max_m=g.checkpoint_max_mm * 1e-3,
        bump_translation_m=None if g.bump_translation_mm is None else vec3(np.asarray(g.bump_translation_mm) * 1e-3),
        bump_rotation_rad=None if g.bump_rotation_deg is None else vec3(np.radians(g.bump_rotation_deg)),
    )


def _displacement(d: s.Displacement | None) -> r.AnyDisplacement | None:
    """[cutting.displacement] in SI: radians and metres."""
    if d is None:
        return None
    if isinstance(d, s.GivenDisplacement):
        rot, tr = np.radians(d.rotation_deg), np.asarray(d.translation_mm) * 1e-3
        for name, v, most in (("rotation_deg", float(np.degrees(np.linalg.norm(rot))), 20.0), ("translation_mm", float(np.linalg.norm(tr) * 1e3), 20.0)):
            if v > most:
                raise ScenarioError(f"cutting.displacement.{name}: its size is {v:.2f}, over {most:g}; a displacement is a clamp's, not another bone's: make it smaller")
        return r.GivenDisplacementConfig(rotation_rad=vec3(rot), translation_m=vec3(tr))
    return r.DrawnDisplacementConfig(max_rotation_rad=float(np.radians(d.max_rotation_deg)), max_translation_m=d.max_translation_mm * 1e-3)


def _mesh_workpiece(w: s.MeshWorkpiece, base: Path, voxel_m: float) -> MeshWorkpiece:
    """[cutting.workpiece] kind = "mesh": the checked mesh placed in the base frame and its
    grid's layout, nothing voxelised yet (the budget and the reach are checked first)."""
    from knee_ctl.config.mesh_workpiece import CANCELLOUS, CORTICAL, FOAM, layout, place
    from knee_ctl.config.workpiece_cache import MeshWorkpiece

    path = Path(w.file) if Path(w.file).is_absolute() else base / w.file
    try:
        mesh = place(path, 1e-3 if w.units == "mm" else 1.0, tuple(x * 1e-3 for x in w.position_mm), tuple(math.radians(a) for a in w.rotation_deg))  # type: ignore[arg-type]
    except GeometryError as e:
        raise ScenarioError(str(e)) from None
    origin, dims = layout(mesh.bounds[0], mesh.bounds[1], voxel_m)
    code = {"foam": FOAM, "cortical": CORTICAL, "cancellous": CANCELLOUS, "bone": CANCELLOUS}[w.material]
    return MeshWorkpiece(mesh, voxel_m, w.shell_thickness_mm * 1e-3 if w.material == "bone" else None, code, origin, dims)


def _mesh_grid(w: s.MeshWorkpiece, placed: MeshWorkpiece) -> Path:
    """The placed mesh's voxels, made or from the cache, in the file the rig reads; refused
    when they hold nothing, or the shell leaves no cancellous interior."""
    from knee_ctl.config.mesh_workpiece import CANCELLOUS, deepest
    from knee_ctl.config.workpiece_cache import materialise

    try:
        grid, path, _ = materialise(placed)
    except GeometryError as e:
        raise ScenarioError(str(e)) from None
    solid = grid.materials != 0
    if not solid.any():
        raise ScenarioError(f"cutting.voxel_mm = {placed.voxel_m * 1e3:g}: the mesh {w.file!r} holds no voxel's centre (it is thinner than a voxel); use finer voxels or a larger mesh")
    if placed.cortical_m is not None and not (grid.materials == CANCELLOUS).any():
        most = deepest(solid, placed.voxel_m, placed.cortical_m)
        raise ScenarioError(
            f"cutting.workpiece.shell_thickness_mm = {w.shell_thickness_mm:g}: the mesh is at most {most * 1e3:.2f} mm deep below its surface "
            f'(at {placed.voxel_m * 1e3:g} mm voxels), so the shell fills it; make the shell thinner than that, or set material = "cortical"'
        )
    return path


def resolve_cutting(c: s.Cutting, arm: Arm, start: tuple[float, float, float], base: Path = Path(".")) -> tuple[r.AnyCutting, list[str]]:
    """[cutting] in SI, with the material model's checks between fields: the grid's memory
    (before anything is made), the workpiece within the arm's reach and clear of the cutter's
    start; a mesh's voxels are made after them. Returns it and its warnings."""
    if isinstance(c, s.Eq618Cutting):
        return r.Eq618CuttingConfig(b_n_s_per_m=c.b_n_s_per_m), []
    m = c.materials
    w = c.workpiece
    workpiece: r.AnyWorkpiece
    if isinstance(w, s.MeshWorkpiece):
        from knee_ctl.constraint.mesh import cache_dir

        placed = _mesh_workpiece(w, base, c.voxel_mm * 1e-3)
        # The file it will be (the cache's); the checks below need only its layout.
        workpiece = r.GridConfig(file=str(cache_dir() / f"workpiece-{placed.key}.raw"), origin_m=vec3(placed.origin_m), voxel_m=placed.voxel_m, dims=placed.dims)
    else:
        placed, workpiece = None, _workpiece(w)
    position_mm = [round(x, 3) for x in w.position_mm]
    cfg = r.MaterialCuttingConfig(
        workpiece=workpiece,
        cutter=_cutter(c.cutter),
        voxel_m=c.voxel_mm * 1e-3,
        spindle_rpm=c.cutter.rpm,
        specific_energy_j_per_m3=r.SpecificEnergies(foam=m.foam_j_per_mm3 * 1e9, cortical=m.cortical_j_per_mm3 * 1e9, cancellous=m.cancellous_j_per_mm3 * 1e9),
        thrust_share=c.thrust_share,
        ripple_share=c.ripple_share,
        lookahead_m=c.lookahead_mm * 1e-3,
        contact_stiffness_n_per_m=c.contact_stiffness_n_per_m,
        contact_damping_n_s_per_m=c.contact_damping_n_s_per_m,
        displacement=_displacement(c.displacement),
    )
    text = encode_json(cfg)
    try:
        grid: dict[str, Any] = _native.workpiece_grid(text)
    except _native.ConfigError as e:
        raise ScenarioError(inputs.one_line(str(e))) from None
    if grid["bytes"] > grid["budget_bytes"]:
        fits = grid["finest_voxel_m"]
        fix = f"use cutting.voxel_mm ≥ {fits * 1e3:.3f}, or a smaller workpiece" if fits is not None and fits <= s._CUT["voxel_m"][1] else "use a smaller workpiece"
        nx, ny, nz = grid["dims"]
        raise ScenarioError(
            f"cutting.voxel_mm = {c.voxel_mm:g}: the workpiece's grid of {nx} × {ny} × {nz} voxels needs {grid['bytes'] / 1e6:.1f} MB, over the {grid['budget_bytes'] >> 20} MiB budget; {fix}"
        )
    lo, hi = np.array(grid["lo_m"]), np.array(grid["hi_m"])
    # The box's footprint against the arm's annulus of reach: nothing of it within reach is refused.
    near = math.hypot(max(lo[0], 0.0, -hi[0]) if not lo[0] <= 0.0 <= hi[0] else 0.0, max(lo[1], 0.0, -hi[1]) if not lo[1] <= 0.0 <= hi[1] else 0.0)
    far = max(math.hypot(x, y) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]))
    inner, outer = abs(arm.l1_m - arm.l2_m), arm.l1_m + arm.l2_m
    if near > outer or far < inner:
        raise ScenarioError(
            f"cutting.workpiece.position_mm = {position_mm}: the workpiece "
            f"(x {lo[0] * 1e3:.1f}–{hi[0] * 1e3:.1f}, y {lo[1] * 1e3:.1f}–{hi[1] * 1e3:.1f} mm) lies outside the arm's reach "
            f"({inner * 1e3:.0f}–{outer * 1e3:.0f} mm from the base); move it within reach"
        )
    warnings = []
    # The cutter's solid at the start against the workpiece's box: with the spindle stopped the
    # uncut material is a stiff contact, and a cutter started inside it is thrown out.
    rad = cfg.cutter.radius_m
    below, above = (rad, rad) if isinstance(cfg.cutter, r.BallConfig) else (0.0, cfg.cutter.flute_length_m)
    p = np.array(start)
    c_lo, c_hi = p - np.array([rad, rad, below]), p + np.array([rad, rad, above])
    if np.all(c_lo < hi) and np.all(c_hi > lo):
        what = f"the cutter at its start ({p[0] * 1e3:.1f}, {p[1] * 1e3:.1f}, {p[2] * 1e3:.1f}) mm"
        if isinstance(cfg.workpiece, r.BlockConfig) and not any(cfg.workpiece.rotation_rad):
            raise ScenarioError(
                f"cutting.workpiece.position_mm = {position_mm}: {what} lies in the block "
                "(the stopped spindle's material is a stiff contact that would throw it out); place the block clear of the start"
            )
        warnings.append(f"cutting.workpiece: {what} may touch the workpiece (its box); if it does, the stopped spindle's contact throws it out — place the workpiece clear of the start")
    try:
        _native.check_cutting(text)  # the rig's own checks, as it will make them
    except _native.ConfigError as e:
        raise ScenarioError(inputs.one_line(str(e))) from None
    if isinstance(w, s.MeshWorkpiece) and placed is not None:
        cfg = msgspec.structs.replace(cfg, workpiece=msgspec.structs.replace(workpiece, file=str(_mesh_grid(w, placed))))
    return cfg, warnings
