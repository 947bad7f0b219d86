"""``DIR/report.html``: one page with a run's summary, its plots and its configuration.

The page stands alone — plain HTML and CSS, the plots embedded as base64 ``data:`` URIs, no
script, nothing fetched — so it can be mailed or attached to a ticket and still open. Every
piece of text from the run folder is escaped with ``html.escape``.
"""

from __future__ import annotations

import base64
import html
import json
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import msgspec

import knee_ctl
from knee_ctl.run_folder.read import RunFolder
from knee_ctl.run_folder.write import write_atomically

#: What each plot shows, under it on the page.
CAPTIONS = {
    "xy.png": "The cutter's XY trace over the zones, coloured by its distance past the zone II/III boundary, and that distance against time (Figs. 6.4, 7.14).",
    "force_displacement.png": (
        "Hand force and cutter displacement from the start against time, X and Y (Figs. 7.11–7.13); the force faint at every tick and, solid, low-passed at 5 Hz (2nd-order Butterworth, zero-phase)."
    ),
    "gains_profile.png": "The strategy's gains of joint 1 against the depth through zone II, moving out and coming back in (Fig. 5.7).",
    "timing.png": "Tick lateness, tick compute and host compute per cycle (zero on simulated time).",
    "registration.png": (
        "Where the registration's error falls on the plan: the target registration error |T̂ N⁻¹ x − T N⁻¹ x| (the fitted pose T̂ against the true one T, "
        "which only the simulator knows) over the plan's region at its floor, the plan's outline over it, and along the depth at its centre."
    ),
    "cut.png": (
        "The cut against the plan (7.5): the cut surface from above and from the side, each pixel the largest distance past the plan behind it "
        "(blue inside the plan, white on it, red past it; the material left grey), and the distance's histogram over the cut surface."
    ),
}

_CSS = """
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif; color: #222; max-width: 1180px; margin: 2em auto; padding: 0 1em; }
h1 { font-size: 1.5em; margin-bottom: .2em; } h2 { font-size: 1.15em; margin-top: 2em; border-bottom: 1px solid #ddd; }
.sub { color: #666; margin-top: 0; }
.headline { display: flex; flex-wrap: wrap; gap: .8em; margin: 1em 0; }
.headline div { background: #f4f1ea; border-radius: 6px; padding: .5em .9em; }
.headline b { display: block; font-size: 1.3em; }
.headline span { display: block; font-size: .85em; color: #555; max-width: 16em; }
.headline .within { border-left: 4px solid #2e7d32; } .headline .over { border-left: 4px solid #c62828; background: #fbeaea; }
table { border-collapse: collapse; width: 100%; }
td, th { text-align: left; vertical-align: top; padding: .25em .6em; border-bottom: 1px solid #eee; }
th { width: 30%; font-weight: 600; font-family: ui-monospace, monospace; font-size: .92em; }
figure { margin: 1.5em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { color: #555; font-size: .92em; }
pre { background: #f7f7f7; padding: .8em; overflow-x: auto; font-size: 12px; }
pre.wrap { white-space: pre-wrap; word-break: break-word; }
details { margin: .6em 0; } summary { cursor: pointer; font-weight: 600; }
"""


def _e(value: Any) -> str:
    return html.escape(str(value))


def _scalar(v: Any) -> bool:
    return v is None or isinstance(v, (bool, int, float, str))


def _text(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return str(v)


def _pairs(d: dict[str, Any]) -> str:
    return " · ".join(f"{_e(k)} {_e(_text(v))}" for k, v in d.items())


def _cell(v: Any) -> str:
    """One summary value as HTML: scalars as text, small records on a line, the rest as JSON."""
    if _scalar(v):
        return _e(_text(v))
    if isinstance(v, dict) and len(v) <= 8 and all(_scalar(x) for x in v.values()):
        return _pairs(v)
    if isinstance(v, list) and not v:
        return "none"
    if isinstance(v, list) and len(v) <= 12 and all(isinstance(x, dict) and all(_scalar(y) for y in x.values()) for x in v):
        return "<br>".join(_pairs(x) for x in v)
    return f'<details><summary>{_e(type(v).__name__)} of {len(v)}</summary><pre class="wrap">{_e(json.dumps(v))}</pre></details>'


@dataclass(frozen=True)
class Verdict:
    """A headline figure, the threshold it is held to and why, and the plain verdict."""

    name: str
    shown: str
    threshold: str
    ok: bool | None  # None: nothing to judge (the figure is context)

    @property
    def word(self) -> str:
        return {True: "within", False: "over", None: "context"}[self.ok]


def _share(count: Any, of: Any) -> float | None:
    return None if not isinstance(count, (int, float)) or not isinstance(of, (int, float)) or of <= 0 else 100.0 * count / of


#: Each headline figure's threshold: the thesis's worst penetration (Figs. 6.4, 7.12), a host
#: that misses at most 1 % of its periods, a target that overruns at most 0.1 % of its ticks, and
#: none of what should never happen (a refused command, a lost tick, an unplanned safe state).
MAX_PENETRATION_MM = 0.6
MISSED_HOST_PCT = 1.0
OVERRUN_PCT = 0.1


def verdicts(summary: dict[str, Any]) -> list[Verdict]:
    """The headline's figures with their verdicts (a missing figure is left out)."""
    out: list[Verdict] = []
    pen = summary.get("max_penetration_mm")
    if isinstance(pen, (int, float)):
        out.append(Verdict("max penetration", f"{pen:g} mm", f"≤ {MAX_PENETRATION_MM:g} mm (the thesis's worst, Figs. 6.4, 7.12)", pen <= MAX_PENETRATION_MM))
    missed = _share(summary.get("missed_host_cycles"), summary.get("host_cycles"))
    if missed is not None:
        out.append(Verdict("missed host cycles", f"{summary['missed_host_cycles']} ({missed:.2f} %)", f"≤ {MISSED_HOST_PCT:g} % of the host's periods", missed <= MISSED_HOST_PCT))
    over = _share(summary.get("overruns"), summary.get("ticks"))
    if over is not None:
        out.append(Verdict("overruns", f"{summary['overruns']} ({over:.3f} %)", f"≤ {OVERRUN_PCT:g} % of the ticks", over <= OVERRUN_PCT))
    for key, name, what in (("commands_rejected", "commands rejected", "0 (the target refuses only a malformed or stale command)"), ("telemetry_gaps", "telemetry gaps", "0 (every tick logged)")):
        v = summary.get(key)
        if isinstance(v, int):
            out.append(Verdict(name, str(v), what, v == 0))
    entries = summary.get("safe_state_entries")
    if isinstance(entries, list):
        causes = ", ".join(sorted({str(e.get("cause")) for e in entries if isinstance(e, dict)}))
        out.append(Verdict("safe-state entries", f"{len(entries)}" + (f" ({causes})" if causes else ""), "0, or each one a cause the scenario scripted (e-stop, hand off)", None if entries else True))
    speed, duration = summary.get("mean_free_zone_speed_mm_s"), summary.get("duration_s")
    if isinstance(speed, (int, float)):
        out.append(Verdict("free-zone speed", f"{speed:g} mm/s", "context: how fast the hand moved the cutter in zone I", None))
    if isinstance(duration, (int, float)):
        out.append(Verdict("duration", f"{duration:g} s", "context", None))
    reg = summary.get("registration")
    if isinstance(reg, dict) and isinstance(reg.get("passed"), bool):
        shown = f"passed, {reg.get('used', reg.get('points'))} points" if reg["passed"] else "refused"
        out.append(Verdict("registration", shown, str(reg.get("refused") or "the fit within its RMS bound and the checkpoint within its own; else the cutter stays disarmed"), reg["passed"]))
        for key, name in (("checkpoint_mm", "checkpoint"), ("tre_max_mm", "TRE max")):
            v = reg.get(key)
            if isinstance(v, (int, float)):
                what = "context: the checkpoint's distance from where the fit puts it" if key == "checkpoint_mm" else "context: the fit's worst error over the plan's surface, against the true pose"
                out.append(Verdict(name, f"{v:g} mm", what, None))
    complete = summary.get("recording_complete")
    if isinstance(complete, bool):
        out.append(Verdict("recording", "complete" if complete else "incomplete", "complete: every message of every channel in run.mcap", complete))
    return out


def _headline(summary: dict[str, Any]) -> str:
    return "".join(f'<div class="{v.word}">{_e(v.name)}<b>{_e(v.shown)}</b><span>{_e(v.word)}: {_e(v.threshold)}</span></div>' for v in verdicts(summary))


def _losses(summary: dict[str, Any]) -> str:
    """The recording's channels: written, published by their writer, and lost (or at least)."""
    losses = summary.get("recording_losses")
    if not isinstance(losses, dict):
        return ""

    def lost(e: dict[str, Any]) -> str:
        if "lost" in e:
            return str(e["lost"])
        if "lost_at_least" in e:
            return f"at least {e['lost_at_least']}"
        return f"{e.get('overwritten')} overwritten (newest-sample service)"

    rows = "".join(
        f"<tr><th>{_e(name)}</th><td>{_e(_text(e.get('recorded')))}</td><td>{_e(_text(e.get('published')))}</td><td>{_e(lost(e))}</td></tr>" for name, e in losses.items() if isinstance(e, dict)
    )
    return f"<h2>Recording</h2><table><tr><th>channel</th><th>written</th><th>published</th><th>lost</th></tr>{rows}</table>"


def _cut_caption(path: Path) -> str:
    """cut.png's caption, with the figures it was drawn with (its PNG text)."""
    from knee_ctl.run_folder.cut_plot import drawn_figures

    f = drawn_figures(path) or {}
    figures = f" Over the {int(f['faces']):,} faces of the cut surface: over-cut max {f['overcut_max_mm']} mm, rms {f['overcut_rms_mm']} mm, p95 {f['overcut_p95_mm']} mm." if f else ""
    return CAPTIONS["cut.png"] + figures


def _image(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    caption = _cut_caption(path) if path.name == "cut.png" else CAPTIONS.get(path.name, path.name)
    return f'<figure><img src="data:image/png;base64,{data}" alt="{_e(caption)}"><figcaption>{_e(path.name)}: {_e(caption)}</figcaption></figure>'


def _files(run: RunFolder) -> str:
    files = [p for p in sorted(run.path.iterdir()) if p.is_file() and p.name != "report.html" and not p.name.endswith(".partial")]
    rows = "".join(f"<tr><th>{_e(p.name)}</th><td>{p.stat().st_size:,} bytes</td></tr>" for p in files)
    return f"<table>{rows}</table>"


def render(run: RunFolder, plots: list[Path]) -> str:
    """The page, as text."""
    s = run.summary
    title = f"knee-ctl {s.get('mode', '?')} · {s.get('strategy', '?')} · {run.path.name}"
    summary_rows = "".join(f"<tr><th>{_e(k)}</th><td>{_cell(v)}</td></tr>" for k, v in s.items())
    config = json.dumps(msgspec.to_builtins(run.scenario), indent=2, ensure_ascii=False)
    rig = run.scenario.rig_toml if run.scenario is not None else None
    written = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{_e(title)}</h1>",
        f'<p class="sub">Run folder {_e(run.path.resolve())} · report written {_e(written)} by knee-ctl {_e(knee_ctl.__version__)}</p>',
        *([f"<p><strong>Partial run:</strong> {_e(s.get('partial_note', 'the run was cut off'))}.</p>"] if run.partial else []),
        "<p>Each figure against its threshold: <b>within</b> it, <b>over</b> it (look into it), or context.</p>",
        f'<div class="headline">{_headline(s)}</div>',
        _losses(s),
        "<h2>Summary</h2>",
        "<p>summary.json as the run wrote it (tables from run.mcap, the recording, when the folder has it); the keys are described in docs/running.md, section Run folder.</p>",
        f"<table>{summary_rows}</table>",
        "<h2>Plots</h2>",
        *(_image(p) for p in plots),
        "<h2>Configuration</h2>",
        f"<details><summary>scenario.json — the resolved scenario, SI units</summary><pre>{_e(config)}</pre></details>",
    ]
    if isinstance(rig, str):
        parts.append(f"<details><summary>rig file (rig_toml above, as text)</summary><pre>{_e(rig)}</pre></details>")
    parts += ["<h2>Files</h2>", _files(run), "</body></html>", ""]
    return "\n".join(parts)


def write_report(run_dir: str | Path) -> Path:
    """Draws the run's plots (``plot_run``) and writes ``run_dir/report.html``; returns its path."""
    from knee_ctl.run_folder.plots import plot_run

    run = RunFolder.load(run_dir, need_scenario=True)
    plots = plot_run(run.path)
    page = render(run, plots)
    return write_atomically(run.path / "report.html", lambda tmp: tmp.write_text(page, encoding="utf-8"))
