"""The reproductions' figures: the path about the circle and the penetration against time."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from knee_ctl.thesis.two_link import Run


def plotter(out: Path):
    """A function (id, runs, title) → the PNG's file name, writing into `out`."""
    out.mkdir(parents=True, exist_ok=True)

    def plot(cid: str, runs: dict[str, Run], title: str) -> str:
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
        r0 = next(iter(runs.values()))
        a = np.linspace(0, 2 * np.pi, 400)
        if r0.outline_mm:
            for line in r0.outline_mm:
                ax1.plot(line[:, 0], line[:, 1], "k-", lw=0.8)
        else:
            for rad, style in ((r0.radius_mm, "k-"), (r0.radius_mm - r0.case.zone2_mm, "k:")):
                ax1.plot(rad * np.cos(a), rad * np.sin(a), style, lw=0.8)
        for label, r in runs.items():
            ax1.plot(r.xy_mm[:, 0], r.xy_mm[:, 1], lw=0.9, label=label)
            ax2.plot(r.t, r.penetration_mm, lw=0.8, label=label)
        ax1.set_aspect("equal")
        ax1.set_xlabel("x − centre, mm")
        ax1.set_ylabel("y − centre, mm")
        ax1.set_title("path (boundary solid, zone I/II dotted)" if not r0.outline_mm else "path (zone II/III boundary at the start height)", fontsize=9)
        ax2.axhline(0.0, color="k", lw=0.6)
        ax2.set_ylim(-1.0, max(1.0, min(5.0, max(r.max_mm() for r in runs.values()) * 1.2)))
        ax2.set_xlabel("time, s")
        ax2.set_ylabel("penetration into zone III, mm")
        ax2.legend(fontsize=7)
        fig.suptitle(f"{cid}: {title}", fontsize=9)
        fig.tight_layout()
        name = f"{cid}.png"
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        return name

    plot.out = out  # type: ignore[attr-defined]  # for checks that draw figures of their own
    return plot
