"""The thesis's plots of a run, from its folder alone (S.C. Ho 1995), as PNGs beside the data.

- ``xy.png``: the cutter's trace over the zones (Figs. 6.4, 7.14), made by ``knee_ctl.run_folder.trace_plot``
  when the run is written; reused here, redrawn only when it is missing;
- ``force_displacement.png``: the hand force and the cutter's displacement from its start
  against time, per axis X and Y (Figs. 7.11–7.13);
- ``gains_profile.png``: the strategy's K_p and K_d of joint 1 against the depth through
  zone II, moving out and coming back in (Fig. 5.7);
- ``timing.png``: histograms of tick lateness, tick compute and host compute per cycle;
- ``cut.png``, for a run with a workpiece: the cut surface coloured by its distance past the
  plan, from above and from the side, and its histogram (``knee_ctl.run_folder.cut_plot``).

Figures are drawn on matplotlib's Agg canvas directly, without pyplot's global state, so
plotting in a process that also shows windows (or in a test) changes nothing there.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from knee_ctl.run_folder.read import RunFolder, RunFolderError
from knee_ctl.wire.messages import STATE_COLUMNS

FORCE_COLOUR, MOVE_COLOUR = "#1f5fa8", "#b2411c"
ZONE_COLOURS = {1: "#dff0df", 2: "#f2e6c9", 3: "#f6d5d0"}  # as in xy.png


def _new_figure(width_in: float, height_in: float) -> Figure:
    fig = Figure(figsize=(width_in, height_in), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, run: RunFolder, what: str, path: Path) -> Path:
    """Titles the figure with `what` and the run (mode, strategy, duration), and writes it to `path`."""
    s = run.summary
    cut = " · PARTIAL: the run was cut off" if run.partial else ""
    fig.suptitle(f"{what} · {s.get('mode', '?')} · {s.get('strategy', '?')} · {float(s.get('duration_s', 0.0)):.1f} s{cut}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    return path


def _note(ax: Axes, text: str) -> None:
    """Says on the plot why there is nothing to draw, instead of failing."""
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=9, color="#555555", wrap=True)
    ax.set_xticks([])
    ax.set_yticks([])


#: The overlay's cut-off: a hand moves below 3–5 Hz (6.2), so 5 Hz keeps the hand's force and
#: drops the noise, the cutting and the inner loop's ripple that make the raw trace a solid band.
HAND_LOWPASS_HZ = 5.0
LOWPASS_TEXT = f"low-passed: 2nd-order Butterworth, {HAND_LOWPASS_HZ:g} Hz, zero-phase (forward and back)"


def lowpass(x: np.ndarray, t: np.ndarray, cutoff_hz: float = HAND_LOWPASS_HZ) -> np.ndarray:
    """`x` sampled at times `t`, low-passed without delay (filtfilt of a 2nd-order Butterworth);
    a series too short to filter, or one sampled too slowly for the cut-off, is returned as is."""
    from scipy.signal import butter, filtfilt

    if len(x) < 16:
        return np.asarray(x, dtype=float)
    fs = 1.0 / float(np.median(np.diff(t)))
    if not np.isfinite(fs) or cutoff_hz >= 0.5 * fs:
        return np.asarray(x, dtype=float)
    b, a = butter(2, cutoff_hz / (0.5 * fs))
    return np.asarray(filtfilt(b, a, np.asarray(x, dtype=float)), dtype=float)


def plot_force_displacement(run: RunFolder, path: Path) -> Path:
    """Figs. 7.11–7.13: per axis, the measured hand force (N) and the cutter's displacement
    from its start position (mm, forward kinematics of the encoder angles) against time."""
    arm = run.arm()
    if arm is None:
        raise RunFolderError(f"{run.path}: has no scenario.json, so the arm's kinematics are unknown")
    fig = _new_figure(10.0, 6.5)
    axes = fig.subplots(2, 1, sharex=True)
    t = run.col("time_s")
    if len(t) == 0:
        for ax in axes:
            _note(ax, "no ticks in telemetry.npz")
    else:
        xyz = arm.forward_many(run.cols("q0", "q1", "q2"))
        moved_mm = (xyz[:, :2] - xyz[0, :2]) * 1e3
        for k, ax in enumerate(axes):
            axis = "XY"[k]
            force = run.col(f"force_n{k}")
            ax.plot(t, force, lw=0.5, color=FORCE_COLOUR, alpha=0.3, label="hand force, every tick")
            ax.plot(t, lowpass(force, t), lw=1.3, color=FORCE_COLOUR, label=LOWPASS_TEXT)
            ax.legend(loc="upper left", fontsize=7, frameon=False)
            ax.set_ylabel(f"hand force F{axis.lower()} (N)", color=FORCE_COLOUR)
            ax.tick_params(axis="y", colors=FORCE_COLOUR)
            ax.axhline(0.0, color="#999999", lw=0.5)
            ax.grid(alpha=0.3)
            ax2 = ax.twinx()
            ax2.plot(t, moved_mm[:, k], lw=1.0, color=MOVE_COLOUR)
            ax2.set_ylabel(f"{axis} displacement (mm)", color=MOVE_COLOUR)
            ax2.tick_params(axis="y", colors=MOVE_COLOUR)
            ax.set_title(f"{axis} axis", fontsize=9, loc="left")
        axes[-1].set_xlabel("time (s)")
    return _save(fig, run, "hand force and cutter displacement (Figs. 7.11–7.13)", path)


def plot_gains_profile(run: RunFolder, path: Path) -> Path:
    """Fig. 5.7: K_p and K_d of joint 1 against the depth through zone II, moving out and
    coming back in, from the scenario's strategy; a little of zones I and III either side."""
    from knee_ctl.config.scenario import UNITS_PER_VOLT
    from knee_ctl.strategies import ImplicitJoint

    if run.scenario is None:
        raise RunFolderError(f"{run.path}: has no scenario.json, so the strategy's gains are unknown")
    config = run.scenario.strategy
    fig = _new_figure(8.0, 6.0)
    ax_kp, ax_kd = fig.subplots(2, 1, sharex=True)
    if config.name != ImplicitJoint.name:
        for ax in (ax_kp, ax_kd):
            _note(ax, f"no gain profile for strategy {config.name!r}: Fig. 5.7 is the {ImplicitJoint.name} strategy's")
    else:
        strategy = ImplicitJoint.from_config(config)
        width_mm = float(run.scenario.constraint["zone2_width_m"]) * 1e3
        per_unit = run.scenario.rig.io.effort_per_volt[0] / UNITS_PER_VOLT  # N·m per controller unit
        # Each zone drawn on its own, so the jumps at the boundaries show as jumps.
        spans = {1: (-0.25, 0.0), 2: (0.0, 1.0), 3: (1.0, 1.25)}
        for outward, style, label in ((True, "-", "moving out"), (False, "--", "coming back in")):
            for zone, (d0, d1) in spans.items():
                depth = np.linspace(d0, d1, 101)
                kp, kd = np.array([strategy.profile(zone, d, outward) for d in depth]).transpose(1, 0, 2)[:, :, 0]
                lab = label if zone == 2 else None
                ax_kp.plot(depth * width_mm, kp, style, color="#5a2d82", lw=1.4, label=lab)
                ax_kd.plot(depth * width_mm, kd, style, color="#1b7f5a", lw=1.4, label=lab)
        for ax, what, unit in ((ax_kp, "$K_p$", "N·m/rad"), (ax_kd, "$K_d$", "N·m·s/rad")):
            for zone, (d0, d1) in spans.items():
                ax.axvspan(d0 * width_mm, d1 * width_mm, color=ZONE_COLOURS[zone], zorder=0)
                ax.text((d0 + d1) / 2 * width_mm, 1.0, f"zone {'I' * zone}", transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=8)
            ax.set_ylabel(f"{what} joint 1 ({unit})")
            ax.grid(alpha=0.3)
            ax.legend(loc="upper left", fontsize=8)
            sec = ax.secondary_yaxis("right", functions=(lambda v: v / per_unit, lambda u: u * per_unit))
            sec.set_ylabel(f"{what} (controller units, eq. 4.71)", fontsize=8)
        ax_kd.set_xlabel(f"depth into zone II from the zone I/II boundary (mm; zone II is {width_mm:g} mm wide)")
    return _save(fig, run, "gains against position, joint 1 (Fig. 5.7)", path)


def _histogram(ax: Axes, values_s: np.ndarray, what: str, mode: str) -> None:
    us = np.asarray(values_s, dtype=float) * 1e6
    us = us[np.isfinite(us)]
    ax.set_title(what, fontsize=9)
    if len(us) == 0:
        _note(ax, "no samples")
        return
    if not np.any(us != 0.0):
        why = "a sim run steps simulated time,\nso nothing is timed" if mode == "sim" else "nothing was timed"
        _note(ax, f"all {len(us)} samples are zero:\n{why}")
        return
    p50, p99 = np.percentile(us, [50, 99])
    ax.hist(us, bins=min(100, max(10, int(np.sqrt(len(us))))), color="#4c72b0", log=True)
    for v, name, style in ((p50, "p50", "-"), (p99, "p99", "--")):
        ax.axvline(v, color="#c44e52", ls=style, lw=1.0, label=f"{name} {v:.2f} µs")
    ax.plot([], [], " ", label=f"max {np.max(us):.2f} µs · n {len(us)}")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_xlabel("µs")
    ax.set_ylabel("count")
    ax.grid(alpha=0.3)


def plot_timing(run: RunFolder, path: Path) -> Path:
    """Where the time went: how late each tick woke, each tick's work, each host cycle's work.
    A tick's compute_s is the previous tick's work, so the first tick is left out."""
    mode = str(run.summary.get("mode", "?"))
    fig = _new_figure(12.0, 4.0)
    axes = fig.subplots(1, 3)
    _histogram(axes[0], run.col("lateness_s"), "tick lateness (past the deadline)", mode)
    _histogram(axes[1], run.col("compute_s")[1:], "tick compute (target)", mode)
    if len(run.host) == 0 and not (run.path / "host_cycles.npz").is_file():
        axes[2].set_title("host compute per cycle", fontsize=9)
        _note(axes[2], "no host_cycles.npz in the run folder")
    else:
        _histogram(axes[2], run.host_col("compute_s"), "host compute per cycle", mode)
    return _save(fig, run, "timing", path)


def ensure_xy(run: RunFolder) -> Path:
    """xy.png as the run wrote it (``knee_ctl.run_folder.trace_plot.plot_xy``), redrawn only if missing."""
    path = run.path / "xy.png"
    if path.is_file() and path.stat().st_size > 0:
        return path
    arm = run.arm()
    if run.scenario is None or arm is None:
        raise RunFolderError(f"{run.path}: has no xy.png and no scenario.json to redraw it from")
    from knee_ctl.config.scenario import build_constraint
    from knee_ctl.run_folder.trace_plot import plot_xy

    plot_xy(path, run.cols(*STATE_COLUMNS), build_constraint(run.scenario), arm, run.summary)
    return path


#: The PNGs ``plot_run`` writes, in the order a reader wants them.
PLOT_FILES = ("xy.png", "force_displacement.png", "gains_profile.png", "timing.png")


def plot_cut_of(run: RunFolder, path: Path) -> Path:
    """cut.png (``knee_ctl.run_folder.cut_plot``): the cut against the plan the summary measured it against."""
    from knee_ctl.config.resolved import MaterialCuttingConfig
    from knee_ctl.config.scenario import build_constraint
    from knee_ctl.run_folder.cut_plot import cut_faces, plot_cut
    from knee_ctl.run_folder.workpiece import FILE_NAME, plan_measure, read_workpiece

    if run.scenario is None or not isinstance(run.scenario.cutting, MaterialCuttingConfig):
        raise RunFolderError(f"{run.path}: its scenario.json has no material cutting model, so its {FILE_NAME} has no plan to be measured against")
    try:
        initial, final, _ = read_workpiece(run.path / FILE_NAME)
    except (KeyError, ValueError) as e:
        raise RunFolderError(f"{run.path / FILE_NAME}: cannot be read as a workpiece ({e})") from None
    faces = cut_faces(initial, final, *plan_measure(run.scenario, build_constraint(run.scenario)))
    s = run.summary
    title = f"the cut against the plan (7.5) · {s.get('mode', '?')} · {s.get('strategy', '?')} · {float(s.get('duration_s', 0.0)):.1f} s"
    return plot_cut(initial, final, faces, path, title)


def plot_run(run_dir: str | Path) -> list[Path]:
    """Writes the run's plots into its folder (it needs scenario.json); returns their paths.
    A run with a workpiece gets cut.png after PLOT_FILES, and one that registered its bone
    registration.png."""
    run = RunFolder.load(run_dir, need_scenario=True)
    paths = [
        ensure_xy(run),
        plot_force_displacement(run, run.path / "force_displacement.png"),
        plot_gains_profile(run, run.path / "gains_profile.png"),
        plot_timing(run, run.path / "timing.png"),
    ]
    if (run.path / "workpiece.npz").is_file():
        paths.append(plot_cut_of(run, run.path / "cut.png"))
    from knee_ctl.run_folder.registration_plot import FILE_NAME, plot_registration

    if (registered := plot_registration(run, run.path / FILE_NAME)) is not None:
        paths.append(registered)
    return paths
