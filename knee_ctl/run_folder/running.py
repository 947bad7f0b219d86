"""The real-time host's running figures: what its summary needs of every tick and every host
cycle, kept in memory that does not grow with the run.

The host does not keep the run's telemetry (an hour of it is about 2 GB): the recorder writes
every tick to run.mcap, and the figures that measure each tick against the constraint, and the
exact percentiles, are computed at the end from the tables derived from it (the launcher's
``measured_summary``). What the host counts here is exact, and is the host's own word where the
recording may have lost samples (a full disk): the ticks it received, the span and gaps of
their numbers, the safe-state entries, the commands in force, the host cycles and those missed.
The percentiles here come from fixed 1 µs histograms; they stand in only for a run without a
recording (the recorder's cost benchmark).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from knee_ctl.wire.messages import COL, SAFE_CAUSES

#: Histogram range, µs (1 µs bins; longer values fall in the last bin, the maximum stays exact).
HISTOGRAM_US = 20_000
#: At most this many safe-state entries are listed (each one is an event, not a tick; a run
#: that enters the safe state more often says how many it left out).
SAFE_ENTRIES_MAX = 1000


def rss_mb() -> float | None:
    """This process's resident set (VmRSS), MB; None where /proc has none."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


class _Histogram:
    """Percentiles over 1 µs bins (nearest rank), count and exact maximum, in fixed memory."""

    def __init__(self) -> None:
        # Written whole now (np.zeros' pages would be touched, so resident, as bins fill).
        self.counts = np.full(HISTOGRAM_US + 1, 0, dtype=np.int64)
        self.max_s = -np.inf

    def add(self, x_s: np.ndarray) -> None:
        if len(x_s):
            np.add.at(self.counts, np.clip((x_s * 1e6).astype(np.int64), 0, HISTOGRAM_US), 1)
            self.max_s = max(self.max_s, float(np.max(x_s)))

    def add_one(self, x_s: float) -> None:
        self.counts[min(max(int(x_s * 1e6), 0), HISTOGRAM_US)] += 1
        self.max_s = max(self.max_s, x_s)

    def percentiles_us(self) -> dict[str, float]:
        n = int(self.counts.sum())
        if n == 0:
            return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
        cum = np.cumsum(self.counts)
        # The bin's middle: within 0.5 µs of the exact percentile.
        p = [float(np.searchsorted(cum, q * n, side="left")) + 0.5 for q in (0.5, 0.99)]
        return {"p50": round(p[0], 2), "p99": round(p[1], 2), "max": round(self.max_s * 1e6, 2)}


class Running:
    """Fed with each drained block of telemetry rows (`ticks`) and each host cycle (`cycle`);
    `figures` gives the summary's exact counts, `approximate` the histograms' percentiles."""

    def __init__(self, ticks_per_host: int, ts2_s: float) -> None:
        self.k = ticks_per_host
        self.ts2_s = ts2_s
        self.n = 0
        self.first: np.ndarray | None = None
        self.last: np.ndarray | None = None
        self.safe_entries: list[dict[str, Any]] = []
        self.safe_entries_left_out = 0
        self.seq_max = 0.0
        self.seqs_in_force = 0
        self.host_cycles = 0
        self.missed = 0
        self.last_state_tick: int | None = None
        self.lateness = _Histogram()
        self.tick_compute = _Histogram()
        self.host_compute = _Histogram()

    def ticks(self, rows: np.ndarray) -> None:
        if not len(rows):
            return
        if self.first is None:
            self.first = rows[0].copy()
            self.tick_compute.add(rows[1:, COL["compute_s"]])  # the first tick's is start-up's
        else:
            self.tick_compute.add(rows[:, COL["compute_s"]])
        prev = self.last if self.last is not None else rows[0]
        entries = np.concatenate(([prev[COL["safe_entries"]]], rows[:, COL["safe_entries"]]))
        for i in np.nonzero(np.diff(entries) > 0)[0]:
            if len(self.safe_entries) >= SAFE_ENTRIES_MAX:
                self.safe_entries_left_out += 1
                continue
            r = rows[i]
            self.safe_entries.append({"tick": int(r[COL["tick"]]), "time_s": round(float(r[COL["time_s"]]), 6), "cause": SAFE_CAUSES[int(r[COL["safe_cause"]])]})
        # The target takes only newer commands, so the seq in force never goes back: each new
        # maximum is one more command in force.
        seqs = rows[:, COL["cmd_seq"]]
        rises = np.maximum.accumulate(np.concatenate(([self.seq_max], seqs)))
        self.seqs_in_force += int(np.count_nonzero((np.diff(rises) > 0) & (rises[1:] > 0)))
        self.seq_max = float(rises[-1])
        self.lateness.add(rows[:, COL["lateness_s"]])
        self.n += len(rows)
        self.last = rows[-1].copy()

    def cycle(self, state_tick: int, compute_s: float) -> None:
        self.host_cycles += 1
        if self.last_state_tick is not None:
            self.missed += max(round((state_tick - self.last_state_tick) / self.k) - 1, 0)
        self.last_state_tick = state_tick
        self.host_compute.add_one(compute_s)

    def figures(self) -> dict[str, Any]:
        """The summary's fields that count ticks and cycles, as ``summarize`` gives them."""
        out: dict[str, Any] = {"ticks": self.n, "host_cycles": self.host_cycles, "missed_host_cycles": int(self.missed), "safe_state_entries": list(self.safe_entries)}
        if self.safe_entries_left_out:
            out["safe_state_entries_left_out"] = self.safe_entries_left_out
        if self.first is None or self.last is None:
            return out | {"duration_s": 0.0, "overruns": 0, "telemetry_gaps": 0, "commands_accepted": 0, "commands_rejected": 0, "commands_in_force": 0}
        first, last = self.first, self.last
        span = int(last[COL["tick"]] - first[COL["tick"]]) + 1
        return out | {
            "duration_s": round(float(last[COL["tick"]] - first[COL["tick"]]) * self.ts2_s, 6),
            "overruns": int(last[COL["overruns"]]),
            "telemetry_gaps": int(span - self.n - int(last[COL["overruns"]] - first[COL["overruns"]])),
            "commands_accepted": int(last[COL["commands_accepted"]]),
            "commands_rejected": int(last[COL["commands_rejected"]]),
            "commands_in_force": self.seqs_in_force,
        }

    def approximate(self) -> dict[str, Any]:
        """The percentiles of a run without a recording (1 µs bins; the maxima exact)."""
        return {"tick_lateness_us": self.lateness.percentiles_us(), "tick_compute_us": self.tick_compute.percentiles_us(), "host_compute_us": self.host_compute.percentiles_us()}
