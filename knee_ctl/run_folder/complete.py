"""The real-time run's summary completed at its end, in the launcher, from the run's tables.

The host's summary holds what only it can count, in bounded memory (``run_folder.running``);
every tick's measure against the constraint in force then (the penetration, the zones, the
boundary's slide), and the exact percentiles, need every tick, so they are computed here from
``telemetry.npz`` and ``host_cycles.npz`` (derived from run.mcap), with the same ``summarize``
as the lockstep's. Drawn constraints are rebuilt from ``live_constraints.json`` as the host
built them (each from its drawing and the one in force before it), and the XY plot is drawn.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from knee_ctl.config.scenario import Resolved, build_arm, build_constraint
from knee_ctl.constraint import Constraint
from knee_ctl.run_folder.write import measure, summarize, write_atomically
from knee_ctl.wire.messages import LAYOUT_VERSION

#: The host's percentiles from its histograms, for a run without a recording.
APPROXIMATE = "host_approximate"


def _swaps(out: Path, initial: Constraint) -> list[tuple[float, Constraint]]:
    """The drawn constraints the host swapped in, as (target time s, constraint)."""
    path = out / "live_constraints.json"
    if not path.is_file():
        return []
    import numpy as np

    from knee_ctl.control.drawn import drawn_volume

    swaps: list[tuple[float, Constraint]] = []
    current = initial
    for d in json.loads(path.read_text()):
        current = drawn_volume(np.asarray(d["points_m"], dtype=float), current)
        swaps.append((float(d["time_s"]), current))
    return swaps


def complete_summary(out: Path, resolved: Resolved, host: dict[str, Any], recorded: bool) -> dict[str, Any]:
    """The summary: `host`'s fields over ``summarize``'s from the run's tables, and xy.png
    (`recorded` False: no tables, the host's approximate percentiles instead, no plot)."""
    host = dict(host)
    approximate = host.pop(APPROXIMATE, None) or {}
    if not recorded:
        rates = resolved.rates
        base = {"mode": "run", "strategy": resolved.strategy.name, "ts1_s": rates.ts1_s, "ts2_s": rates.ts2_s, "seed": resolved.seed, "layout_version": LAYOUT_VERSION}
        return base | approximate | host | {"measured": "no recording: the percentiles are the host's, over 1 µs bins; nothing was measured against the constraint"}
    from knee_ctl.run_folder.derived import run_tables
    from knee_ctl.run_folder.trace_plot import plot_xy

    tel, cycles = run_tables(out)
    initial, arm = build_constraint(resolved), build_arm(resolved)
    swaps = _swaps(out, initial)
    m = measure(tel, initial, arm, swaps)
    # The host's counts are its own word (a recording may have lost samples; they agree when it has not).
    summary = summarize("run", resolved, tel, cycles, initial, arm, measured=m) | host
    last = swaps[-1][1] if swaps else initial
    try:
        write_atomically(out / "xy.png", lambda tmp: plot_xy(tmp, tel, last, arm, summary, m.penetration_m))
    except OSError as e:  # a full disk: the summary still says so
        summary["write_error"] = f"{out}: {e.strerror or e} (xy.png)"
    return summary
