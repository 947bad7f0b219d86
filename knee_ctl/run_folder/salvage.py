"""A summary for a run that ended without one (its host or its launcher was killed): built
from what its run.mcap holds up to the fault, and marked incomplete with the cause. The
launcher writes it when it survives; otherwise the next command on the folder does
(`knee-ctl report`, `export`, `plot`)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from knee_ctl.config.load import read_resolved
from knee_ctl.config.scenario import build_arm, build_constraint
from knee_ctl.recording.losses import Published, channels, recording_losses
from knee_ctl.run_folder.derived import derive_run_files
from knee_ctl.run_folder.write import HOST_TABLE, TELEMETRY_TABLE, summarize, write_atomically

#: What a run folder needs for a salvaged summary.
NEEDS = ("scenario.json", "run.mcap")


def _table(path: Path) -> np.ndarray:
    with np.load(path) as d:
        data: np.ndarray = d["data"]
        return data


def salvage_summary(out: Path, cause: str, extra: dict[str, Any] | None = None, published: Published | None = None) -> dict[str, Any]:
    """Writes `out`/summary.json from its run.mcap (the tables too), marked `complete: false`
    with `incomplete_cause` and `extra`'s fields; returns it. `published`: what the writers
    that lived said they sent (the recording's losses are exact for those, lower bounds for
    the rest). Raises OSError or ValueError when the folder has no recording to build it from."""
    missing = [f for f in NEEDS if not (out / f).is_file()]
    if missing:
        raise ValueError(f"{out}: no {' or '.join(missing)} to build a summary from")
    resolved = read_resolved(out / "scenario.json")
    derived = derive_run_files(out, resolved.peripherals.can != "none")
    tel, host = _table(out / TELEMETRY_TABLE), _table(out / HOST_TABLE)
    summary = summarize("run", resolved, tel, host, build_constraint(resolved), build_arm(resolved))
    summary["complete"] = False
    summary["incomplete_cause"] = cause
    summary.update(extra or {})
    losses = recording_losses(derived.seen, published or Published(), derived.complete, channels(resolved.peripherals.can != "none"))
    summary["derived"] = derived.summary() | {"recording_complete": losses["recording_complete"]}
    summary.update(losses)
    write_atomically(out / "summary.json", lambda tmp: tmp.write_text(json.dumps(summary, indent=2) + "\n"))
    return summary


def ensure_summary(out: Path) -> str | None:
    """For a command on a run folder: when it has a recording but no summary (its launcher was
    killed), writes one, marked incomplete; returns a one-line note of it, else None."""
    if (out / "summary.json").exists() or any(not (out / f).is_file() for f in NEEDS):
        return None
    cause = "the run's launcher ended without a summary (killed, or its disk was full); built afterwards from run.mcap up to its last whole chunk"
    try:
        salvage_summary(out, cause)
    except (OSError, ValueError) as e:
        return f"{out}: no summary, and none could be built from run.mcap ({e})"
    return f"{out}: the run had no summary; wrote one from run.mcap, marked incomplete"
