"""Lockstep simulation (``knee-ctl sim``): the host's interpreter, the handpiece's step and the
target's ticks stepped in one process on simulated time, bit-reproducible for a seed
(docs/architecture.md §3). Each host period: the target's newest state; the handpiece's step at
that state's time (its devices, its frames, its heartbeat and spindle command, its CAN log),
whose sample reaches the target from the next tick on, as the ``handpiece`` service does; the
host cycle on the same state and sample; then the period's ticks with the command."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import numpy as np

from knee_ctl import _native
from knee_ctl.config.resolved import MaterialCuttingConfig, encode_json
from knee_ctl.config.scenario import Resolved, native_world
from knee_ctl.control.build import build_interpreter
from knee_ctl.control.host_cycle import Decides, run_cycle
from knee_ctl.control.interpreter import Interpreter
from knee_ctl.control.swaps import ConstraintSwaps
from knee_ctl.peripherals.handpiece import Handpiece, open_handpiece
from knee_ctl.recording.mcap_writer import BONE_EVERY_S, Recording
from knee_ctl.recording.mcap_writer import FILE_NAME as RECORDING_NAME
from knee_ctl.run_folder.derived import derive_run_files
from knee_ctl.run_folder.workpiece import CUTTING_TABLE, cut_row, cut_summary, write_cutting, write_workpiece
from knee_ctl.run_folder.workpiece import FILE_NAME as WORKPIECE_NAME
from knee_ctl.run_folder.write import STAGE_DERIVE, STAGE_MEASURE, STAGE_WRITE, HostLog, measure, summarize, write_run, write_summary
from knee_ctl.wire.messages import COL, Command, HandpieceView, StateView, frame_flags

#: The recording gets the ticks in blocks of this much simulated time: its costs per call (the
#: scene's frames, the events, numpy's per-call overhead) are then paid per block, not per
#: host period. What it writes does not depend on the blocks.
RECORD_EVERY_S = 0.1
#: The handpiece's samples, the host's cycles and the commands sent go to the recording in
#: blocks of this many host periods (encoded at once, in Rust); each topic's messages and log
#: times are those of one call a period.
RECORD_PERIODS = 20


class HandpieceStep:
    """The handpiece's turn in lockstep: the real-time process's step on simulated time."""

    def __init__(self, handpiece: Handpiece):
        self.handpiece = handpiece
        self.seq = 0

    def __call__(self, state: StateView, deliver: Callable[..., object]) -> HandpieceView:
        ps = self.handpiece.step(state.time_s, state)
        self.seq += 1
        reading = self.handpiece.reading(ps)
        deliver(self.seq, state.time_s, *reading)
        return HandpieceView(self.seq, state.time_s, *reading)


class LockstepWorld:
    """Everything but the host on simulated time: the target's ticks and the simulated rig
    (``_native.Lockstep``) and the handpiece's step. ``cycle`` runs one host period with the
    product's host cycle; ``simulate``, the reproductions' runs and the live view's tests all
    go through it."""

    def __init__(self, resolved: Resolved, run_dir: Path | None = None, recording: Recording | None = None):
        self.sim = _native.Lockstep(native_world(resolved), resolved.rates.host_delay_ticks)
        self.recording = recording
        self._frames = 0
        # Recorded, the frames go to the recording alone: can.asc is derived from it at the end.
        self.handpiece = open_handpiece(resolved.peripherals, run_dir if recording is None else None, self._frame if recording is not None else None)
        self._step_handpiece = HandpieceStep(self.handpiece) if self.handpiece else None
        self.state = StateView(self.sim.state())
        # The workpiece as the run starts (None without one): the cut is measured against it at the end.
        self.workpiece_start = self.sim.workpiece()
        self._swaps = 0  # constraints swapped in so far, as the recording has drawn them
        self._sent = np.zeros(0)  # the last command vector sent
        # What the recording gets of each host period, held for its next block.
        self._handpieces: list[tuple[float, ...]] = []
        self._cycles: list[tuple[float, ...]] = []
        self._commands: list[np.ndarray] = []

    def _send(self, vector: np.ndarray) -> None:
        """The period's command to the target, kept for the recording (the one recorded is the one sent)."""
        self._sent = vector
        self.sim.step(vector)

    def _frame(self, msg: can.Message) -> None:
        """A frame the CAN log wrote, as the handpiece process would publish it on ``can``."""
        assert self.recording is not None
        self._frames += 1
        self.recording.can_frame(self._frames, msg.timestamp, msg.arbitration_id, frame_flags(msg), bytes(msg.data))

    def cycle(self, interp: Decides, swaps: ConstraintSwaps | None = None) -> Command:
        """One host period: the newest state, the handpiece's step at its time, the host
        cycle (its compute takes no simulated time), then the period's ticks. With a
        recording, it gets what the recorder process reads from the DPM: the handpiece's
        sample, the cycle's record (compute 0), the period's telemetry."""
        state = self.state = StateView(self.sim.state())
        hp = self._step_handpiece(state, self.sim.set_handpiece) if self._step_handpiece else None
        rec = self.recording
        cmd, _ = run_cycle(interp, state, state.time_s, self._send if rec is not None else self.sim.step, hp, swaps)
        if rec is not None:
            if not isinstance(interp, Interpreter):
                raise TypeError("a recorded lockstep records the interpreter's cycles: record none for another rule")
            if hp is not None:
                self._handpieces.append((hp.seq, hp.time_s, hp.flags, hp.spindle_speed_rpm, hp.spindle_current_a, hp.frames_received))
            last = interp.last
            assert last is not None  # a cycle always leaves its record
            swapped = swaps.swaps if swaps is not None else 0
            self._cycles.append((last.zone, cmd.seq, state.tick, state.time_s, last.distance_m, 0.0, swapped, last.rearm))
            if swaps is not None and swapped > self._swaps:  # the cycle began with a swap
                rec.constraint_swapped(state.time_s, interp.constraint, swaps.answer[0])
                self._swaps = swapped
            self._commands.append(self._sent)
            if len(self._commands) >= RECORD_PERIODS:
                self._record_periods()
        return cmd

    def _record_periods(self) -> None:
        """The host periods' samples, cycles and commands so far to the recording, a block each."""
        if self.recording is not None:
            if self._handpieces:
                self.recording.handpieces(np.array(self._handpieces, dtype=float))
            if self._cycles:
                self.recording.cycles(np.array(self._cycles, dtype=float))
            if self._commands:
                self.recording.commands(np.vstack(self._commands))
        self._handpieces, self._cycles, self._commands = [], [], []

    def close(self) -> None:
        self._record_periods()
        if self.handpiece:
            self.handpiece.close(self.state.time_s)


def simulate(
    resolved: Resolved,
    duration_s: float,
    progress: Callable[[float, StateView], None] | None = None,
    run_dir: Path | None = None,
    recording: Recording | None = None,
    record_every_s: float = RECORD_EVERY_S,
    cut_dir: Path | None = None,
    registered: dict[str, Any] | None = None,
) -> tuple[np.ndarray, np.ndarray, Interpreter]:
    """Runs the scenario for `duration_s` simulated seconds; returns (telemetry, host log,
    interpreter). With `run_dir`, the CAN log is written there; with `recording`, every
    cycle, handpiece sample and frame goes to it as it happens, and the ticks in blocks of
    `record_every_s`; with `cut_dir`, a material model's workpiece at the run's start and end
    goes to workpiece.npz there, and its cutting force and removal rate every host period
    (the simulation's truth at the period's state) to cutting.npz (run_folder.workpiece).
    With [registration], the bone is registered before the first cycle (the plan moved by the
    fit and a milling hand's path with it, or the cutter disarmed); with touches = "arm" the rig's probing hand makes the touches
    in host periods before `duration_s` begins (their ticks are not in the telemetry).
    `registered`, if given, gets its outcome and the plan where the bone truly is, for scoring
    (a displaced bone without [registration]: that plan alone, its nominal plan cut)."""
    world = LockstepWorld(resolved, run_dir, recording)
    interp = build_interpreter(resolved)
    if resolved.registration is not None and world.workpiece_start is not None:
        from knee_ctl.registration.procedure import apply_to_host, place_hand, register_run, true_plan

        arm = None
        if resolved.registration.touches == "arm":
            from knee_ctl.registration.probing import touch_by_arm

            # The rig's probing hand makes the touches in the run's own host periods, before the first cut.
            def arm(aims: np.ndarray, dirs: np.ndarray, host_dirs: np.ndarray, safe_z_m: float) -> Any:
                return touch_by_arm(world, interp, resolved.rates.ts1_s, aims, dirs, host_dirs, safe_z_m)

        t0 = time.perf_counter()
        outcome = register_run(resolved, world.workpiece_start, interp.constraint, arm)
        if registered is not None:
            registered.update(outcome=outcome, true_plan=true_plan(interp.constraint, resolved.cutting, world.workpiece_start), wall_s=time.perf_counter() - t0)
        apply_to_host(interp, outcome)
        place_hand(world.sim, resolved.hand, outcome)
    elif registered is not None and isinstance(resolved.cutting, MaterialCuttingConfig) and resolved.cutting.displacement is not None and world.workpiece_start is not None:
        from knee_ctl.registration.procedure import true_plan

        # Displaced and not registered: the nominal plan is cut, and scored where the bone is.
        registered.update(true_plan=true_plan(interp.constraint, resolved.cutting, world.workpiece_start))
    log = HostLog()
    cycles = round(duration_s / resolved.rates.ts1_s)
    drain_every = max(1, round(record_every_s / resolved.rates.ts1_s)) if recording is not None else 2000
    chunks = []
    cutting: list[tuple[float, ...]] | None = [] if cut_dir is not None and world.workpiece_start is not None else None
    # The workpiece in the recording's scene: its mesh at the start, then its changes at 5 Hz
    # (a copy of the grid only when the rig says material went since the last).
    bone = recording is not None and cutting is not None and world.workpiece_start is not None
    bone_every = max(1, round(BONE_EVERY_S / resolved.rates.ts1_s))
    bone_removed = 0.0
    if bone:
        assert recording is not None and world.workpiece_start is not None
        w = world.workpiece_start
        recording.bone_start(np.asarray(w["materials"]), np.asarray(w["origin_m"], dtype=float), float(w["voxel_m"]))  # type: ignore[arg-type]
    try:
        for i in range(cycles):
            cmd = world.cycle(interp)
            if cutting is not None:
                cutting.append(cut_row(world.sim.cutting_row()))
                if recording is not None:
                    recording.cutting(cutting[-1])
                if bone and i % bone_every == bone_every - 1 and cutting[-1][-1] != bone_removed:
                    assert recording is not None
                    bone_removed = cutting[-1][-1]
                    now = world.sim.workpiece()
                    assert now is not None
                    recording.bone_now(world.state.time_s, np.asarray(now["materials"]))
            state, rec = world.state, interp.last
            assert rec is not None  # a cycle always leaves its record
            # The log's compute time 0.0 keeps runs bit-identical.
            log.add(state.tick, state.time_s, cmd.seq, 0.0, rec.zone, rec.distance_m, rec.rearm)
            if progress is not None and i % 50 == 0:
                progress(state.time_s, state)
            if i % drain_every == drain_every - 1:
                chunks.append(world.sim.drain())
                if recording is not None:
                    recording.states(chunks[-1])
    finally:
        world.close()
    world.sim.finish()
    chunks.append(world.sim.drain())
    if recording is not None:
        recording.states(chunks[-1])
    if cut_dir is not None and cutting is not None and world.workpiece_start is not None:
        final = world.sim.workpiece()
        assert final is not None
        write_workpiece(cut_dir / WORKPIECE_NAME, world.workpiece_start, final)
        write_cutting(cut_dir / CUTTING_TABLE, cutting)
    return np.vstack(chunks), log.array(), interp


def _final_bone(recording: Recording, time_s: float, faces: dict[str, Any]) -> None:
    """The workpiece as the run left it into the scene, coloured by the cut's distance past the plan."""
    from knee_ctl.run_folder.cut_mesh import mesh_of

    mesh = mesh_of(faces["final"], faces)
    recording.bone_final(time_s, mesh.vertices_m, mesh.triangles, mesh.colours())


def process_age_s() -> float | None:
    """Seconds since this process started (Linux's /proc, to 10 ms): the interpreter's start
    and the imports included. None where /proc does not say."""
    try:
        with open("/proc/self/stat", encoding="ascii") as f:
            after_name = f.read().rsplit(")", 1)[1].split()
        start_ticks = int(after_name[19])  # field 22, starttime, in clock ticks since boot
        return time.clock_gettime(time.CLOCK_BOOTTIME) - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def run_sim(
    resolved: Resolved,
    duration_s: float,
    out: Path,
    progress: Callable[[float, StateView], None] | None = None,
    stage: Callable[[str], None] | None = None,
    command_start: float | None = None,
) -> dict[str, Any]:
    """A lockstep run into `out`, recorded in run.mcap, from which the folder's tables and
    can.asc are then derived. Its log times start at the wall clock now: the one wall-clock
    field of the recording. `stage` hears what the end of the run is doing. The summary's
    `wall_s` and `real_time_factor` time the run and its recording; `command_wall_s` and
    `command_real_time_factor` the whole command, from `command_start` (a ``perf_counter``
    time: ``knee-ctl sim`` gives its process's start) or this call, to the last file written."""
    say = stage or (lambda _: None)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    command_start = t0 if command_start is None else command_start
    start_ns = time.time_ns()
    recording = Recording(out / RECORDING_NAME, resolved, "sim")
    recording.anchor(start_ns, start_ns)
    material = isinstance(resolved.cutting, MaterialCuttingConfig)
    cut: dict[str, Any] | None = None
    measuring_s = 0.0  # the cut's measure is not the run's: left out of its wall time
    registered: dict[str, Any] = {}
    try:
        tel, host, interp = simulate(resolved, duration_s, progress, run_dir=out, recording=recording, cut_dir=out if material else None, registered=registered)
        if material:
            # Measured before the recording closes: the scene's last bone is coloured by it.
            say(STAGE_MEASURE)
            t1 = time.perf_counter()
            faces: dict[str, Any] = {}
            # A displaced bone's cut, registered or not, is scored against the plan where it truly is.
            plan = registered.get("true_plan", interp.constraint)
            cut = cut_summary(resolved, plan, out / WORKPIECE_NAME, faces_out=faces)
            _final_bone(recording, float(tel[-1, COL["time_s"]]) if len(tel) else 0.0, faces)
            measuring_s = time.perf_counter() - t1
        say("closing run.mcap")
    finally:
        recording.close(encode_json(resolved).encode())
    # The registration's wall time is its own: the real-time factor is the cut's.
    wall = time.perf_counter() - t0 - measuring_s - registered.get("wall_s", 0.0)
    say(STAGE_MEASURE)
    measured = measure(tel, interp.constraint, interp.arm)
    summary = summarize("sim", resolved, tel, host, interp.constraint, interp.arm, {"wall_s": round(wall, 3), "real_time_factor": round(duration_s / wall, 2)}, measured=measured)
    if "outcome" in registered:
        summary["registration"] = {**registered["outcome"].summary, "wall_s": round(registered["wall_s"], 3)}
    if cut is not None:
        summary["cut"] = cut
    say(STAGE_WRITE)
    write_run(out, summary, resolved, tel, interp.constraint, interp.arm, measured)
    say(STAGE_DERIVE)
    derive_run_files(out, can_log=resolved.peripherals.can != "none")  # the tables and can.asc, from run.mcap
    command_s = time.perf_counter() - command_start
    summary.update(command_wall_s=round(command_s, 3), command_real_time_factor=round(duration_s / command_s, 2))
    write_summary(out, summary)  # once, last: a summary.json on disk is the whole run's
    return summary
