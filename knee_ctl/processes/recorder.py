"""The recorder process (``python -m knee_ctl.processes.recorder``): the run's ``run.mcap``,
written as the run goes; and, as a second process of its own (``--foxglove-port`` without
``--out``), the Foxglove viewer: the same channels served live, writing nothing, so that no
number of clients can slow or starve the file.

A reader of the run like the live view: it drains the target's telemetry (every tick), the
host's cycles (every one: the ``cycle`` service keeps a few for readers), the handpiece's
samples, the commands as sent (their gains), and the frames the handpiece process saw on the CAN bus (``can``: a python-can bus
such as ``virtual`` allows one process only, so the handpiece process publishes them), and the
drawings sent to the host (``constraint``: the scene draws the one a swap put in force), and
hands them to ``knee_ctl.recording.writer.Recording``. The epoch time of the target's tick 0 is
taken once, from the wall clock at the first state read right after a wake-up; every log
time follows from a sample's target time. Its WebSocket server (127.0.0.1) shares no process
with the control cycle. It prints ``{"live": URL}`` when serving, ``{"ready": ...}``, and a
final ``{"recorder": counts}``; it ends when the target's final tick is recorded, when the
target falls silent, or on SIGINT/SIGTERM, and always closes the file. Exit codes: 0 done,
3 shared-memory failure, 7 the Foxglove server could not start.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from foxglove.messages import LogLevel

from knee_ctl import _native
from knee_ctl.config.load import encode_json
from knee_ctl.config.scenario import Resolved
from knee_ctl.control.drawn import DrawError, drawn_volume
from knee_ctl.processes import role
from knee_ctl.processes.stop import Stop
from knee_ctl.recording.writer import FILE_NAME, Recording
from knee_ctl.wire.messages import COL, StateView

RESULT = _native.DRAWN_RESULTS

#: The longest wait for the target's wake-up in one turn, s.
TURN_S = 0.05
#: The recorder's niceness: behind the handpiece, ahead of the live view's pages.
RECORDER_NICE = 5
#: The Foxglove viewer's (the same loop serving the channels, writing nothing): behind the recorder.
VIEWER_NICE = 10
#: After a wake-up the recorder waits this long before its work, so that it does not run in
#: the moment the host computes its cycle (p99 about 0.25 ms here): on a VM whose CPUs share a
#: core, work on the other CPU slows the host's.
AFTER_WAKE_S = 0.0008
#: Without any telemetry for this long after the first, the target is gone.
TARGET_LOST_S = 5.0


class DrawnInForce:
    """The drawings sent to the host (the ``constraint`` service), and the one each of the
    host's swaps put in force: the recorder rebuilds it as the host did (``drawn_volume``) for
    the scene."""

    KEEP = 16  # drawings kept by seq: the host answers one within a cycle or two

    def __init__(self, rec: Recording):
        self.rec = rec
        self.drawings: dict[int, np.ndarray] = {}
        self.swaps = 0

    def take(self, reader: _native.ReaderPort) -> None:
        while (d := reader.take_drawing()) is not None:
            self.drawings[d[0]] = d[1]
            for seq in sorted(self.drawings)[: -self.KEEP]:
                del self.drawings[seq]

    def cycle(self, swaps: int, drawn_seq: int, drawn_result: int, time_s: float) -> None:
        if swaps > self.swaps and drawn_result == RESULT["IN_FORCE"]:
            points = self.drawings.get(drawn_seq)
            if points is None:
                self.rec.log(
                    self.rec.log_time_ns(time_s), LogLevel.Warning, f"drawn constraint {drawn_seq} in force, but its drawing never reached the recorder: the scene keeps the old one", "recorder"
                )
            else:
                try:
                    self.rec.constraint_swapped(time_s, drawn_volume(points, self.rec.constraint), drawn_seq)
                except DrawError as e:  # the host built it, so this is not expected; the recording goes on
                    self.rec.log(self.rec.log_time_ns(time_s), LogLevel.Warning, f"drawn constraint {drawn_seq}: {e}", "recorder")
        self.swaps = max(self.swaps, swaps)


def _open_reader(prefix: str) -> _native.ReaderPort:
    """The recorder's ends, with the drawings when the service admits it (one such reader)."""
    try:
        return _native.ReaderPort(prefix, "knee-recorder", drawings=True)
    except _native.DpmError:
        return _native.ReaderPort(prefix, "knee-recorder")


def run_recorder(resolved: Resolved, prefix: str, out: Path | None, port: int | None) -> dict[str, object]:
    """`out` None: the Foxglove viewer's process (serves `port`, writes nothing)."""
    reader = _open_reader(prefix)
    try:
        rec = Recording(None if out is None else out / FILE_NAME, resolved, "run", port=port)
    except RuntimeError as e:  # the SDK's server: a port taken
        raise RecorderError(f"Foxglove server on 127.0.0.1:{port}: {e}; give another with --port, or --port 0 for any free one") from None
    if rec.url:
        role.emit(live=rec.url)
    role.emit(ready=prefix)
    drawn = DrawnInForce(rec)
    final = False
    last_data = time.monotonic()
    try:
        while not (Stop.requested or final):
            woke = reader.wait(TURN_S)
            if rec.epoch_ns is None:
                row = reader.latest_state()
                if row is None or not woke:
                    continue
                now = time.time_ns()
                rec.anchor(now - round(StateView(row).time_s * 1e9), now)
            if woke:
                time.sleep(AFTER_WAKE_S)
            rows = reader.drain()
            # The handpiece's and the host's samples first: they are due before the ticks
            # that follow them, and a chunk closes after a block of ticks.
            _take_side(reader, rec, drawn)
            if len(rows):
                last_data = time.monotonic()
                rec.states(rows)
                final = bool(int(rows[-1, COL["flags"]]) & _native.STATE_FLAGS["FINAL"])
            elif time.monotonic() - last_data > TARGET_LOST_S:
                break
        if final:  # the host's last cycles may still be on their way
            time.sleep(TURN_S)
            _take_side(reader, rec, drawn)
    finally:
        rec.close(encode_json(resolved).encode())
    return {**rec.counts, "final": final, "telemetry_blocks_lost": reader.blocks_lost}


def _take_side(reader, rec: Recording, drawn: DrawnInForce) -> None:
    """Everything but the ticks since the last turn: the CAN frames, the newest handpiece
    sample, the drawings, the host's cycles and its commands."""
    for f in reader.drain_can():
        rec.can_frame(*f)
    hp = reader.latest_handpiece()
    if hp is not None:
        rec.handpiece(*hp)
    drawn.take(reader)  # before the cycles: a drawing reaches the host no later
    for c in reader.drain_cycles():
        _cycle(rec, drawn, c)
    rec.commands(reader.drain_commands())


def _cycle(rec: Recording, drawn: DrawnInForce, c: tuple) -> None:
    zone, cmd_seq, state_tick, time_s, distance_m, compute_s, swaps, rearm, drawn_seq, drawn_result = c
    rec.cycle(zone, cmd_seq, state_tick, time_s, distance_m, compute_s, swaps, rearm)
    drawn.cycle(swaps, drawn_seq, drawn_result, time_s)


class RecorderError(RuntimeError):
    """The recorder could not start its server."""


def main(argv: list[str] | None = None) -> int:
    ap = role.parser("knee_ctl.processes.recorder", __doc__)
    ap.add_argument("--out", type=Path, default=None, help="run folder (run.mcap is written there); without it, only --foxglove-port: the viewer's process")
    ap.add_argument("--foxglove-port", type=int, default=None, help="serve the channels to Foxglove on 127.0.0.1 at this port (0: any free one)")
    args = ap.parse_args(argv)
    from knee_ctl.log import configure

    configure("knee-ctl recorder")  # the level the command line chose, inherited
    if args.out is None and args.foxglove_port is None:
        ap.error("give --out (the recording), --foxglove-port (the viewer), or both")
    viewer = args.out is None
    # The viewer runs behind the recorder: a page's load must never slow the file's.
    resolved = role.start(args.config, "foxglove" if viewer else "recorder", VIEWER_NICE if viewer else RECORDER_NICE, args.config_sha256)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
    return role.finish(lambda: run_recorder(resolved, args.prefix, args.out, args.foxglove_port), "recorder", ((RecorderError, "recorder", 7),))


if __name__ == "__main__":
    sys.exit(main())
