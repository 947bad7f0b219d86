"""``knee-ctl stability``: where the sampled inner loop is stable over (Ts2, K_p, K_d), for a
joint of given inertia, from the eigenvalues of the discrete closed loop with its computation
delay (computed in Rust with faer, ``knee_stability``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from knee_ctl import _native


def stability_map(inertia: float, viscous: float, ts2_s, kp, kd, delay_samples: float = 1.0, velocity_filter_hz: float | None = None) -> np.ndarray:
    """Spectral radius over the grid, shape (len(ts2_s), len(kp), len(kd)); < 1 is stable."""
    return _native.stability_map(inertia, viscous, np.asarray(ts2_s, float), np.asarray(kp, float), np.asarray(kd, float), delay_samples, velocity_filter_hz)


def write(out: Path, inertia: float, viscous: float, ts2_s, kp, kd, delay_samples: float, velocity_filter_hz: float | None) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    rho = stability_map(inertia, viscous, ts2_s, kp, kd, delay_samples, velocity_filter_hz)
    result = {
        "inertia_kg_m2": inertia,
        "viscous": viscous,
        "delay_samples": delay_samples,
        "velocity_filter_hz": velocity_filter_hz,
        "ts2_s": list(map(float, ts2_s)),
        "kp": list(map(float, kp)),
        "kd": list(map(float, kd)),
        "spectral_radius": rho.tolist(),
    }
    (out / "stability.json").write_text(json.dumps(result) + "\n")
    fig, axes = plt.subplots(1, len(kd), figsize=(4.2 * len(kd), 3.8), dpi=100, squeeze=False)
    for i, k in enumerate(kd):
        ax = axes[0, i]
        im = ax.pcolormesh(np.asarray(kp), np.asarray(ts2_s) * 1e3, rho[:, :, i], cmap="RdYlGn_r", vmin=0.0, vmax=2.0, shading="auto")
        if len(kp) > 1 and len(ts2_s) > 1:  # a contour needs a 2-D grid
            ax.contour(np.asarray(kp), np.asarray(ts2_s) * 1e3, rho[:, :, i], levels=[1.0], colors="k", linewidths=1.2)
        ax.set_title(f"K_d = {k:g}", fontsize=9)
        ax.set_xlabel("K_p (N·m/rad)")
        ax.set_ylabel("Ts2 (ms)")
    fig.colorbar(im, ax=axes.ravel().tolist(), label="spectral radius (black: = 1, the stability edge)")
    fig.suptitle(f"sampled PD loop, M = {inertia:g}, {delay_samples:g}-sample delay", fontsize=10)
    fig.savefig(out / "stability.png")
    plt.close(fig)
    return result
