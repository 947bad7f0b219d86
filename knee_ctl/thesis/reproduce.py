"""``knee-ctl reproduce``: run the reproductions and write DIR/report.json and DIR/report.md
(with one PNG per chapter 6–7 figure)."""

from __future__ import annotations

import inspect
import json
import time
from collections.abc import Callable
from pathlib import Path

from knee_ctl.arm.dynamics import CORRECTIONS as DYNAMICS_CORRECTIONS
from knee_ctl.thesis import check_appendix_b as appendix_b
from knee_ctl.thesis import check_chapter4 as chapter4
from knee_ctl.thesis import check_chapter6 as chapter6
from knee_ctl.thesis import check_chapter7 as chapter7
from knee_ctl.thesis import check_cuts as cuts
from knee_ctl.thesis import convergence
from knee_ctl.thesis.closed_form import CORRECTIONS
from knee_ctl.thesis.verdict import strict_ok

#: "cuts": 7.5–7.6's cuts with the material model (check_cuts.py).
CHAPTERS = ("chapter4", "chapter6", "chapter7", "cuts", "appendixB")


def all_checks(chapters: tuple[str, ...] = CHAPTERS) -> list[tuple[str, str, Callable]]:
    """(chapter, id, function) for every check, in report order."""
    out = []
    for name, mod in (("chapter4", chapter4), ("chapter6", chapter6), ("chapter7", chapter7), ("cuts", cuts), ("appendixB", appendix_b)):
        if name in chapters:
            out += [(name, cid, f) for cid, f in mod.checks()]
    return out


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v).replace("|", "\\|")


def _status(r: dict) -> str:
    return {"pass": "pass", "known difference": "**known difference**"}.get(r["status"], "**FAIL**")


#: Seeds of the direction checks in a quick report (the tests of the report's form); a full
#: report uses each check's own (8 or 32).
QUICK_SEEDS = (1, 2, 3, 4)


def run(out: Path, progress: Callable[[str], None] | None = None, chapters: tuple[str, ...] = CHAPTERS, quick: bool = False) -> list[dict]:
    from knee_ctl.thesis.figures import plotter

    out.mkdir(parents=True, exist_ok=True)
    plot = plotter(out)
    results = []
    for chapter, cid, check in all_checks(chapters):
        if progress:
            progress(cid)
        params = inspect.signature(check).parameters
        kwargs: dict = {"seeds": QUICK_SEEDS} if quick and "seeds" in params else {}
        if quick and "quick" in params:  # a check with a smaller case of its own
            kwargs["quick"] = True
        start = time.perf_counter()
        got = check() if chapter == "chapter4" else check(plot, **kwargs)
        # Wall time, with the runs shared with earlier checks already cached.
        runtime = round(time.perf_counter() - start, 2)
        for r in got if isinstance(got, list) else [got]:  # a check may judge several cases
            r["runtime_s"] = runtime
            if quick:
                r["quick"] = True
            r["chapter"] = chapter
            results.append(r)
    (out / "report.json").write_text(json.dumps(results, indent=1, ensure_ascii=False) + "\n")
    counts = {k: sum(r["status"] == k for r in results) for k in ("pass", "known difference", "FAIL")}
    lines = [
        "# knee-ctl reproduction report",
        "",
        f"{len(results)} checks: {counts['pass']} pass, {counts['known difference']} known differences (cause measured), {counts['FAIL']} fail. "
        f"`knee-ctl reproduce --strict` {'exits 0' if strict_ok(results) else 'exits 1'}.",
        "",
        "Each check is one kind: *matches* (within a tolerance fixed before the run, from the models' known differences",
        "or the printed figure's precision), *direction* (the thesis's qualitative claim: a paired effect over seeds, same",
        "seed and hand in both, whose 95 % interval must exclude 0 on the thesis's side) or *beats* (ours at most the",
        "thesis's figure). A check that does not pass is a *known difference* only when the same run switched its",
        "cause off and got the thesis's result back.",
        "",
    ]
    ch4 = [r for r in results if r["chapter"] == "chapter4"]
    if ch4:
        lines += [
            "## Chapter 4",
            "",
            "Chapter 4's closed forms (knee_ctl/thesis/closed_form.py, the printed equation corrected where the",
            "print is wrong; a formula derived here in a row of its own) against the lockstep simulation of the",
            "one-link rig (the target's law, emulation and plant; ideal I/O, no Coulomb friction, Δt = 2 ms), each in",
            "the case its derivation assumes. The transient results are run at Ts2 = 200, 100, 50 and 25 µs: *ours*",
            "is the value extrapolated to Ts2 → 0 with the measured order, *error* its distance from the formula.",
            "",
            "| id | check | thesis (formula) | ours (lockstep) | unit | error | error at 200/100/50/25 µs | order | kind | tolerance | tolerance from | status |",
            "| --- | --- | ---: | ---: | --- | ---: | --- | ---: | --- | --- | --- | --- |",
        ]
        for r in ch4:
            err = "—" if r["rel_error"] is None else f"{100 * r['rel_error']:.3f} %"
            steps = "/".join(f"{100 * e:.3g} %" for e in r["errors"]) if "errors" in r else "—"
            order = "—" if r.get("order") is None else f"{r['order']:.3f}"
            row = (r["id"], r["what"], r["thesis"], r["ours"], r["unit"], err, steps, order, r["kind"], r["tolerance"], r["tolerance_source"])
            lines.append("| " + " | ".join(_fmt(c) for c in row) + f" | {_status(r)} |")
        converging = [r for r in ch4 if "errors" in r]
        if converging:
            name = convergence.plot(converging, out / "chapter4_convergence.png")
            lines += ["", f"![chapter 4 convergence]({name})"]
        lines.append("")
    later = [r for r in results if r["chapter"] != "chapter4"]
    if later:
        lines += [
            "## Chapters 6 and 7, and Appendix B",
            "",
            "The two-link arm of Table 6.1 (the shipped rig: Coulomb friction 0.38 N·m and stiction 0.45 N·m per joint,",
            "encoders, DAC, force sensor with noise) in lockstep with the host's interpreter, on the circle of 6.2",
            "(5/10 mm) or 7.3 (10/20 mm), or chapter 7's rectangle, tibial contour, cone and dome (their sizes, only drawn",
            "in the thesis, stated in check_chapter7.py), with the eq. 6.17 hand, from θ1 = 0, θ2 = 90°; Ts1 = 5 ms, Ts2 = 1 ms unless",
            "the figure changes them. Gains: knee_ctl/thesis/two_link.py and chapter6.py (thesis units converted",
            "at the edge; where only a figure gives a profile, our choice is stated there). Nothing is tuned to a",
            "printed figure: a check that does not reproduce the thesis says NO and the criterion column says why.",
            "Direction checks pair seeds (32 for the effects small beside the hand's random push: Figs. 6.5, 6.6, 6.9,",
            "6.16, 6.17; 111 fresh ones, sized from a 32-seed pilot, for Fig. 6.8; 8 for the large ones). Bounds (beats) hold",
            "on each of 8 seeds. The figures show seed 1.",
            "",
            "| id | check | thesis | ours | unit | criterion | kind | tolerance | tolerance from | status |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for r in later:
            cells = (r["id"], r["what"], r["thesis"], r["ours"], r["unit"], r["criterion"], r["kind"], r["tolerance"], r["tolerance_source"])
            lines.append("| " + " | ".join(_fmt(c) for c in cells) + f" | {_status(r)} |")
        lines += ["", "### Figures", ""]
        for r in later:
            if r.get("figure"):
                verdict = {"pass": "pass", "known difference": "known difference"}.get(r["status"], "NOT reproduced")
                lines += [f"#### {r['id']}", "", f"Thesis: {r['thesis_text']}", "", f"Ours: {_fmt(r['ours'])} {r['unit']} — {verdict}.", "", f"![{r['id']}]({r['figure']})", ""]
    known = [r for r in results if "difference" in r]
    if known:
        lines += ["## Differences and their causes", "", "| id | status | cause | shown by (measured) |", "| --- | --- | --- | --- |"]
        for r in known:
            d = r["difference"]
            lines.append(f"| {r['id']} | {r['status']} | {_fmt(d['cause'])} | {_fmt(d['shown_by'])} ({'shown' if d['shown'] else 'NOT shown'}) |")
        lines.append("")
    lines += ["## Corrections to the printed equations", "", "| eq. | printed | corrected | how we know |", "| --- | --- | --- | --- |"]
    for c in list(CORRECTIONS) + list(DYNAMICS_CORRECTIONS):
        lines.append(f"| {c['eq']} | {c['printed']} | {c['corrected']} | {c['how']} |")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return results
