"""The run folder's tables and CAN log, derived from its recording: ``run.mcap`` is the truth.

At the end of a recorded run (the real-time launcher, after the recorder has closed the file;
``knee-ctl sim``, after its recording is closed) the files beside run.mcap are written from it:

- ``telemetry.npz`` from ``/knee/state`` (every tick; ``STATE_COLUMNS``, exactly: JSON keeps
  every float64), for numpy users;
- ``host_cycles.npz`` from ``/knee/host_cycle`` (``HOST_COLUMNS``);
- ``can.asc`` from ``/can/frames`` with python-can's own ``ASCWriter``, for Vector tools and
  ``python -m can.player``.

Nothing else writes them in a recorded run, so they cannot disagree with the recording. Never
in the host's or the target's process: derivation reads and writes files.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np

from knee_ctl.peripherals.can_log import CAN_LOG_NAME
from knee_ctl.recording import channels as ch
from knee_ctl.recording.losses import Seen, seen_numbers
from knee_ctl.recording.mcap_reader import Recorded, host_table, read_recording, telemetry_table
from knee_ctl.recording.mcap_writer import FILE_NAME
from knee_ctl.run_folder.write import HOST_COLUMNS, HOST_TABLE, TELEMETRY_TABLE, write_atomically
from knee_ctl.wire.messages import COL, STATE, STATE_COLUMNS

#: What derivation reads of the recording (the scene and the rest are not decoded).
#: The commands and the handpiece's samples are read for their numbers (what was lost).
TOPICS = frozenset({ch.STATE_TOPIC, ch.CYCLE_TOPIC, ch.CAN_TOPIC, ch.COMMAND_TOPIC, ch.HANDPIECE_TOPIC})


@dataclass(frozen=True)
class Derived:
    """What was written: rows of each table and frames of the CAN log (None: the run had no CAN
    bus, so no can.asc), whether the recording reached its footer, and each channel's numbers
    as written (``losses.Seen``, by the summary's channel names)."""

    telemetry_rows: int
    host_cycles: int
    can_frames: int | None
    complete: bool
    seen: dict[str, Seen]

    def summary(self) -> dict[str, int | None]:
        """The summary's `derived`: what each table and the CAN log hold."""
        return {"telemetry_rows": self.telemetry_rows, "host_cycles": self.host_cycles, "can_frames": self.can_frames}


def can_messages(frames: list[dict[str, Any]]) -> list[can.Message]:
    """``/can/frames`` messages as python-can frames, as the handpiece's CAN log had them."""
    return [
        can.Message(
            timestamp=float(m["time_s"]), arbitration_id=int(m["arbitration_id"]), is_extended_id=bool(m["extended"]), is_rx=m["direction"] == "rx", data=bytes.fromhex(m["data_hex"]), channel=None
        )
        for m in frames
    ]


def write_can_log(path: Path, messages: list[can.Message]) -> None:
    def write(tmp: Path) -> None:
        writer = can.ASCWriter(tmp)
        try:
            for msg in messages:
                writer.on_message_received(msg)
        finally:
            writer.stop()

    write_atomically(path, write)


def write_table(path: Path, columns: list[str], data: np.ndarray) -> None:
    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:  # a file object: np.savez would add ".npz" to the name
            np.savez_compressed(f, columns=np.array(columns), data=data)

    write_atomically(path, write)


def derive_run_files(run_dir: str | Path, can_log: bool) -> Derived:
    """Writes telemetry.npz, host_cycles.npz and, with `can_log` (the run had a CAN bus),
    can.asc into `run_dir` from its run.mcap; returns what they hold."""
    run_dir = Path(run_dir)
    rec, tel, host = _read(run_dir)
    write_table(run_dir / TELEMETRY_TABLE, STATE_COLUMNS, tel)
    write_table(run_dir / HOST_TABLE, HOST_COLUMNS, host)
    frames: int | None = None
    if can_log:
        messages = can_messages(rec.messages(ch.CAN_TOPIC))
        write_can_log(run_dir / CAN_LOG_NAME, messages)
        frames = len(messages)
    return Derived(len(tel), len(host), frames, rec.complete, _seen(rec, tel))


def _read(run_dir: Path) -> tuple[Recorded, np.ndarray, np.ndarray]:
    rec = read_recording(run_dir / FILE_NAME, topics=TOPICS)
    return rec, telemetry_table(rec.messages(ch.STATE_TOPIC)), host_table(rec.messages(ch.CYCLE_TOPIC))


def run_tables(run_dir: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """The run's telemetry and host cycles: the derived tables, else (they could not be
    written: a full disk) the same tables read from run.mcap."""
    run_dir = Path(run_dir)
    if (run_dir / TELEMETRY_TABLE).is_file() and (run_dir / HOST_TABLE).is_file():
        with np.load(run_dir / TELEMETRY_TABLE) as t, np.load(run_dir / HOST_TABLE) as h:
            return t["data"], h["data"]
    _, tel, host = _read(run_dir)
    return tel, host


def recording_seen(run_dir: str | Path) -> tuple[dict[str, Seen], bool]:
    """Each channel's numbers in `run_dir`'s run.mcap and whether it reached its footer,
    writing nothing (for a folder whose tables could not be written: a full disk)."""
    rec, tel, _ = _read(Path(run_dir))
    return _seen(rec, tel), rec.complete


def _seen(rec: Recorded, tel: np.ndarray) -> dict[str, Seen]:
    """Each channel's numbers as written; the target skips a tick number at each overrun."""
    ticks = tel[:, COL["tick"]]
    skipped = int(tel[-1, COL["overruns"]] - tel[0, COL["overruns"]]) if len(tel) else 0
    state = seen_numbers(ticks, skipped)
    if len(tel) and int(tel[-1, COL["flags"]]) & STATE["FINAL"]:
        state = Seen(state.recorded, state.holes, state.last, ended=True)
    return {
        "state": state,
        "host_cycle": seen_numbers([m["cmd_seq"] for m in rec.messages(ch.CYCLE_TOPIC)]),
        "command": seen_numbers([m["seq"] for m in rec.messages(ch.COMMAND_TOPIC)]),
        "can": seen_numbers([m["seq"] for m in rec.messages(ch.CAN_TOPIC)]),
        "handpiece": seen_numbers([m["seq"] for m in rec.messages(ch.HANDPIECE_TOPIC)]),
    }
