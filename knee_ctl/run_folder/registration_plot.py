"""``registration.png``: where the registration's error falls on the plan, for a run that
registered its bone. The target registration error at a point of the plan is how far the fitted
pose puts it from where the true pose does, |T̂ N⁻¹ x − T N⁻¹ x| (N the plan's nominal pose of
the bone, T̂ the fit's, T the true one: the summary's ``registration.estimated`` and
``registration.true``); it is drawn over the plan's region at its floor (the deepest plane of
the constraint, where the cut leaves the surface) and along the depth at the plan's centre.

Only the simulator knows T: the picture is the run's scoring, not something the host saw.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from knee_ctl.config.resolved import WorkpieceConfig
from knee_ctl.registration.transform import Rigid
from knee_ctl.run_folder.read import RunFolder

FILE_NAME = "registration.png"
#: Grid points per side of the map.
CELLS = 121


def _matrix(rigid: dict[str, Any]) -> np.ndarray:
    m = np.asarray(rigid["matrix"], dtype=float)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise ValueError("registration: a transform's matrix is not a finite 4 × 4")
    return m


def error_field(estimated: np.ndarray, true: np.ndarray, nominal: Rigid, points_m: np.ndarray) -> np.ndarray:
    """The target registration error at each of `points_m` (n × 3, the plan's points in the base
    frame), m: |T̂ N⁻¹ x − T N⁻¹ x| for the 4 × 4 matrices T̂ (`estimated`) and T (`true`)."""
    bone = nominal.inverse().apply(points_m)
    d = (estimated[:3, :3] - true[:3, :3]) @ bone.T + (estimated[:3, 3] - true[:3, 3])[:, None]
    return np.asarray(np.linalg.norm(d, axis=0))


def plot_registration(run: RunFolder, path: Path) -> Path | None:
    """Writes `path` for a run whose registration passed (its summary holds both poses); None
    for a run that did not register, or whose registration was refused (nothing was fitted)."""
    reg = run.summary.get("registration")
    if not isinstance(reg, dict) or not reg.get("passed") or not isinstance(reg.get("estimated"), dict) or not isinstance(reg.get("true"), dict) or run.scenario is None:
        return None
    from knee_ctl.config.scenario import build_constraint

    w = getattr(run.scenario.cutting, "workpiece", None)
    if not isinstance(w, WorkpieceConfig):
        return None  # a mesh's grid has no pose of its own: registration refuses it
    estimated, true = _matrix(reg["estimated"]), _matrix(reg["true"])
    nominal = Rigid.from_pose(w.position_m, w.rotation_rad)
    constraint = build_constraint(run.scenario)
    region = constraint.monitor_region()
    (cx, cy), r = region["centre_m"], region["radius_m"]
    z_floor, z_top = region["z_min_m"], region["z_max_m"]
    xs, ys = np.linspace(cx - r, cx + r, CELLS), np.linspace(cy - r, cy + r, CELLS)
    gx, gy = np.meshgrid(xs, ys)
    plane = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z_floor)])
    tre_mm = error_field(estimated, true, nominal, plane).reshape(gx.shape) * 1e3
    depth = np.linspace(z_floor, z_top, 50)
    along_mm = error_field(estimated, true, nominal, np.column_stack([np.full(50, cx), np.full(50, cy), depth])) * 1e3

    fig = Figure(figsize=(10.5, 4.2), dpi=110)
    FigureCanvasAgg(fig)
    ax, side = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.25, 1.0]})
    mesh = ax.pcolormesh((gx - cx) * 1e3, (gy - cy) * 1e3, tre_mm, cmap="viridis", shading="auto")
    levels = np.unique(np.round(np.linspace(tre_mm.min(), tre_mm.max(), 6)[1:-1], 3))
    if len(levels):
        ax.clabel(ax.contour((gx - cx) * 1e3, (gy - cy) * 1e3, tre_mm, levels=levels, colors="white", linewidths=0.6), fmt="%.2f", fontsize=7)
    for _, pts in constraint.outline(z_floor):
        p = np.asarray(pts)
        ax.plot((p[:, 0] - cx) * 1e3, (p[:, 1] - cy) * 1e3, color="#e8e8e8", linewidth=1.2)
    fig.colorbar(mesh, ax=ax, label="target registration error, mm")
    ax.set_aspect("equal")
    ax.set_xlabel("x from the plan's centre, mm")
    ax.set_ylabel("y from the plan's centre, mm")
    ax.set_title(f"over the plan at its floor (z = {z_floor * 1e3:.1f} mm)", fontsize=9)
    side.plot(along_mm, (depth - z_floor) * 1e3, color="#1f5fa8")
    side.set_xlabel("target registration error, mm")
    side.set_ylabel("height above the plan's floor, mm")
    side.set_title("along the depth at the plan's centre", fontsize=9)
    side.grid(alpha=0.3)
    fig.suptitle(
        f"registration: {reg.get('landmarks')} landmarks, {reg.get('used', reg.get('points'))} surface points, fit RMS {reg.get('fit_rms_mm')} mm, "
        f"checkpoint {reg.get('checkpoint_mm')} mm; TRE over the plan's surface max {reg.get('tre_max_mm')} mm, rms {reg.get('tre_rms_mm')} mm",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path)
    return path
