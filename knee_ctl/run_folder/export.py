"""``DIR/telemetry.csv`` and ``DIR/host_cycles.csv``: a run's tables for a spreadsheet.

One row per tick (per host cycle), one column per field, in the order of the .npz files. The
header names each column with its unit in brackets where it has one (``q0 [rad]``,
``effort0 [N*m]``; codes, counts and bit sets have none — see ``columns``); it is ASCII so
that any spreadsheet reads it. Whole-number columns are written as integers and the others
in Python's shortest form that reads back to the same float64, so nothing is lost.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from knee_ctl.run_folder.read import RunFolder
from knee_ctl.run_folder.write import write_atomically
from knee_ctl.wire.columns import HOST_COLUMN_DOCS, INTEGER_HOST_COLUMNS, INTEGER_STATE_COLUMNS, STATE_COLUMN_DOCS, unit


def header(columns: list[str], docs: dict[str, tuple[str, str]]) -> list[str]:
    """``name [unit]`` for each column with a unit, else ``name``; ASCII (N·m → N*m)."""
    out = []
    for c in columns:
        u = unit(c, docs).replace("·", "*")
        out.append(f"{c} [{u}]" if u else c)
    return out


def write_csv(path: Path, columns: list[str], data: np.ndarray, docs: dict[str, tuple[str, str]], integers: frozenset[str]) -> Path:
    """Writes one table; the file appears only once it is complete."""
    whole = [c in integers and bool(np.all(np.isfinite(data[:, j]))) for j, c in enumerate(columns)]
    cells = data.astype(object)
    for j, w in enumerate(whole):
        if w:
            cells[:, j] = data[:, j].astype(np.int64)

    def write(tmp: Path) -> None:
        with open(tmp, "w", encoding="ascii", newline="") as f:
            f.write(",".join(header(columns, docs)) + "\r\n")
            f.writelines(",".join(map(repr, row)) + "\r\n" for row in cells.tolist())

    return write_atomically(path, write)


def export_csv(run_dir: str | Path) -> list[Path]:
    """Writes telemetry.csv and host_cycles.csv into the run folder; returns their paths."""
    run = RunFolder.load(run_dir)
    return [
        write_csv(run.path / "telemetry.csv", run.columns, run.telemetry, STATE_COLUMN_DOCS, INTEGER_STATE_COLUMNS),
        write_csv(run.path / "host_cycles.csv", run.host_columns, run.host, HOST_COLUMN_DOCS, INTEGER_HOST_COLUMNS),
    ]
