"""The recorder process (``python -m knee_ctl.processes.recorder``): the run's ``run.mcap``,
written as the run goes; and, as a second process of its own (``--foxglove-port`` without
``--out``), the Foxglove viewer: the same channels served live, writing nothing, so that no
number of clients can slow or starve the file.

A reader of the run like the live view: it drains the target's telemetry (every tick), the
host's cycles (every one: the ``cycle`` service keeps a few for readers), the handpiece's
samples, the commands as sent (their gains), and the frames the handpiece process saw on the CAN bus (``can``: a python-can bus
such as ``virtual`` allows one process only, so the handpiece process publishes them), the
drawings sent to the host (``constraint``: the scene draws the one a swap put in force), and,
with the material model's workpiece, its changed blocks (``workpiece``: the target sends them
at 5 Hz between its ticks; the bone on ``/scene/bone`` re-meshed where they changed), and
hands them to ``knee_ctl.recording.mcap_writer.Recording``. The epoch time of the target's tick 0 is
taken once, from the wall clock at the first state read right after a wake-up; every log
time follows from a sample's target time. Its WebSocket server (127.0.0.1) shares no process
with the control cycle. It prints ``{"live": URL}`` when serving, ``{"ready": ...}``, and a
final ``{"recorder": counts}``; it ends when the target's final tick is recorded, when the
target falls silent, or on SIGINT/SIGTERM, and always closes the file. When the file's disk
has less than ``DISK_RESERVE_BYTES`` left (another process filled it), it stops writing and
closes the file while there is room for its footer and the run's end (the summary, the
tables), counts in hand; a write that failed all the same leaves the file cut at its last whole
chunk, which the reader recovers. Exit codes: 0 done, 3 shared-memory failure, 7 the
Foxglove server could not start, 8 the recording stopped: its disk filled or a write failed.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from foxglove.messages import LogLevel

from knee_ctl import _native
from knee_ctl.config.resolved import encode_json
from knee_ctl.config.scenario import Resolved
from knee_ctl.control.drawn import DrawError, drawn_volume
from knee_ctl.processes import role
from knee_ctl.processes.stop import Stop
from knee_ctl.recording.bone import BlockFeed, BoneMesh
from knee_ctl.recording.gate import OriginGate
from knee_ctl.recording.mcap_writer import FILE_NAME, Recording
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
#: After the target's final state, the host's last cycles and its STOP commands (repeated until
#: it has seen that state) are taken until none comes for AFTER_FINAL_QUIET_S, at most AFTER_FINAL_S.
AFTER_FINAL_QUIET_S = 0.25
AFTER_FINAL_S = 2.0
#: Without any telemetry for this long after the first, the target is gone.
TARGET_LOST_S = 5.0
#: The recording stops when its disk has less than this left: the footer, the summary and the
#: tables derived at the end need a few MB (the run's start asked for far more: launcher.space_problem).
DISK_RESERVE_BYTES = 8_000_000
#: How often the disk's free space is looked at, s (a statvfs: a few µs).
DISK_CHECK_S = 0.1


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


def _bone_feed(resolved: Resolved) -> tuple[BlockFeed, BoneMesh] | None:
    """The material model's workpiece as the run starts, and its mesh, made before the run
    does (None for eq. 6.18): the rig's own voxelisation of the scenario's workpiece."""
    cutting_json = encode_json(resolved.cutting)
    if json.loads(cutting_json).get("model") != "material":
        return None
    w = _native.workpiece_initial(cutting_json)
    feed = BlockFeed(w["materials"], np.asarray(w["origin_m"]), float(w["voxel_m"]))
    mesh = BoneMesh(feed.materials, feed.origin_m, feed.voxel_m)
    # Its entities built now, stamped with the wall clock before the run (their log time is
    # the run's start): at the first state the recorder has the host's cycles to keep up with.
    mesh.entities(mesh.tiles(), time.time_ns())
    return feed, mesh


def _take_bone(reader: _native.ReaderPort, rec: Recording, feed: BlockFeed | None) -> int:
    """The workpiece's samples since the last turn; the scene's bone at each set's time.
    Returns how many samples came."""
    if feed is None or rec.bone is None:
        return 0
    samples = reader.drain_workpiece()
    for sample in samples:
        feed.apply(sample)
        # Each whole set at its own time, however late this turn: the scene's 5 Hz is the target's.
        if feed.due():
            rec.bone_now(feed.time_s, feed.materials)
            feed.pending = False
    return len(samples)


def run_recorder(resolved: Resolved, prefix: str, out: Path | None, port: int | None, any_if_taken: bool = False) -> dict[str, object]:
    """`out` None: the Foxglove viewer's process (serves `port`, writes nothing). `any_if_taken`:
    a `port` another process holds (a second run, the default port) gives way to any free one."""
    reader = _open_reader(prefix)
    # The SDK's server on a free loopback port, behind the gate on `port` (Origin, Host, a place
    # for a viewer however many hold the streams).
    rec = Recording(None if out is None else out / FILE_NAME, resolved, "run", port=None if port is None else 0)
    gate, note = None, None
    if port is not None and rec.server is not None:
        try:
            gate = OriginGate(rec.server.port, port)
        except OSError as e:  # a port taken
            if not (any_if_taken and port):
                rec.close()
                raise RecorderError(f"Foxglove server on 127.0.0.1:{port}: {e.strerror or e}; give another with --port, or --port 0 for any free one") from None
            gate = OriginGate(rec.server.port, 0)
            note = f"Foxglove's port {port} is taken (another run?); this run's is {gate.port}"
        role.emit(live=gate.url, **({"note": note} if note else {}))
    bone = _bone_feed(resolved)
    feed = None if bone is None else bone[0]
    role.emit(ready=prefix)
    drawn = DrawnInForce(rec)
    final = False
    last_data = time.monotonic()
    stopped: str | None = None  # why the recording stopped before the run's end
    next_disk_check = 0.0
    try:
        while not (Stop.requested or final):
            woke = reader.wait(TURN_S)
            if rec.epoch_ns is None:
                row = reader.latest_state()
                if row is None or not woke:
                    continue
                now = time.time_ns()
                rec.anchor(now - round(StateView(row).time_s * 1e9), now)
                if bone is not None:
                    rec.bone_start(bone[1].padded[1:-1, 1:-1, 1:-1], bone[0].origin_m, bone[0].voxel_m, bone[1])
                # The target's silence counts from its first state: a start slower than
                # TARGET_LOST_S (a loaded machine) is no silence, and ended the recording.
                last_data = time.monotonic()
            if woke:
                time.sleep(AFTER_WAKE_S)
            rows = reader.drain()
            # The handpiece's and the host's samples first: they are due before the ticks
            # that follow them, and a chunk closes after a block of ticks.
            _take_side(reader, rec, drawn)
            _take_bone(reader, rec, feed)
            if len(rows):
                last_data = time.monotonic()
                rec.states(rows)
                final = bool(int(rows[-1, COL["flags"]]) & _native.STATE_FLAGS["FINAL"])
            elif time.monotonic() - last_data > TARGET_LOST_S:
                break
            if out is not None and time.monotonic() >= next_disk_check:
                next_disk_check = time.monotonic() + DISK_CHECK_S
                if (free := shutil.disk_usage(out).free) < DISK_RESERVE_BYTES:
                    stopped = f"the disk of {out} is full ({free / 1e6:.1f} MB left, under the {DISK_RESERVE_BYTES / 1e6:.0f} MB kept for the run's end)"
                    break
        if final:  # the host's last cycles and STOP commands may still be on their way
            quiet_since, give_up = time.monotonic(), time.monotonic() + AFTER_FINAL_S
            while time.monotonic() - quiet_since < AFTER_FINAL_QUIET_S and time.monotonic() < give_up:
                time.sleep(TURN_S)
                before = rec.counts["cycles"] + rec.counts["commands"]
                _take_side(reader, rec, drawn)
                # The workpiece's last blocks: the target sends them once its loop has ended.
                if rec.counts["cycles"] + rec.counts["commands"] > before or _take_bone(reader, rec, feed):
                    quiet_since = time.monotonic()
    finally:
        if gate is not None:
            gate.stop()
        try:
            rec.close(encode_json(resolved).encode())
        except RuntimeError as e:  # the SDK's write failed (ENOSPC): the file ends at its last whole chunk
            stopped = f"{stopped or 'a write failed'}; run.mcap is cut at its last whole chunk ({e})"
    counts: dict[str, object] = {**rec.counts, "final": final, "telemetry_blocks_lost": reader.blocks_lost}
    if feed is not None:
        counts |= {"workpiece_samples": feed.seq, "workpiece_samples_lost": feed.lost, "workpiece_blocks": feed.blocks}
    if gate is not None:  # the viewer's: what its gate refused, and clients that gave their place
        counts |= {"refused": gate.refused, "evicted": gate.evicted}
    if stopped is not None:
        role.emit(recorder=counts | {"stopped": stopped})
        raise RecordingStopped(stopped)
    return counts


def _take_side(reader: _native.ReaderPort, rec: Recording, drawn: DrawnInForce) -> None:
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


def _cycle(rec: Recording, drawn: DrawnInForce, c: tuple[Any, ...]) -> None:
    zone, cmd_seq, state_tick, time_s, distance_m, compute_s, swaps, rearm, drawn_seq, drawn_result = c
    rec.cycle(zone, cmd_seq, state_tick, time_s, distance_m, compute_s, swaps, rearm)
    drawn.cycle(swaps, drawn_seq, drawn_result, time_s)


class RecorderError(RuntimeError):
    """The recorder could not start its server."""


class RecordingStopped(RuntimeError):
    """The recording stopped before the run's end: its disk filled, or a write failed."""


def main(argv: list[str] | None = None) -> int:
    ap = role.parser("knee_ctl.processes.recorder", __doc__)
    ap.add_argument("--out", type=Path, default=None, help="run folder (run.mcap is written there); without it, only --foxglove-port: the viewer's process")
    ap.add_argument("--foxglove-port", type=int, default=None, help="serve the channels to Foxglove on 127.0.0.1 at this port (0: any free one)")
    ap.add_argument("--any-port-if-taken", action="store_true", help="a --foxglove-port that is taken gives way to any free one (said in the live line's note)")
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
    return role.finish(
        lambda: run_recorder(resolved, args.prefix, args.out, args.foxglove_port, args.any_port_if_taken), "recorder", ((RecorderError, "recorder", 7), (RecordingStopped, "recording stopped", 8))
    )


if __name__ == "__main__":
    sys.exit(main())
