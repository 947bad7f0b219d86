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


def export_cut_mesh(run_dir: str | Path, fmt: str = "ply") -> Path:
    """Writes the cut's surface, ``cut.ply`` (with the deviation from the plan per vertex) or
    ``cut.stl``, from the run folder's workpiece.npz, measured against the plan as the summary's
    ``cut`` is (scenario.json's constraint and cutter); returns its path."""
    from knee_ctl.config.resolved import MaterialCuttingConfig
    from knee_ctl.config.scenario import build_constraint
    from knee_ctl.run_folder.cut_mesh import cut_mesh, write_mesh
    from knee_ctl.run_folder.read import RunFolderError, _scenario
    from knee_ctl.run_folder.workpiece import FILE_NAME, plan_measure, read_workpiece

    path = Path(run_dir)
    if not (path / FILE_NAME).is_file():
        raise RunFolderError(f'{path}: has no {FILE_NAME} (only a run with [cutting] model = "material" keeps its workpiece)')
    if not (path / "scenario.json").is_file():
        raise RunFolderError(f"{path}: not a complete run folder, it has no scenario.json (knee-ctl run or knee-ctl sim writes one)")
    resolved = _scenario(path / "scenario.json")
    if not isinstance(resolved.cutting, MaterialCuttingConfig):
        raise RunFolderError(f"{path}: its scenario.json has no material cutting model, so its {FILE_NAME} has no plan to be measured against")
    try:
        initial, final, _ = read_workpiece(path / FILE_NAME)
    except (KeyError, ValueError) as e:
        raise RunFolderError(f"{path / FILE_NAME}: cannot be read as a workpiece ({e})") from None
    mesh, _ = cut_mesh(initial, final, *plan_measure(resolved, build_constraint(resolved)))
    return write_mesh(mesh, path / f"cut.{fmt}")
