"""Shared helpers: distributions, the arming command, histogram plots."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from msgspec.structs import replace

from knee_ctl.config import scenario
from knee_ctl.config.resolved import Resolved
from knee_ctl.wire.messages import CMD, Command


def dist_us(samples_us: npt.ArrayLike) -> dict[str, float]:
    """p50, p99, p99.9 and max of samples given in µs."""
    x = np.asarray(samples_us, dtype=float)
    if len(x) == 0:
        return {"p50": float("nan"), "p99": float("nan"), "p999": float("nan"), "max": float("nan"), "count": 0}
    p = np.percentile(x, [50, 99, 99.9])
    return {"p50": round(float(p[0]), 3), "p99": round(float(p[1]), 3), "p999": round(float(p[2]), 3), "max": round(float(x.max()), 3), "count": len(x)}


def strip(d: dict[str, Any]) -> dict[str, Any]:
    """A Rust timing distribution without its buckets, rounded."""
    return {k: (round(v, 3) if isinstance(v, float) else v) for k, v in d.items() if k != "buckets"}


def at_rate(resolved: Resolved, rate_hz: float, ts1_s: float = 0.005) -> Resolved:
    """The resolved scenario with its inner rate changed (Ts1 kept as close as a multiple allows)."""
    ts2 = 1.0 / rate_hz
    k = max(2, round(ts1_s / ts2))
    rates = replace(resolved.rates, ts2_s=ts2, ticks_per_host=k, ts1_s=k * ts2)
    target = replace(resolved.target, ts2_s=ts2, ticks_per_host=k, velocity_filter_hz=min(resolved.target.velocity_filter_hz, 0.4 * rate_hz))
    return replace(resolved, rates=rates, target=target)


def arming_command(resolved: Resolved) -> np.ndarray:
    """A realistic command: the boundary gains, holding the start position, armed."""
    rig = resolved.rig
    q0 = np.array(rig.q0)
    s = resolved.strategy
    c = Command(
        seq=1,
        state_tick=0,
        host_time_s=0.0,
        flags=CMD["SERVO_ENABLE"] | CMD["REARM"],
        q_d=q0,
        kp=np.diag(s.kp_boundary),
        kd=np.diag(s.kd_boundary),
        effort_limit=np.array(resolved.interpreter.effort_limit),
        watchdog_s=resolved.interpreter.watchdog_s,
    )
    return c.to_vector()


def default_resolved() -> Resolved:
    return scenario.load()


#: Control points of the traced contour: as many as a scenario may give (TOML_MAX_ARRAY).
CONTOUR_POINTS = 10_000


def contour_scenario(path: Path, points: int = CONTOUR_POINTS) -> Path:
    """The default scenario with its circle replaced by a traced contour of `points` control
    points (a five-lobed curve, 17–23 mm from the start): the largest `points` constraint a
    scenario file may hold, densified to 240,000 segments. Written to `path`; returns it."""
    import math

    a = np.linspace(0.0, 2 * math.pi, points, endpoint=False)
    r = 20.0 * (1 + 0.15 * np.sin(5 * a))
    pts = ", ".join(f"[{x:.6f}, {y:.6f}]" for x, y in zip(r * np.cos(a), r * np.sin(a), strict=True))
    text = scenario.default_scenario_text()
    head, rest = text.split("[constraint]", 1)
    tail = rest[rest.index("\n[", 1) :]
    constraint = f'[constraint]\ntype = "points"\ncentre_mm = "start"\npoints_mm = [{pts}]\nzone2_width_mm = 4.0\nz_range_mm = [-25.0, 25.0]\ndelta_r_mm = 0.2\n'
    hand = "boundary_radius_mm = 15.0\n"  # eq. 6.17 turns along the boundary beyond this radius
    tail = tail.replace('model = "eq6.17"\n', 'model = "eq6.17"\n' + hand, 1)
    path.write_text(head + constraint + tail)
    return path


def plot_histograms(path: Path, title: str, series: dict[str, list[tuple[float, int]]], xlabel: str = "µs") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    for name, buckets in series.items():
        if not buckets:
            continue
        v = np.array([b[0] for b in buckets])
        c = np.array([b[1] for b in buckets], dtype=float)
        ax.step(np.maximum(v, 1e-3), c / c.sum(), where="mid", label=name, lw=1)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of ticks")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
