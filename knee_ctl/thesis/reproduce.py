"""``knee-ctl reproduce``: run the reproductions and write DIR/report.json and DIR/report.md
(with one PNG per chapter 6–7 figure)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from knee_ctl.control.dynamics import CORRECTIONS as DYNAMICS_CORRECTIONS
from knee_ctl.thesis import check_chapter4 as chapter4
from knee_ctl.thesis import check_chapter6 as chapter6
from knee_ctl.thesis import check_chapter7 as chapter7
from knee_ctl.thesis.closed_form import CORRECTIONS

CHAPTERS = ("chapter4", "chapter6", "chapter7")


def all_checks(chapters: tuple[str, ...] = CHAPTERS) -> list[tuple[str, str, Callable]]:
    """(chapter, id, function) for every check, in report order."""
    out = []
    for name, mod in (("chapter4", chapter4), ("chapter6", chapter6), ("chapter7", chapter7)):
        if name in chapters:
            out += [(name, cid, f) for cid, f in mod.checks()]
    return out


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v).replace("|", "\\|")


def run(out: Path, progress: Callable[[str], None] | None = None, chapters: tuple[str, ...] = CHAPTERS) -> list[dict]:
    from knee_ctl.thesis.figures import plotter

    out.mkdir(parents=True, exist_ok=True)
    plot = plotter(out)
    results = []
    for chapter, cid, check in all_checks(chapters):
        if progress:
            progress(cid)
        r = check() if chapter == "chapter4" else check(plot)
        r["chapter"] = chapter
        results.append(r)
    (out / "report.json").write_text(json.dumps(results, indent=1, ensure_ascii=False) + "\n")
    lines = ["# knee-ctl reproduction report", ""]
    ch4 = [r for r in results if r["chapter"] == "chapter4"]
    if ch4:
        lines += [
            "## Chapter 4",
            "",
            "Chapter 4's closed forms (knee_ctl/thesis/closed_form.py, corrected where printed wrong) against the",
            "lockstep simulation of the one-link rig (the target's law, emulation and plant; ideal I/O, no",
            "Coulomb friction, Ts2 = 50 µs, Δt = 2 ms). Pass: within 2 %.",
            "",
            "| id | check | thesis (formula) | ours (lockstep) | unit | error | pass |",
            "| --- | --- | ---: | ---: | --- | ---: | --- |",
        ]
        for r in ch4:
            err = "—" if r["rel_error"] is None else f"{100 * r['rel_error']:.2f} %"
            lines.append(f"| {r['id']} | {r['what']} | {r['thesis']:.6g} | {r['ours']:.6g} | {r['unit']} | {err} | {'yes' if r['pass'] else 'NO'} |")
        lines.append("")
    later = [r for r in results if r["chapter"] != "chapter4"]
    if later:
        lines += [
            "## Chapters 6 and 7",
            "",
            "The two-link arm of Table 6.1 (the shipped rig: Coulomb friction 0.38 N·m and stiction 0.45 N·m per joint,",
            "encoders, DAC, force sensor with noise) in lockstep with the host's interpreter, on the circle of 6.2",
            "(5/10 mm) or 7.3 (10/20 mm), with the eq. 6.17 hand, from θ1 = 0, θ2 = 90°; Ts1 = 5 ms, Ts2 = 1 ms unless",
            "the figure changes them. Gains: knee_ctl/thesis/two_link.py and chapter6.py (thesis units converted",
            "at the edge; where only a figure gives a profile, our choice is stated there). Nothing is tuned to a",
            "printed figure: a check that does not reproduce the thesis says NO and the criterion column says why.",
            "Effects small next to the hand's random push (Figs. 6.5, 6.6, 6.16, 6.17) are judged on the paired",
            "difference over seeds 1–4 (same seed, same hand): the mean must exceed two standard errors. The",
            "figures show seed 1.",
            "",
            "| id | check | thesis | ours | unit | criterion | pass |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        for r in later:
            lines.append(f"| {r['id']} | {_fmt(r['what'])} | {_fmt(r['thesis'])} | {_fmt(r['ours'])} | {r['unit']} | {_fmt(r['criterion'])} | {'yes' if r['pass'] else 'NO'} |")
        lines += ["", "### Figures", ""]
        for r in later:
            if r.get("figure"):
                verdict = "pass" if r["pass"] else "NOT reproduced"
                lines += [f"#### {r['id']}", "", f"Thesis: {r['thesis_text']}", "", f"Ours: {_fmt(r['ours'])} {r['unit']} — {verdict}.", "", f"![{r['id']}]({r['figure']})", ""]
    lines += ["## Corrections to the printed equations", "", "| eq. | printed | corrected | how we know |", "| --- | --- | --- | --- |"]
    for c in list(CORRECTIONS) + list(DYNAMICS_CORRECTIONS):
        lines.append(f"| {c['eq']} | {c['printed']} | {c['corrected']} | {c['how']} |")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return results
