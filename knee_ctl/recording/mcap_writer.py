"""``Recording``: writes a run's ``run.mcap`` while the run goes, and with a port serves the same
channels live over the Foxglove WebSocket protocol (127.0.0.1 only).

One writer for both ways to run: the recorder process feeds it what it reads from the DPM,
the lockstep what it steps. Nothing in it reads a clock: the epoch time of the target's tick
0 is given (``anchor``), and every message's log time is that plus the sample's target time,
so a lockstep run's messages and their times relative to the anchor are a function of the
scenario and the seed. Chunks are closed on target time (every ``FLUSH_EVERY_S``), so a run
killed at any moment leaves every chunk but the one being filled readable.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
from foxglove.channels import FrameTransformsChannel, LogChannel, SceneUpdateChannel
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from foxglove.messages import Log, LogLevel, SceneUpdate

import knee_ctl
from knee_ctl.config.resolved import Resolved
from knee_ctl.config.scenario import build_arm, build_constraint
from knee_ctl.constraint import Constraint
from knee_ctl.peripherals import frames
from knee_ctl.recording import channels as ch
from knee_ctl.recording.bone import BoneMesh, final_message
from knee_ctl.recording.scene import Scene, timestamp
from knee_ctl.recording.subprotocols import SubprotocolBridge
from knee_ctl.recording.urdf import arm_urdf
from knee_ctl.wire.messages import CAN_FRAME, COL, REJECTIONS, SAFE_CAUSES, STATE

FILE_NAME = "run.mcap"
#: Metadata record naming the run and the anchor of its times.
METADATA = "knee_ctl"
#: Scene and joint frames every this many seconds of target time (50 Hz: a viewer's frame rate).
SCENE_EVERY_S = 0.02
STATIC_EVERY_S = 1.0
CUT_EVERY_S = 0.5
#: The workpiece's mesh: its changes every this much target time (5 Hz), and all of it every
#: BONE_ALL_EVERY_S (for a viewer that seeks).
BONE_EVERY_S = 0.2
BONE_ALL_EVERY_S = 2.0


#: A chunk is closed every this much target time, s: a killed run loses at most the last.
FLUSH_EVERY_S = 0.25


def _schema(s: dict[str, Any]) -> foxglove.Schema:
    return foxglove.Schema(name=s["title"], encoding="jsonschema", data=json.dumps(s, ensure_ascii=False).encode())


class Recording:
    """A run's recording into `path`, or, with `path` None and a `port` (0: any free one), its
    channels served live to Foxglove (a viewer's process: live clients never slow the file's)."""

    def __init__(self, path: Path | None, resolved: Resolved, mode: str, port: int | None = None):
        if path is None and port is None:
            raise ValueError("a recording writes a file, serves Foxglove, or both")
        self.path = None if path is None else Path(path)
        self.resolved = resolved
        self.mode = mode
        self.ts2_s = resolved.rates.ts2_s
        self.arm = build_arm(resolved)
        self.scene = Scene(resolved, self.arm, build_constraint(resolved))
        self.ctx = foxglove.Context()
        # LZ4: a tick's message costs about a µs to compress against zstd's several (the
        # recording's largest cost after the SDK's log call), for a file about 1.5× zstd's.
        options = MCAPWriteOptions(compression=MCAPCompression.Lz4, compression_threads=0, profile="", chunk_size=4 << 20)
        self.writer = None if self.path is None else foxglove.open_mcap(self.path, allow_overwrite=True, context=self.ctx, writer_options=options)
        # The SDK's server on a private port, behind a bridge on the asked one that takes both
        # names of the protocol (knee_ctl.recording.subprotocols).
        self.bridge: SubprotocolBridge | None = None
        self.server = foxglove.start_server(name="knee-ctl", host="127.0.0.1", port=0, context=self.ctx) if port is not None else None
        if self.server is not None and port is not None:
            try:
                self.bridge = SubprotocolBridge(self.server.port, port)
            except RuntimeError:
                self.server.stop()
                raise

        def json_channel(topic: str, schema: dict[str, Any]) -> foxglove.Channel:
            return foxglove.Channel(topic, schema=_schema(schema), message_encoding="json", context=self.ctx)

        self.state_ch = json_channel(ch.STATE_TOPIC, ch.STATE_SCHEMA)
        self.cycle_ch = json_channel(ch.CYCLE_TOPIC, ch.CYCLE_SCHEMA)
        self.command_ch = json_channel(ch.COMMAND_TOPIC, ch.COMMAND_SCHEMA)
        self.handpiece_ch = json_channel(ch.HANDPIECE_TOPIC, ch.HANDPIECE_SCHEMA)
        self.can_ch = json_channel(ch.CAN_TOPIC, ch.CAN_SCHEMA)
        self.signal_ch = {m.name: json_channel(ch.CAN_SIGNALS_PREFIX + m.name, ch.signal_schema(m.name)) for m in frames.database().messages}
        self.scene_ch = SceneUpdateChannel(ch.SCENE_TOPIC, context=self.ctx)
        self.tf_ch = FrameTransformsChannel(ch.TF_TOPIC, context=self.ctx)
        self.log_ch = LogChannel(ch.LOG_TOPIC, context=self.ctx)
        self.urdf_ch = json_channel(ch.ROBOT_DESCRIPTION_TOPIC, ch.ROBOT_DESCRIPTION_SCHEMA)
        self._urdf = json.dumps({"data": arm_urdf(resolved)})
        self.epoch_ns: int | None = None
        self._next_flush_s = FLUSH_EVERY_S
        self._pending_can: list[tuple[int, float, int, int, bytes]] = []
        self._prev: np.ndarray | None = None
        #: Constraints swapped in, each from its tick on: (tick, constraint), oldest first. Their
        #: cycle may come before the ticks up to the swap do, so each waits for its tick.
        self._swapped: list[tuple[int, Constraint]] = []
        self._every = {k: max(1, round(v / self.ts2_s)) for k, v in (("scene", SCENE_EVERY_S), ("static", STATIC_EVERY_S), ("cut", CUT_EVERY_S))}
        self.cutting_ch = json_channel(ch.CUTTING_TOPIC, ch.CUTTING_SCHEMA)
        self._cutting: list[tuple[float, ...]] = []  # rows held for `_cut_rows`
        # The bone's meshes are encoded in bulk (recording.scene_bytes): logged as bytes of the SDK's schema.
        self.bone_ch = foxglove.Channel(ch.BONE_TOPIC, schema=SceneUpdate.get_schema(), message_encoding="protobuf", context=self.ctx)
        self.bone: BoneMesh | None = None
        self._bone_all_s = 0.0
        self.counts = {"states": 0, "cycles": 0, "commands": 0, "handpiece": 0, "can_frames": 0, "logs": 0, "cutting": 0, "bone_updates": 0}

    @property
    def url(self) -> str | None:
        """The live server's address (ws://127.0.0.1:PORT), or None without one."""
        return f"ws://127.0.0.1:{self.bridge.port}" if self.bridge is not None else None

    def anchor(self, epoch_ns_at_tick0: int, wall_start_ns: int) -> None:
        """Sets the epoch time of the target's time 0; the run's metadata is written with it."""
        self.epoch_ns = int(epoch_ns_at_tick0)
        r = self.resolved
        if self.writer is not None:
            self._write_metadata(r, wall_start_ns)
        pending, self._pending_can = self._pending_can, []
        for f in pending:
            self.can_frame(*f)

    def _write_metadata(self, r: Resolved, wall_start_ns: int) -> None:
        assert self.writer is not None
        self.writer.write_metadata(
            METADATA,
            {
                "mode": self.mode,
                "strategy": r.strategy.name,
                "seed": str(r.seed),
                "ts1_s": repr(r.rates.ts1_s),
                "ts2_s": repr(r.rates.ts2_s),
                "layout_version": str(knee_ctl._native.LAYOUT_VERSION),
                "epoch_ns_at_tick0": str(self.epoch_ns),
                "wall_start_ns": str(int(wall_start_ns)),
                "knee_ctl": knee_ctl.__version__,
            },
        )

    def log_time_ns(self, time_s: float) -> int:
        assert self.epoch_ns is not None, "anchor() first"
        return self.epoch_ns + round(time_s * 1e9)

    def states(self, rows: np.ndarray) -> None:
        """Every tick of `rows` (STATE_COLUMNS), oldest first; the scene, the joints' frames and
        the log's events follow from them."""
        if len(rows) == 0:
            return
        t0 = self.log_time_ns(0.0)
        ts2_ns = self.ts2_s * 1e9
        times = (np.rint(rows[:, COL["tick"]] * ts2_ns).astype(np.int64) + t0).tolist()  # int: an epoch in ns needs 61 bits
        log = self.state_ch.base.log  # the SDK's own call: its wrapper's type checks cost a µs a tick
        xyz = self.arm.forward_many(rows[:, COL["q0"] : COL["q0"] + 3])  # the messages' and the scene's
        for data, ns in zip(ch.state_messages(rows, self.arm, cutter_xyz=xyz), times, strict=True):
            log(data, ns, None)
        self.counts["states"] += len(rows)
        ticks = rows[:, COL["tick"]].astype(np.int64)
        first = self._prev is None
        frames = np.nonzero(ticks % self._every["scene"] == 0)[0].tolist()
        entered, voxels = self.scene.cut_voxels(rows, xyz)
        shown = sorted({0, *frames}) if first else frames
        taken = 0
        for i, upto in zip(shown, np.searchsorted(entered, shown, side="right").tolist(), strict=True):
            self.scene.cut.update(voxels[taken:upto])  # the region cut up to this tick, whatever the block
            taken = upto
            tick, ns = int(ticks[i]), times[i]
            swapped = False
            while self._swapped and self._swapped[0][0] <= tick:
                self.scene.set_constraint(self._swapped.pop(0)[1])
                swapped = True  # the new boundary at once, not at the next re-send
            static = first or swapped or tick % self._every["static"] == 0
            cut = first or tick % self._every["cut"] == 0
            self.scene_ch.log(self.scene.update(rows[i], ns, static, cut), log_time=ns)
            if static:  # with the boundary: a viewer that seeks has the arm's model too
                self.urdf_ch.log(self._urdf, log_time=ns)
            self.tf_ch.log(self.scene.transforms(rows[i], ns), log_time=ns)
            first = False
        self.scene.cut.update(voxels[taken:])
        self._events(rows, times)
        self._cut_rows()
        self._prev = rows[-1]
        time_s = float(rows[-1, COL["time_s"]])
        if time_s >= self._next_flush_s and self.writer is not None:
            self.writer.flush()  # closes the chunk: what a killed run keeps
            self._next_flush_s = (time_s // FLUSH_EVERY_S + 1) * FLUSH_EVERY_S

    def _events(self, rows: np.ndarray, times: list[int]) -> None:
        """Safe-state entries, re-arms, refused commands, overruns and gaps as log lines."""
        prev = self._prev if self._prev is not None else rows[0]
        both = np.vstack([prev[None, :], rows])

        def rises(col: str) -> list[int]:
            return (np.nonzero(np.diff(both[:, COL[col]]) > 0)[0]).tolist()

        flags = both[:, COL["flags"]].astype(np.int64)
        safe = (flags & STATE["SAFE"]) != 0
        for i in rises("safe_entries"):
            r = rows[i]
            self.log(times[i], LogLevel.Warning, f"safe state at tick {int(r[COL['tick']])}: {SAFE_CAUSES[int(r[COL['safe_cause']])]}", "target")
        for i in np.nonzero(safe[:-1] & ~safe[1:])[0].tolist():
            self.log(times[i], LogLevel.Info, f"re-armed at tick {int(rows[i, COL['tick']])}", "target")
        for i in rises("commands_rejected"):
            r = rows[i]
            self.log(times[i], LogLevel.Warning, f"command refused at tick {int(r[COL['tick']])}: {REJECTIONS[int(r[COL['last_rejection']])]}", "target")
        for i in rises("overruns"):
            r = rows[i]
            self.log(times[i], LogLevel.Warning, f"deadline missed at tick {int(r[COL['tick']])} ({int(r[COL['overruns']])} so far)", "target")
        steps = np.diff(both[:, COL["tick"]]) - 1 - np.diff(both[:, COL["overruns"]])
        for i in np.nonzero(steps > 0)[0].tolist():
            self.log(times[i], LogLevel.Error, f"telemetry gap: {int(steps[i])} ticks missing before tick {int(rows[i, COL['tick']])}", "recorder")

    @property
    def constraint(self) -> Constraint:
        """The constraint in force after the swaps told so far."""
        return self._swapped[-1][1] if self._swapped else self.scene.constraint

    def constraint_swapped(self, time_s: float, constraint: Constraint, drawn_seq: int) -> None:
        """The host swapped in a drawn constraint at target time `time_s`: the scene's boundary
        and zone I/II surface are the new one's from the first scene message at or after it."""
        self._swapped.append((round(time_s / self.ts2_s), constraint))
        self.log(self.log_time_ns(time_s), LogLevel.Info, f"drawn constraint {drawn_seq} in force from t = {time_s:.4f} s", "host")

    def log(self, ns: int, level: LogLevel, text: str, name: str) -> None:
        self.log_ch.log(Log(timestamp=timestamp(ns), level=level, message=text, name=name), log_time=ns)
        self.counts["logs"] += 1

    def cycle(self, zone: int, cmd_seq: int, state_tick: int, time_s: float, distance_m: float, compute_s: float, constraint_swaps: int, rearm: bool) -> None:
        ns = self.log_time_ns(0.0) + round(state_tick * self.ts2_s * 1e9)
        self.cycle_ch.base.log(ch.cycle_message(zone, cmd_seq, state_tick, time_s, distance_m, compute_s, constraint_swaps, rearm), ns, None)
        self.counts["cycles"] += 1

    def cycles(self, rows: np.ndarray) -> None:
        """Host cycles in a block (``channels.CYCLE_COLUMNS`` rows): ``cycle`` of each, encoded at once."""
        t0 = self.log_time_ns(0.0)
        log = self.cycle_ch.base.log
        ticks = rows[:, ch.CYCLE_COLUMNS.index("state_tick")].astype(np.int64).tolist() if len(rows) else []
        for data, tick in zip(ch.cycle_messages(rows), ticks, strict=True):
            log(data, t0 + round(tick * self.ts2_s * 1e9), None)
        self.counts["cycles"] += len(rows)

    def handpieces(self, rows: np.ndarray) -> None:
        """Handpiece samples in a block (``channels.HANDPIECE_COLUMNS`` rows): ``handpiece`` of each, encoded at once."""
        log = self.handpiece_ch.base.log
        times = rows[:, ch.HANDPIECE_COLUMNS.index("time_s")].tolist() if len(rows) else []
        for data, time_s in zip(ch.handpiece_messages(rows), times, strict=True):
            log(data, self.log_time_ns(time_s), None)
        self.counts["handpiece"] += len(rows)

    def commands(self, vectors: np.ndarray) -> None:
        """Commands as sent (COMMAND_FIELDS rows), each at the time of the state it was computed from."""
        t0 = self.log_time_ns(0.0)
        log = self.command_ch.base.log  # the SDK's own call, as for the state
        ticks = vectors[:, ch._CMD["state_tick"]].astype(np.int64).tolist() if len(vectors) else []
        for data, tick in zip(ch.command_messages(vectors), ticks, strict=True):
            log(data, t0 + round(tick * self.ts2_s * 1e9), None)
        self.counts["commands"] += len(vectors)

    def handpiece(self, seq: int, time_s: float, flags: int, spindle_speed_rpm: float, spindle_current_a: float, frames_received: int) -> None:
        self.handpiece_ch.base.log(ch.handpiece_message(seq, time_s, flags, spindle_speed_rpm, spindle_current_a, frames_received), self.log_time_ns(time_s), None)
        self.counts["handpiece"] += 1

    def can_frame(self, seq: int, time_s: float, arbitration_id: int, flags: int, data: bytes) -> None:
        """One frame (``CAN_FRAME_FLAGS`` bits), held until the anchor is known."""
        if self.epoch_ns is None:
            self._pending_can.append((seq, time_s, arbitration_id, flags, data))
            return
        raw, name, signals = ch.can_messages(seq, time_s, arbitration_id, bool(flags & CAN_FRAME["EXTENDED"]), bool(flags & CAN_FRAME["RX"]), data)
        ns = self.log_time_ns(time_s)
        self.can_ch.base.log(raw, ns, None)  # the SDK's own calls, as for the state
        if name is not None and signals is not None:
            self.signal_ch[name].base.log(signals, ns, None)
        self.counts["can_frames"] += 1

    def cutting(self, row: tuple[float, ...]) -> None:
        """One row of the cutting table (the lockstep's, every host period) on /knee/cutting:
        held, and encoded at once with the rest at the next block of states (or the close)."""
        self._cutting.append(row)

    def _cut_rows(self) -> None:
        """The cutting rows held, logged each at its own time."""
        if not self._cutting:
            return
        rows, self._cutting = np.array(self._cutting, dtype=float), []
        log, t0 = self.cutting_ch.base.log, self.log_time_ns(0.0)
        for data, t in zip(ch.cutting_messages(rows), np.rint(rows[:, 0] * 1e9).astype(np.int64).tolist(), strict=True):
            log(data, t0 + t, None)
        self.counts["cutting"] += len(rows)

    def bone_start(self, materials: np.ndarray, origin_m: np.ndarray, voxel_m: float, mesh: BoneMesh | None = None) -> None:
        """The workpiece at time 0: its whole surface in the scene (`mesh`: meshed, and its
        entities built, before the run: a real-time reader has no time for it at the start)."""
        self.bone = mesh if mesh is not None else BoneMesh(np.asarray(materials, dtype=np.uint8), np.asarray(origin_m, dtype=float), voxel_m)
        ns = self.log_time_ns(0.0)
        self.bone_ch.log(self.bone.update_message(set() if mesh is not None else self.bone.tiles(), ns, everything=mesh is not None), log_time=ns)
        self.counts["bone_updates"] += 1

    def bone_now(self, time_s: float, materials: np.ndarray) -> None:
        """The workpiece at `time_s`: the tiles whose blocks changed, re-meshed; every
        BONE_ALL_EVERY_S all of them."""
        assert self.bone is not None, "bone_start() first"
        tiles = self.bone.update(np.asarray(materials, dtype=np.uint8))
        everything = time_s >= self._bone_all_s + BONE_ALL_EVERY_S
        if everything:
            self._bone_all_s = time_s
        if tiles or everything:
            ns = self.log_time_ns(time_s)
            self.bone_ch.log(self.bone.update_message(tiles, ns, everything), log_time=ns)
            self.counts["bone_updates"] += 1

    def bone_final(self, time_s: float, vertices_m: np.ndarray, triangles: np.ndarray, rgba: np.ndarray) -> None:
        """The workpiece as the run left it, coloured per vertex (the cut's deviation), in place
        of the tiles."""
        ns = self.log_time_ns(time_s)
        tiles = self.bone.tiles() if self.bone is not None else set()
        self.bone_ch.log(final_message(vertices_m, triangles, rgba, tiles, ns), log_time=ns)
        self.counts["bone_updates"] += 1

    def close(self, scenario_json: bytes | None = None) -> None:
        """Finishes the file (its summary and indexes) and stops the live server."""
        try:
            if self.epoch_ns is not None:
                self._cut_rows()
            if self.writer is not None:
                if scenario_json is not None and self.epoch_ns is not None:
                    self.writer.attach(log_time=self.epoch_ns, create_time=self.epoch_ns, name="scenario.json", media_type="application/json", data=scenario_json)
                self.writer.close()  # RuntimeError when a write failed (a full disk)
        finally:
            if self.bridge is not None:
                self.bridge.stop()
            if self.server is not None:
                self.server.stop()
