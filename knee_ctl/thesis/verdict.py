"""What a check claims and how it is judged, shared by every chapter's checks.

A check is one of three kinds (each entry of the report says which, with its tolerance and
where that tolerance comes from, fixed before the run):

- ``matches``: ours equals the thesis's figure within a tolerance derived from the known
  differences between the two models (or the printed figure's precision);
- ``direction``: the thesis's qualitative claim (more, less, later); the effect is a paired
  difference over seeds (same seed, same hand), reported with its 95 % interval; it passes
  when the interval excludes 0 on the thesis's side;
- ``beats``: ours is at most the thesis's figure; the entry says by how much.

A check that does not pass is a *known difference* only when the entry carries a cause that
the same run measured (the difference switched off, the thesis's result back); ``knee-ctl
reproduce --strict`` accepts those and nothing else.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from scipy import stats

Kind = Literal["matches", "direction", "beats"]
KINDS: tuple[Kind, ...] = ("matches", "direction", "beats")
#: The interval every direction check reports.
CONFIDENCE = 0.95


@dataclass(frozen=True)
class Effect:
    """measure(claim) − measure(baseline), seed by seed, and its two-sided 95 % t-interval."""

    seeds: tuple[int, ...]
    diffs: tuple[float, ...]

    @property
    def mean(self) -> float:
        return float(np.mean(self.diffs))

    @property
    def half_width(self) -> float:
        n = len(self.diffs)
        if n < 2:
            return float("inf")
        se = float(np.std(self.diffs, ddof=1) / np.sqrt(n))
        return float(stats.t.ppf(0.5 + CONFIDENCE / 2, n - 1)) * se

    @property
    def interval(self) -> tuple[float, float]:
        return (self.mean - self.half_width, self.mean + self.half_width)

    def below_zero(self) -> bool:
        """The claim's measure is smaller: the whole interval is below 0."""
        return self.interval[1] < 0.0

    def above_zero(self) -> bool:
        return self.interval[0] > 0.0

    def text(self, unit: str, n: int = 4) -> str:
        lo, hi = self.interval
        u = f" {unit}" if unit else ""
        return f"{self.mean:+.{n}f}{u} (95 % [{lo:+.{n}f}, {hi:+.{n}f}], {len(self.diffs)} paired seeds)"

    def record(self, n: int = 5) -> dict[str, Any]:
        lo, hi = self.interval
        return {"mean": round(self.mean, n), "ci95": [round(lo, n), round(hi, n)], "seeds": len(self.diffs)}


def effect(seeds: Sequence[int], measure_claim: Callable[[int], float], measure_baseline: Callable[[int], float]) -> Effect:
    return Effect(tuple(seeds), tuple(float(measure_claim(k) - measure_baseline(k)) for k in seeds))


def judge(entry: dict[str, Any], kind: Kind, tolerance: str, source: str, difference: dict[str, Any] | None = None) -> dict[str, Any]:
    """Adds the kind, the tolerance and its source, and the status to a check's entry.

    ``difference``: for a check that does not pass, its cause (``cause``), the run that shows
    it (``shown_by``) and whether that run showed it (``shown``, measured). Status: ``pass``,
    ``known difference`` (not passed, cause shown) or ``FAIL``.
    """
    assert kind in KINDS, kind
    entry.update(kind=kind, tolerance=tolerance, tolerance_source=source)
    if entry["pass"]:
        status = "pass"
    elif difference is not None and difference.get("shown"):
        status = "known difference"
    else:
        status = "FAIL"
    if difference is not None:
        entry["difference"] = difference
    entry["status"] = status
    return entry


def strict_ok(results: Sequence[dict[str, Any]]) -> bool:
    """Every check passes or is a known difference whose cause the run measured."""
    return all(r.get("status") in ("pass", "known difference") for r in results)
