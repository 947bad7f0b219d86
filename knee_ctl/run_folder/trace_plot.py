"""Plots of a run, like the thesis's (Figs. 6.4, 7.12)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

# A Figure drawn by the Agg canvas without pyplot, whose import (its backends and state
# machine) the end of every run would otherwise wait for.
from matplotlib.figure import Figure

from knee_ctl.arm.kinematics import Arm
from knee_ctl.constraint import Constraint
from knee_ctl.wire.messages import COL


def plot_xy(path: Path, tel: np.ndarray, constraint: Constraint, arm: Arm, summary: dict[str, Any], penetration_m: np.ndarray | None = None) -> None:
    """Left: the cutter's XY trace over the zones, coloured by its distance past the boundary
    (Figs. 6.4, 7.14), in the slice at the cutter's median height. Right: that distance
    against time. `penetration_m`: every tick's distance, as the summary measured it (against
    the constraint in force then); else measured here against `constraint`."""
    from matplotlib.colors import ListedColormap

    reg = constraint.monitor_region()
    cx, cy = reg["centre_m"]
    fig = Figure(figsize=(11.0, 5.0), dpi=110)
    ax, ax2 = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.1, 1.0]})
    xyz = arm.forward_many(tel[:, COL["q0"] : COL["q0"] + 3]) if len(tel) else np.zeros((0, 3))
    z = float(np.median(xyz[:, 2])) if len(xyz) else 0.5 * (reg["z_min_m"] + reg["z_max_m"])
    span = reg["radius_m"] * 1.15
    g = np.linspace(-span, span, 241)
    gx, gy = np.meshgrid(g, g, indexing="xy")
    zones = constraint.zones_many(np.column_stack((gx.ravel() + cx, gy.ravel() + cy, np.full(gx.size, z)))).reshape(gx.shape)
    colours = ListedColormap(["#dff0df", "#f2e6c9", "#f6d5d0"])  # zones I, II, III
    ax.imshow(zones, origin="lower", extent=(-span * 1e3, span * 1e3, -span * 1e3, span * 1e3), cmap=colours, vmin=1, vmax=3, interpolation="nearest")
    styles = {"zone II/III": ("#8a5a00", 1.0), "zone I/II": ("#5f8f5f", 0.6)}
    shown = set()
    for label, line in constraint.outline(z):
        colour, lw = styles.get(label, ("k", 0.6))
        ax.plot((line[:, 0] - cx) * 1e3, (line[:, 1] - cy) * 1e3, color=colour, lw=lw, label=None if label in shown else f"{label} boundary")
        shown.add(label)
    if len(tel):
        pen_mm = (constraint.penetration_many(xyz) if penetration_m is None else penetration_m) * 1e3
        vmax = max(0.1, float(np.max(pen_mm)))
        sc = ax.scatter((xyz[:, 0] - cx) * 1e3, (xyz[:, 1] - cy) * 1e3, c=np.clip(pen_mm, 0, None), s=2, cmap="inferno_r", vmin=0.0, vmax=vmax)
        fig.colorbar(sc, ax=ax, label="distance past the boundary (mm)", shrink=0.8)
        t = tel[:, COL["time_s"]]
        ax2.plot(t, pen_mm, lw=0.6, color="#5a2d82")
        ax2.axhline(0.0, color="#8a5a00", lw=0.8)
        # The neighbourhood of the boundary, or of where the cutter mostly was (a groove's
        # cutter can ride zone II the whole run).
        low = max(min(-1.0, float(np.median(pen_mm)) - 0.5), -constraint.zone2_width_m * 1e3 - 0.5)
        ax2.set_ylim(low, max(0.5, vmax * 1.3))
    ax.set_xlim(-span * 1e3, span * 1e3)
    ax.set_ylim(-span * 1e3, span * 1e3)
    ax.set_aspect("equal")
    ax.set_title(f"slice at z = {z * 1e3:.1f} mm; zones I, II, III: green, sand, red", fontsize=8)
    ax.set_xlabel("x − x₀ (mm)")
    ax.set_ylabel("y − y₀ (mm)")
    if shown:  # a slice at or past a floor has no outline to name
        ax.legend(loc="upper right", fontsize=7)
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("distance past the zone II/III boundary (mm)")
    ax2.grid(alpha=0.3)
    fig.suptitle(
        f"{summary['mode']} · {summary['strategy']} · {summary['duration_s']:.1f} s · max penetration {summary['max_penetration_mm']:.3f} mm",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, format="png")  # the path may be a temporary without the suffix
