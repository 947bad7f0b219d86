"""``cut.png``: the cut against the plan (thesis 7.5, the cut "compared to the computer
design"), for a run with a workpiece: the cut surface seen from above (along the cutter's axis)
and from the side, coloured by its distance past the plan, and the histogram of that distance.

Each view's pixel is a voxel column (or row) and takes the largest deviation of the cut
surface's faces in it, so that a view shows the worst of what lies behind it; the material the
run left is grey behind the cut. The colours are the exported mesh's (matplotlib's ``coolwarm``
over ± the largest deviation, between 0.2 mm and 7.5's 1 mm). The distances are the summary's: the faces and their distance past
the plan from :func:`knee_ctl.run_folder.cut.measure_cut`, against the plan the summary used.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import Normalize
from matplotlib.container import BarContainer
from matplotlib.figure import Figure

from knee_ctl.constraint import Constraint
from knee_ctl.run_folder.cut import Compensation, Grid, measure_cut
from knee_ctl.run_folder.cut_mesh import colour_range_mm

FILE_NAME = "cut.png"
MATERIAL_GREY = "#8c8c8c"
#: 7.5's error on foam and bone, mm: drawn on the histogram.
THESIS_ERROR_MM = 1.0


@dataclass(frozen=True)
class CutFaces:
    """The cut surface: face centres (n, 3) m, their half-integer voxel indices, and their
    signed distance past the plan, m; with the figures the summary's ``cut`` is made of."""

    points_m: np.ndarray
    index: np.ndarray
    past_m: np.ndarray
    figures: dict[str, object]

    def overcut_mm(self) -> tuple[float, float, float]:
        """The over-cut's max, rms and p95 over the faces (d⁺ = max(d, 0)), mm: the summary's."""
        if len(self.past_m) == 0:
            return 0.0, 0.0, 0.0
        d = np.maximum(self.past_m, 0.0) * 1e3
        return float(d.max()), float(np.sqrt(np.mean(d**2))), float(np.percentile(d, 95))


def cut_faces(initial: Grid, final: Grid, constraint: Constraint, compensation: Compensation, lattice_m: float) -> CutFaces:
    """The cut surface of a run, measured against the plan (``plan_measure``'s constraint,
    compensation and lattice spacing)."""
    out: dict[str, np.ndarray] = {}
    figures = measure_cut(initial, final, constraint, compensation, lattice_m, faces_out=out)
    pts = out.get("points_m", np.zeros((0, 3)))
    idx = (pts - initial.origin_m) / initial.voxel_m - 0.5
    return CutFaces(pts, idx, out.get("past_m", np.zeros(0)), figures)


def _projection(final: Grid, faces: CutFaces, axes: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Along the third axis: (the largest deviation per pixel, mm, NaN without a cut face;
    whether material is left in the pixel's line)."""
    drop = 3 - sum(axes)
    shape = tuple(final.materials.shape[a] for a in axes)
    best = np.full(shape, -np.inf)
    if len(faces.past_m):
        pix = np.floor(faces.index[:, list(axes)] + 0.5).astype(int)  # a face between voxels i and i + 1 falls in i + 1
        pix = np.clip(pix, 0, np.array(shape) - 1)
        np.maximum.at(best, (pix[:, 0], pix[:, 1]), faces.past_m * 1e3)
    best[~np.isfinite(best)] = np.nan
    return best, (final.materials != 0).any(axis=drop)


def _view(ax: Axes, final: Grid, faces: CutFaces, axes: tuple[int, int], title: str, range_mm: float) -> None:
    best, left = _projection(final, faces, axes)
    h_mm = final.voxel_m * 1e3
    o = final.origin_m * 1e3
    extent = (o[axes[0]], o[axes[0]] + best.shape[0] * h_mm, o[axes[1]], o[axes[1]] + best.shape[1] * h_mm)
    ax.imshow(np.where(left, 1.0, np.nan).T, origin="lower", extent=extent, cmap="gray", vmin=0.0, vmax=1.6, interpolation="nearest")
    ax.imshow(best.T, origin="lower", extent=extent, cmap="coolwarm", norm=Normalize(-range_mm, range_mm), interpolation="nearest")
    cut = np.argwhere(np.isfinite(best))
    if len(cut):  # zoom to the cut, with a margin of material around it
        lo, hi = cut.min(axis=0), cut.max(axis=0) + 1
        pad = max(10, int(0.15 * (hi - lo).max()))
        ax.set_xlim(o[axes[0]] + (lo[0] - pad) * h_mm, o[axes[0]] + (hi[0] + pad) * h_mm)
        ax.set_ylim(o[axes[1]] + (lo[1] - pad) * h_mm, o[axes[1]] + (hi[1] + pad) * h_mm)
    names = "xyz"
    ax.set_xlabel(f"{names[axes[0]]} (mm, base frame)")
    ax.set_ylabel(f"{names[axes[1]]} (mm)")
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal")


def _histogram(ax: Axes, faces: CutFaces, h_mm: float, range_mm: float) -> None:
    d = faces.past_m * 1e3
    mx, rms, p95 = faces.overcut_mm()
    ax.set_title(f"distance past the plan over the cut surface's {len(d):,} faces", fontsize=9)
    if len(d) == 0:
        ax.text(0.5, 0.5, "nothing was cut", ha="center", va="center", transform=ax.transAxes, color="#555555")
        return
    lo = max(float(d.min()), -2.0)
    bins = np.linspace(lo, max(float(d.max()), THESIS_ERROR_MM * 1.05), 80).tolist()
    _, edges, patches = ax.hist(np.clip(d, lo, None), bins=bins, log=True)
    cmap, norm = colormaps["coolwarm"], Normalize(-range_mm, range_mm)
    bars = patches.patches if isinstance(patches, BarContainer) else []
    for left_edge, right_edge, patch in zip(edges[:-1], edges[1:], bars, strict=False):
        patch.set_facecolor(cmap(norm(0.5 * (left_edge + right_edge))))
        patch.set_edgecolor("#555555")
        patch.set_linewidth(0.3)
    ax.axvline(0.0, color="black", lw=1.0, label="the plan")
    ax.axvline(h_mm / 2, color="black", lw=0.8, ls=":", label=f"half a voxel ({h_mm / 2:g} mm)")
    ax.axvline(p95, color="#b2411c", lw=1.0, ls="--", label=f"over-cut p95 {p95:.3f} mm")
    ax.axvline(mx, color="#b2411c", lw=1.2, label=f"over-cut max {mx:.3f} mm")
    ax.axvline(THESIS_ERROR_MM, color="#444444", lw=1.0, ls="-.", label="7.5's 1 mm")
    ax.plot([], [], " ", label=f"over-cut rms {rms:.3f} mm")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_xlabel("distance past the plan (mm; < 0 inside it)")
    ax.set_ylabel("faces")
    ax.grid(alpha=0.3)


def plot_cut(initial: Grid, final: Grid, faces: CutFaces, path: Path, title: str) -> Path:
    """Writes the picture of the cut to `path`."""
    fig = Figure(figsize=(12.0, 7.5), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 2, height_ratios=(1.0, 0.9))
    top, side, hist = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, :])
    range_mm = colour_range_mm(faces.past_m * 1e3)
    _view(top, final, faces, (0, 1), "from above (the cutter's axis): the largest deviation in each column", range_mm)
    _view(side, final, faces, (0, 2), "from the side (along y): the largest in each row", range_mm)
    _histogram(hist, faces, final.voxel_m * 1e3, range_mm)
    bar = fig.colorbar(top.images[-1], ax=[top, side], shrink=0.9)
    bar.set_label(f"distance past the plan (mm; ±{range_mm:g})")
    fig.suptitle(title, fontsize=10)
    # The figures drawn, in the PNG's text (the report's caption reads them back).
    mx, rms, p95 = faces.overcut_mm()
    drawn = {"faces": str(len(faces.past_m)), "overcut_max_mm": f"{mx:.4f}", "overcut_rms_mm": f"{rms:.4f}", "overcut_p95_mm": f"{p95:.4f}"}
    fig.savefig(path, metadata={"Description": json.dumps(drawn)})
    return path


def drawn_figures(path: Path) -> dict[str, str] | None:
    """The figures a cut.png was drawn with (its PNG text), or None."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            text = im.info.get("Description")
        out = json.loads(text) if isinstance(text, str) else None
    except (OSError, ValueError):
        return None
    return out if isinstance(out, dict) else None
