"""7.5–7.6's cuts as checks, in lockstep on the simulated rig with the material model: the
foam's down-cutting resistance (7.5.1), the total cutting error of each foam shape under both
control laws (7.5.1, Figs. 7.25–7.30), the shape of the bone's resistance (7.5.2, Fig. 7.31),
chapter 8's 9 N design rule, and 7.6's "the robot will not bounce back upon cutting".

The down-cuts are the milling hand plunging at a set feed (its region a point: a vertical
path) under modified damping, into the foam block of 7.5.1 or the top of the procedural
femur's lateral condyle (1.5 mm of cortex over cancellous bone)."""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from knee_ctl.config.load import resolve
from knee_ctl.config.scenario import build_arm
from knee_ctl.thesis.check_chapter6 import DIRECTION_SOURCE
from knee_ctl.thesis.cuts import FOAM_SHAPES, STRATEGIES, run_cut, scenario_data, scenario_path
from knee_ctl.thesis.verdict import effect, judge

#: 7.5.1: "When the speed of the manipulator was 6 mm/sec., the down cutting resistance was about 1.5N".
FOAM_N = 1.5
#: "about 1.5N" to two significant figures (±0.05 N) and the hand's feed, held to within 5 % of
#: 6 mm/s by its spring: the force is proportional to the feed at a given engagement.
FOAM_BAND_N = (round((FOAM_N - 0.05) * 0.95, 3), round((FOAM_N + 0.05) * 1.05, 3))
THESIS_ERROR_MM = 1.0
RULE_N = 9.0
SEEDS = (1, 2, 3, 4, 5, 6, 7, 8)
#: The surface the down-cuts start from, relative to the start height, m.
TOP_M = -0.5e-3
CORTEX_M = 1.5e-3


def _plunge(material: str, feed_mm_s: float, seed: int, depth_mm: float = 4.0) -> dict[str, Any]:
    """A scenario table: the milling hand plunging at `feed_mm_s` from 0.3 mm above the surface."""
    d = scenario_data("circle")
    d["seed"] = seed
    d["duration_s"] = 0.9 + (depth_mm + 0.5) / feed_mm_s  # the cutter reaches the path's end
    d["constraint"] = {"type": "column", "centre_mm": "start", "radius_mm": 10.0, "z_range_mm": [-20.0, 20.0], "zone2_width_mm": 2.0, "delta_r_mm": 0.1}
    d["hand"] = {
        **d["hand"],
        "round": False,
        "half_size_mm": [0.01, 0.01],
        "margin_mm": 0.0,
        "step_over_mm": 0.02,
        "top_mm": TOP_M * 1e3 + 0.3,
        "depth_mm": depth_mm + 0.3,
        "layer_mm": 2.0,
        "feed_mm_s": feed_mm_s,
        "noise_n": 0.0,
        # Stiff and never waiting: the cutter follows the point at the feed, a steady lag behind.
        "stiffness_n_per_m": 6000.0,
        "force_limit_n": 20.0,
        "lag_mm": 10.0,
        "wait_s": 0.0,
    }
    if material == "foam":
        d["cutting"]["workpiece"] = {"kind": "block", "material": "foam", "size_mm": [20.0, 20.0, 10.0], "position_mm": [130.0, 157.0, TOP_M * 1e3]}
    else:  # the femur's lateral condyle's top, (18, -3) mm from its origin, under the start
        d["cutting"]["workpiece"] = {"kind": "femur", "scale": 1.0, "cortical_thickness_mm": CORTEX_M * 1e3, "position_mm": [112.0, 160.0, TOP_M * 1e3]}
    return d


def _trace(d: dict[str, Any]) -> dict[str, Any]:
    """The down-cut's resistance against depth below the surface, per host period."""
    from knee_ctl.processes.lockstep import run_sim
    from knee_ctl.run_folder.workpiece import CUTTING_TABLE

    res = resolve(d, scenario_path("circle").parent)
    with tempfile.TemporaryDirectory(prefix="knee-plunge-") as tmp:
        summary = run_sim(res, res.duration_s, Path(tmp))
        with np.load(Path(tmp) / CUTTING_TABLE) as c:
            cols = [str(x) for x in c["columns"]]
            cut = c["data"]
        with np.load(Path(tmp) / "telemetry.npz") as t:
            tcols = [str(x) for x in t["columns"]]
            tel = t["data"]
    q = tel[:, [tcols.index(f"q{i}") for i in range(3)]]
    z = build_arm(res).forward_many(q)[:, 2]
    tt = tel[:, tcols.index("time_s")]
    time_s = cut[:, cols.index("time_s")]
    zc = np.interp(time_s, tt, z)
    vz = np.gradient(zc, time_s)
    return {
        "depth_mm": (TOP_M - zc) * 1e3,
        "force_n": cut[:, cols.index("cutting_force_n")],
        "speed_mm_s": -vz * 1e3,
        "peak_n": summary["cut"]["peak_cutting_force_n"],
        "safe": [e["cause"] for e in summary["safe_state_entries"]],
    }


def _band(tr: dict[str, Any], lo_mm: float, hi_mm: float) -> float:
    m = (tr["depth_mm"] >= lo_mm) & (tr["depth_mm"] < hi_mm)
    return float(np.mean(tr["force_n"][m])) if np.any(m) else float("nan")


_CACHE: dict[tuple[str, float, int], dict[str, Any]] = {}


def trace(material: str, feed_mm_s: float, seed: int = 1) -> dict[str, Any]:
    key = (material, feed_mm_s, seed)
    if key not in _CACHE:
        _CACHE[key] = _trace(_plunge(material, feed_mm_s, seed))
    return _CACHE[key]


def _entry(cid: str, what: str, thesis, ours, unit: str, ok: bool, quote: str, criterion: str, kind, tolerance: str, source: str, figure: str | None = None, **extra) -> dict:
    e = {"id": cid, "what": what, "thesis": thesis, "ours": ours, "unit": unit, "rel_error": None, "pass": bool(ok), "thesis_text": quote, "criterion": criterion, "figure": figure, "runs": {}}
    e.update(extra)
    return judge(e, kind, tolerance, source)


def foam_force(plot=None) -> dict:
    tr = trace("foam", 6.0)
    steady = (tr["depth_mm"] > 1.0) & (tr["depth_mm"] < 3.0)
    f = float(np.median(tr["force_n"][steady]))
    v = float(np.median(tr["speed_mm_s"][steady]))
    return _entry(
        "fig7.31-foam",
        "foam block, 5 mm end mill at 16,000 rpm cutting down at 6 mm/s (the milling hand, modified damping): the down-cutting resistance",
        FOAM_N,
        round(f, 3),
        "N",
        FOAM_BAND_N[0] <= f <= FOAM_BAND_N[1],
        "7.5.1: 'When the speed of the manipulator was 6 mm/sec., the down cutting resistance was about 1.5N'",
        f"median over 1-3 mm deep in {FOAM_BAND_N[0]:g}-{FOAM_BAND_N[1]:g} N (the cutter at {v:.2f} mm/s)",
        "matches",
        f"{FOAM_BAND_N[0]:g}-{FOAM_BAND_N[1]:g} N",
        "'about 1.5N' to two significant figures (±0.05 N), and the feed within 5 % of 6 mm/s (the hand's spring), the force being proportional to the feed",
        figure=_figure(plot),
        speed_mm_s=round(v, 3),
    )


def _figure(plot) -> str | None:
    """The down-cutting traces (foam 6 mm/s, bone 6 and 12 mm/s) against depth, with the thesis's numbers."""
    out = getattr(plot, "out", None)
    if out is None:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for (material, feed), colour in ((("foam", 6.0), "#888"), (("bone", 6.0), "#1f6fb4"), (("bone", 12.0), "#c0392b")):
        tr = trace(material, feed)
        ax.plot(tr["depth_mm"], tr["force_n"], lw=0.8, color=colour, label=f"{material}, {feed:g} mm/s")
    ax.axhline(FOAM_N, color="#888", ls="--", lw=0.8)
    ax.text(3.6, FOAM_N + 0.15, "7.5.1: foam about 1.5 N at 6 mm/s", fontsize=7, color="#555", ha="right")
    ax.axhline(RULE_N, color="k", ls=":", lw=0.8)
    ax.text(3.6, RULE_N - 0.5, "chapter 8: under 9 N for the hardest tissue", fontsize=7, ha="right")
    ax.axvline(0.0, color="#1f6fb4", lw=0.5)
    ax.axvline(CORTEX_M * 1e3, color="#1f6fb4", lw=0.5, ls="--")
    ax.text(0.05, 0.3, "A: contact", fontsize=7, color="#1f6fb4")
    ax.text(CORTEX_M * 1e3 + 0.05, 0.3, "B: through the 1.5 mm cortex (Fig. 7.31: the resistance drops a little)", fontsize=7, color="#1f6fb4")
    ax.set_xlim(-0.5, 4.0)
    ax.set_xlabel("depth below the surface (mm)")
    ax.set_ylabel("cutting resistance (N)")
    ax.set_title("Down-cutting resistance, 5 mm end mill (Fig. 7.31: beef bone at 6 and 12 mm/s)", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    name = "fig7.31.png"
    fig.savefig(Path(out) / name, dpi=90)
    plt.close(fig)
    return name


def _peak(tr: dict[str, Any]) -> tuple[float, float]:
    """The smoothed trace's peak (over 0.2 mm of depth) and its depth."""
    m = (tr["depth_mm"] > -0.3) & (tr["depth_mm"] < 3.8)
    d, f = tr["depth_mm"][m], tr["force_n"][m]
    bins = np.arange(-0.3, 3.0, 0.2)
    means = np.array([np.mean(f[(d >= a) & (d < a + 0.2)]) if np.any((d >= a) & (d < a + 0.2)) else 0.0 for a in bins])
    i = int(np.argmax(means))
    return float(means[i]), float(bins[i] + 0.1)


def bone_shape(plot=None, seeds: tuple[int, ...] = SEEDS) -> dict:
    rise = effect(seeds, lambda k: _peak(trace("bone", 6.0, k))[0], lambda k: _band(trace("bone", 6.0, k), 0.0, 0.2))
    drop = effect(seeds, lambda k: _peak(trace("bone", 6.0, k))[0], lambda k: _band(trace("bone", 6.0, k), 2.0, 3.0))
    peak, at = _peak(trace("bone", 6.0, seeds[0]))
    after = _band(trace("bone", 6.0, seeds[0]), 2.0, 3.0)
    ok = rise.above_zero() and drop.above_zero() and at < CORTEX_M * 1e3 + 0.3
    return _entry(
        "fig7.31-bone",
        "femur's condyle (1.5 mm of cortex over cancellous bone) cut down at 6 mm/s: the resistance rises with the contact and drops at break-through",
        "rises, then drops a little",
        f"{peak:.2f} N at {at:.1f} mm, {after:.2f} N past the cortex ({100 * (1 - after / peak):.0f} % drop)",
        "N",
        ok,
        "7.5.2: 'The cutting resistance steadily increases as the contact surface between the cutter and bones becomes larger. "
        "However, it can be seen that the cutting resistance drops a little bit when the cutter is cutting through the outer layer of the bone.'",
        f"peak − first 0.2 mm: {rise.text('N', 2)}; peak − 2–3 mm: {drop.text('N', 2)}; the peak within the cortex",
        "direction",
        "95 % intervals of both paired effects exclude 0 on the thesis's side",
        DIRECTION_SOURCE,
        rise=rise.record(),
        drop=drop.record(),
    )


def bone_speed(plot=None, seeds: tuple[int, ...] = SEEDS) -> dict:
    e = effect(seeds, lambda k: _band(trace("bone", 12.0, k), 0.0, 3.0), lambda k: _band(trace("bone", 6.0, k), 0.0, 3.0))
    return _entry(
        "fig7.31-speed",
        "femur's condyle cut down at 12 mm/s against 6 mm/s: the mean resistance over the first 3 mm",
        "higher at 12 mm/s",
        round(e.mean, 3),
        "N",
        e.above_zero(),
        "7.5.2, Fig. 7.31 (a) and (b): the down-cutting resistance of beef bones at 6 mm/s and at 12 mm/s, higher at 12",
        f"12 − 6 mm/s: {e.text('N', 2)}",
        "direction",
        "95 % interval of the paired effect excludes 0 on the thesis's side",
        DIRECTION_SOURCE,
        effect=e.record(),
    )


def nine_newtons(plot=None, seeds: tuple[int, ...] = SEEDS) -> dict:
    peaks = [trace("bone", 12.0, k)["peak_n"] for k in seeds]
    worst = max(peaks)
    return _entry(
        "ch8.9n",
        "the hardest tissue (the femur's cortex) cut down at 12 mm/s, the top of the working feed: the peak cutting force, the tooth-passing ripple's crests included",
        RULE_N,
        round(worst, 3),
        "N",
        worst < RULE_N,
        "Chapter 8: the cutting force is below 9 N when cutting the hardest tissue (bone): 'light load to human'",
        f"peak < {RULE_N:g} N on each of {len(seeds)} seeds",
        "beats",
        f"< {RULE_N:g} N on every seed",
        "the thesis's design rule as printed",
        peaks_n=[round(p, 3) for p in peaks],
    )


def foam_cuts(plot=None, quick: bool = False) -> list[dict]:
    """The total cutting error of each foam shape under both control laws: the over-cut's largest."""
    out = []
    for shape in FOAM_SHAPES:
        cuts = {s: run_cut(scenario_data(shape, s, small=quick))["cut"] for s in STRATEGIES}
        worst = max(c["overcut_max_mm"] for c in cuts.values())
        desc = ", ".join(f"{s}: over-cut max {c['overcut_max_mm']:.3f} mm, coverage {c['coverage']:.2f}" for s, c in cuts.items())
        out.append(
            _entry(
                f"fig7.25-7.30-{shape}",
                f"foam {shape} (knee_ctl/scenarios/cut_{shape}.toml{', a third of its size' if quick else ''}) milled by the milling hand, "
                "modified damping and implicit force control: the cut's largest distance past the plan",
                THESIS_ERROR_MM,
                round(worst, 3),
                "mm",
                worst < THESIS_ERROR_MM,
                "7.5.1: 'The experimental results have shown the total cutting error is less than 1 mm either by implicit force control or by modified damping control.'",
                desc,
                "beats",
                f"< {THESIS_ERROR_MM:g} mm under each law",
                "the thesis's bound as printed; the cut measured from the voxels (to half a voxel, 0.1 mm)",
                cuts={s: {k: v for k, v in c.items() if k != "measure"} for s, c in cuts.items()},
            )
        )
    return out


def no_bounce(plot=None) -> dict:
    """7.6 on the bone dome: the arm does not bounce back as the cutter meets bone."""
    from knee_ctl.config.scenario import load
    from knee_ctl.processes.lockstep import run_sim

    res = load(scenario_path("circle").parent / "bone_dome.toml")
    with tempfile.TemporaryDirectory(prefix="knee-bounce-") as tmp:
        summary = run_sim(res, res.duration_s, Path(tmp))
        with np.load(Path(tmp) / "telemetry.npz") as t:
            cols = [str(x) for x in t["columns"]]
            energy = t["data"][:, cols.index("wall_energy_j")]
    causes = [e["cause"] for e in summary["safe_state_entries"]]
    low = float(np.min(energy))
    ok = causes == ["stop"] and low >= 0.0 and summary["cut"]["removed_mm3"] > 0
    return _entry(
        "ch7.6-bounce",
        "the bone dome (knee_ctl/scenarios/bone_dome.toml: the femur's condyle milled in layers, implicit force control and the wall): no bounce-back",
        "no bounce-back",
        f"safe states {causes}, the wall's energy observer ≥ {low:.3g} J",
        "",
        ok,
        "7.6: 'Upon cutting a hard bone, the surgeon can approach the bone slowly and cut it through little by little. Therefore, the robot will not bounce back upon cutting.'",
        "no safe state but the run's stop, and the wall's passivity observer at or above 0 at every tick",
        "matches",
        "no safe state; observer ≥ 0 J",
        "the thesis's claim, read as the target never leaving the cut (no safe state) and the wall never giving out energy",
        cut={k: v for k, v in summary["cut"].items() if k != "measure"},
    )


def checks() -> list[tuple[str, Callable[..., Any]]]:
    return [("fig7.31-foam", foam_force), ("fig7.31-bone", bone_shape), ("fig7.31-speed", bone_speed), ("ch8.9n", nine_newtons), ("fig7.25-7.30", foam_cuts), ("ch7.6-bounce", no_bounce)]
