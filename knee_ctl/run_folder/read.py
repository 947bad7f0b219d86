"""A finished run folder, read back (the layout is written by ``knee_ctl.run_folder.write``).

Every tool here starts from the folder alone, so a run made yesterday, on another machine or
by ``knee-ctl run`` as much as by ``knee-ctl sim`` can be exported, plotted and reported. The
folder is checked once, at the edge, with a message that names what is missing.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from knee_ctl.arm.kinematics import Arm
from knee_ctl.config import input_bounds as lim
from knee_ctl.config.errors import ScenarioError
from knee_ctl.config.resolved import Resolved
from knee_ctl.run_folder.write import HOST_COLUMNS

#: What every run folder has; the tools need nothing else, except as noted in ``load``.
REQUIRED = ("summary.json", "telemetry.npz")
#: The recording; a folder that has it is read from it (a killed run's folder may have nothing else).
RECORDING = "run.mcap"


class RunFolderError(ValueError):
    """The folder is missing, is not a run folder, or one of its files cannot be read."""


def check_run_folder(path: str | Path, also: tuple[str, ...] = ()) -> str | None:
    """None if `path` is a run folder with `also` in it too, else a one-line reason."""
    path = Path(path)
    if not path.exists():
        return f"{path}: no such folder"
    if not path.is_dir():
        return f"{path}: not a folder (give a run folder, such as runs/sim)"
    missing = [f for f in (*REQUIRED, *also) if not (path / f).is_file()]
    if missing:
        names = missing[0] if len(missing) == 1 else f"{', '.join(missing[:-1])} or {missing[-1]}"
        return f"{path}: not a complete run folder, it has no {names} (knee-ctl run or knee-ctl sim writes one)"
    return None


def check_npz(path: Path) -> None:
    """Each array's declared shape and type, read from its header before any data (a small
    file may declare, or inflate to, gigabytes)."""
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                with zf.open(info) as f:
                    version = np.lib.format.read_magic(f)
                    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                    shape, _, dtype = read(f)
                size = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
                if size > lim.RUN_TABLE_MAX_BYTES or info.file_size > lim.RUN_TABLE_MAX_BYTES + 4096:
                    raise RunFolderError(f"{path}: {info.filename} declares {size / lim.MIB:.0f} MiB, more than the {lim.RUN_TABLE_MAX_BYTES // lim.MIB} MiB a run's table may be")
                if info.filename == "columns.npy" and (len(shape) != 1 or shape[0] > lim.RUN_TABLE_MAX_COLUMNS):
                    raise RunFolderError(f"{path}: {shape} columns, more than the {lim.RUN_TABLE_MAX_COLUMNS} a run's table may have")
    except RunFolderError:
        raise
    except Exception as e:  # noqa: BLE001 (a damaged zip raises any of a dozen types: zlib, struct, zipfile, ...)
        raise RunFolderError(f"{path}: cannot be read as a knee-ctl table ({lim.one_line(str(e))})") from None


def _table(path: Path) -> tuple[list[str], np.ndarray]:
    check_npz(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            columns = [str(c) for c in z["columns"]]
            data = np.asarray(z["data"], dtype=float)
    except Exception as e:  # noqa: BLE001 (as above)
        raise RunFolderError(f"{path}: cannot be read as a knee-ctl table ({lim.one_line(str(e))})") from None
    if data.ndim != 2 or data.shape[1] != len(columns):
        raise RunFolderError(f"{path}: data of shape {data.shape} does not match its {len(columns)} columns")
    return columns, data


def _json(path: Path) -> dict[str, Any]:
    try:
        data = lim.read_bytes(path, lim.RUN_JSON_MAX_BYTES, "run file")
        lim.json_depth(data, lim.RUN_JSON_MAX_DEPTH, str(path))
        value = json.loads(data)
    except lim.InputError as e:
        raise RunFolderError(str(e)) from None
    except (OSError, ValueError, RecursionError) as e:
        raise RunFolderError(f"{path}: cannot be read as JSON ({lim.one_line(str(e))})") from None
    if not isinstance(value, dict):
        raise RunFolderError(f"{path}: expected a JSON object")
    return value


class _SafeEntry(msgspec.Struct):
    tick: int
    time_s: float
    cause: str


class _Summary(msgspec.Struct):
    """The keys of summary.json the tools read, with their types (others are kept as they are)."""

    mode: str
    strategy: str
    duration_s: float
    max_penetration_mm: float
    ts2_s: float | None = None
    mean_free_zone_speed_mm_s: float | None = None
    overruns: int | None = None
    commands_rejected: int | None = None
    layout_version: int | None = None
    safe_state_entries: list[_SafeEntry] | None = None


def _check_summary(summary: dict[str, Any], path: Path) -> None:
    try:
        msgspec.convert(summary, _Summary)
    except msgspec.ValidationError as e:
        raise RunFolderError(f"{path}: not a knee-ctl summary ({lim.one_line(str(e))})") from None


def _scenario(path: Path) -> Resolved:
    from knee_ctl.config.load import read_resolved

    try:
        return read_resolved(path)
    except ScenarioError as e:
        raise RunFolderError(str(e)) from None


@dataclass
class RunFolder:
    """The contents of a run folder; tables keep their own column names."""

    path: Path
    summary: dict[str, Any]
    columns: list[str]
    telemetry: np.ndarray
    host_columns: list[str]
    host: np.ndarray
    #: The resolved scenario (SI units), or None when the folder has no scenario.json.
    scenario: Resolved | None
    #: The tables come from run.mcap, the recording (else from the .npz files).
    recorded: bool = False
    #: A run that was killed: its recording ends at its last whole chunk, and summary.json
    #: (when it has none) holds only what the recording says.
    partial: bool = False

    @classmethod
    def load(cls, path: str | Path, need_scenario: bool = False) -> RunFolder:
        """Reads the folder. A missing host_cycles.npz reads as no host cycles; a missing
        scenario.json as None, unless `need_scenario` (kinematics and gains live there)."""
        path = Path(path)
        if (path / RECORDING).is_file() and path.is_dir():
            return cls._recorded(path, need_scenario)
        problem = check_run_folder(path, ("scenario.json",) if need_scenario else ())
        if problem:
            raise RunFolderError(problem)
        summary = _json(path / "summary.json")
        _check_summary(summary, path / "summary.json")
        columns, tel = _table(path / "telemetry.npz")
        if (path / "host_cycles.npz").is_file():
            host_columns, host = _table(path / "host_cycles.npz")
        else:
            host_columns, host = list(HOST_COLUMNS), np.zeros((0, len(HOST_COLUMNS)))
        scenario = _scenario(path / "scenario.json") if (path / "scenario.json").is_file() else None
        return cls(path, summary, columns, tel, host_columns, host, scenario)

    @classmethod
    def _recorded(cls, path: Path, need_scenario: bool) -> RunFolder:
        """The folder read from its recording, run.mcap: the truth of the run; the .npz files
        and CSVs are exports of it."""
        from knee_ctl.recording import channels
        from knee_ctl.recording.mcap_reader import host_table, read_recording, telemetry_table

        if need_scenario and not (path / "scenario.json").is_file():
            raise RunFolderError(f"{path}: not a complete run folder, it has no scenario.json (knee-ctl run or knee-ctl sim writes one)")
        try:
            rec = read_recording(path / RECORDING, topics={channels.STATE_TOPIC, channels.CYCLE_TOPIC})  # the tables' two; not the scene
            tel, host = telemetry_table(rec.messages(channels.STATE_TOPIC)), host_table(rec.messages(channels.CYCLE_TOPIC))
        except (OSError, KeyError, ValueError) as e:
            raise RunFolderError(f"{path / RECORDING}: cannot be read as a knee-ctl recording ({e})") from None
        partial = not rec.complete
        scenario = _scenario(path / "scenario.json") if (path / "scenario.json").is_file() else None
        if (path / "summary.json").is_file():
            summary = _json(path / "summary.json")
            _check_summary(summary, path / "summary.json")
            partial = partial or summary.get("complete") is False  # a summary built after a kill
        elif scenario is not None:  # the run's figures over what it recorded
            from knee_ctl.config.scenario import build_arm, build_constraint
            from knee_ctl.run_folder.write import summarize

            summary = summarize(rec.metadata.get("knee_ctl", {}).get("mode", "run"), scenario, tel, host, build_constraint(scenario), build_arm(scenario))
            partial = True
        else:
            meta = rec.metadata.get("knee_ctl", {})
            summary = {"mode": meta.get("mode", "?"), "strategy": meta.get("strategy", "?"), "ticks": len(tel), "host_cycles": len(host)}
            if "ts2_s" in meta:
                summary["ts2_s"] = float(meta["ts2_s"])
            partial = True
        if partial:
            summary = {**summary, "partial": True, "partial_note": f"the run was cut off: its recording ends at tick {int(tel[-1, 0]) if len(tel) else 0} ({rec.cut or 'no summary.json'})"}
        from knee_ctl.run_folder.write import HOST_COLUMNS
        from knee_ctl.wire.messages import STATE_COLUMNS

        return cls(path, summary, list(STATE_COLUMNS), tel, list(HOST_COLUMNS), host, scenario, recorded=True, partial=partial)

    def col(self, name: str) -> np.ndarray:
        """One telemetry column by name."""
        return self.telemetry[:, self._index(self.columns, name, "telemetry.npz")]

    def host_col(self, name: str) -> np.ndarray:
        """One host-cycle column by name."""
        return self.host[:, self._index(self.host_columns, name, "host_cycles.npz")]

    def cols(self, *names: str) -> np.ndarray:
        """Several telemetry columns, as an (n, len(names)) array."""
        return self.telemetry[:, [self._index(self.columns, n, "telemetry.npz") for n in names]]

    def _index(self, columns: list[str], name: str, file: str) -> int:
        try:
            return columns.index(name)
        except ValueError:
            raise RunFolderError(f"{self.path / file}: has no column {name!r} (layout version {self.summary.get('layout_version', '?')})") from None

    @property
    def ts2_s(self) -> float:
        """The inner period Ts2, s."""
        if self.summary.get("ts2_s") is not None:  # a number (the summary's schema); null: the scenario's
            return float(self.summary["ts2_s"])
        if self.scenario is not None:
            return self.scenario.rates.ts2_s
        raise RunFolderError(f"{self.path / 'summary.json'}: has no ts2_s")

    def arm(self) -> Arm | None:
        """The arm's kinematics from scenario.json's rig, or None without a scenario."""
        if self.scenario is None:
            return None
        return Arm(self.scenario.rig.arm.l1_m, self.scenario.rig.arm.l2_m)
