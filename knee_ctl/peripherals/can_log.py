"""The run's CAN log: every handpiece frame on the bus, both directions, with python-can's own writer.

The recorder listens on a bus object of its own on the same channel (a second socket on
socketcan, another member of the group on udp_multicast, another node on virtual), so it
sees the frames in bus order with the bus's timestamps, the host's own frames included.
Frames the DBC says the host sends are written as Tx, the devices' as Rx. The file,
``can.asc`` in the run folder, opens in Vector tools and replays with ``python -m can.player``.
Without a folder it writes no file and only hands each frame on (``on_frame``): a recorded run's
``can.asc`` is derived from its run.mcap at the end (``knee_ctl.run_folder.derived``).
It is drained when the caller says (``poll`` each handpiece step): no thread, no hidden clock.
Given the step's time, every frame drained is stamped with it, so a lockstep run's log is a
function of the scenario and the seed (only the header's date is the wall clock's).
Adapters that allow a single handle per channel need the host's bus instead (not done here).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import TracebackType

import can

from knee_ctl.peripherals import frames
from knee_ctl.peripherals.bus import drain

CAN_LOG_NAME = "can.asc"


class CanLogWriter:
    """Writes every frame seen on ``bus`` to ``run_dir/name`` (format by suffix: .asc, .blf, ...);
    with `run_dir` None, no file: the frames only go to `on_frame`."""

    def __init__(self, bus: can.BusABC, run_dir: str | Path | None, name: str = CAN_LOG_NAME, on_frame: Callable[[can.Message], None] | None = None) -> None:
        self.bus = bus
        #: Given every frame as it is written (the run's recording takes them from here).
        self.on_frame = on_frame
        self.path = Path(run_dir) / name if run_dir is not None else None
        self._writer: can.io.generic.MessageWriter | None = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = can.Logger(self.path)
        self._host_ids = frames.sent_by(frames.HOST_NODE)
        self.frames = 0

    def poll(self, now_s: float | None = None, max_frames: int = 10000) -> int:
        """Write the frames received so far, stamped `now_s` (s) when given; returns how many."""
        batch = drain(self.bus, max_frames)
        for msg in batch:
            if now_s is not None:
                msg.timestamp = now_s
            msg.is_rx = not (msg.arbitration_id in self._host_ids and not msg.is_extended_id)
            msg.channel = None  # one bus: the log's channel 1
            if self._writer is not None:
                self._writer.on_message_received(msg)
            if self.on_frame is not None:
                self.on_frame(msg)
        self.frames += len(batch)
        return len(batch)

    def close(self, now_s: float | None = None) -> None:
        """Write what is left and close the file (the bus stays the caller's to shut down)."""
        while self.poll(now_s):
            pass
        if self._writer is not None:
            self._writer.stop()

    def __enter__(self) -> CanLogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def read_can_log(path: str | Path) -> list[can.Message]:
    """Every frame in a log written by CanLogWriter, in order (timestamps relative to the first)."""
    with can.LogReader(path) as reader:
        return list(reader)
