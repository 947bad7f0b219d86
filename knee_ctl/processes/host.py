"""The host process (``python -m knee_ctl.processes.host``): the PC role.

It waits on the target's wake-up event (the target's clock is the master), reads the newest
state and the newest ``handpiece`` sample (the handpiece process owns the CAN bus), runs the
interpreter, writes one command, and drains the full-rate telemetry into its running figures
(``run_folder.running``: bounded, whatever the run's length). At the end it stops the target,
collects the last telemetry and hands its figures to the launcher, which measures every tick
from the tables derived from the recorder's run.mcap and writes the summary and the XY plot. It prints
JSON progress lines on stdout for the launcher. After each command it publishes the cycle's
record for the readers; with ``--drawn`` it takes constraints drawn in the live view (its own
process) from the DPM, checks them itself and swaps them in between two cycles. Exit codes: 0 done, 3 shared-memory failure,
4 target lost, 5 target refused to start (layout version).
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from knee_ctl import _native
from knee_ctl.config.resolved import MaterialCuttingConfig
from knee_ctl.config.scenario import Resolved
from knee_ctl.constraint import Constraint, table_cache
from knee_ctl.control.build import build_interpreter
from knee_ctl.control.host_cycle import run_cycle
from knee_ctl.control.interpreter import Interpreter
from knee_ctl.control.swaps import ConstraintSwaps
from knee_ctl.processes import role
from knee_ctl.processes.stop import Stop
from knee_ctl.run_folder.running import Running, rss_mb
from knee_ctl.run_folder.workpiece import FILE_NAME as WORKPIECE_NAME
from knee_ctl.run_folder.workpiece import WAIT_S, cut_summary, wait_for
from knee_ctl.run_folder.write import STAGE_CUT, STAGE_STOP
from knee_ctl.wire.messages import COL, LAYOUT_VERSION, HandpieceView, StateView

log = logging.getLogger(__name__)

#: No wake-up for this long means the target is gone (the VMs here stall for up to ~0.1 s).
TARGET_LOST_S = 2.0
STARTUP_S = 10.0


class TargetLost(RuntimeError):
    pass


def run_host(resolved: Resolved, prefix: str, out: Path, duration_s: float, drawn: bool = False, handpiece_writer: str = "none", constraint_writer: str = "none") -> dict[str, Any]:
    """The host's whole run: subscribe, cycle until the duration, stop the target, write the
    folder. With `drawn`, constraints drawn in the live view are taken from the DPM. The
    handpiece and constraint services are read from the named writers only (publisher ids
    from those processes' ready lines; "none": every sample refused)."""
    port = _native.HostPort(prefix, handpiece=handpiece_writer, constraint=constraint_writer)
    interp = build_interpreter(resolved)
    if resolved.registration is not None:
        # The real-time run does not register the bone yet: with [registration] the plan is not
        # known to be where the bone is, so the cutter is never armed (the registration's rule).
        from knee_ctl.registration.procedure import disarm

        disarm(interp)
        print("knee-ctl host: warning: registration: the real-time run does not register the bone; the cutter stays disarmed (register in lockstep: knee-ctl sim)", file=sys.stderr, flush=True)
    out.mkdir(parents=True, exist_ok=True)
    # A workpiece.npz left by an earlier run in this folder is not this run's (the target,
    # started after the host, writes its own once its loop has ended).
    (out / WORKPIECE_NAME).unlink(missing_ok=True)
    # Nothing heard yet from a run's handpiece is nothing alive (the dead-man not held).
    handpiece = HandpieceView(0, 0.0, 0, 0.0, 0.0, 0) if resolved.peripherals.can != "none" else None
    swaps = ConstraintSwaps.for_run(resolved, interp.constraint) if drawn else None
    try:
        return _cycle(resolved, port, interp, handpiece, out, duration_s, prefix, swaps)
    finally:
        if swaps and swaps.history:
            (out / "live_constraints.json").write_text(json.dumps([{"time_s": t, "points_m": p} for t, p in swaps.history], indent=1) + "\n")


def _cycle(
    resolved: Resolved, port: _native.HostPort, interp: Interpreter, handpiece: HandpieceView | None, out: Path, duration_s: float, prefix: str, swaps: ConstraintSwaps | None
) -> dict[str, Any]:
    # Subscribed: the telemetry will hold every tick from the target's first. The command
    # publisher's id goes to the target, which takes commands from it alone.
    role.emit(ready=prefix, publishers={"command": port.publisher_id})
    return _loop(resolved, port, interp, handpiece, out, duration_s, prefix, _Drained(Running(resolved.rates.ticks_per_host, resolved.rates.ts2_s)), swaps)


#: Drained blocks held at most before they are folded into the running figures (64 blocks of
#: 32 ticks, 1.3 s; the progress line folds them every 0.25 s before that).
FOLD_BLOCKS = 64


class _Drained:
    """The telemetry's blocks as drained, folded into the running figures in the loop's slack
    (with the progress line) or when FOLD_BLOCKS have come: never more than that is held."""

    def __init__(self, running: Running) -> None:
        self.running = running
        self.blocks: list[np.ndarray] = []

    def add(self, rows: np.ndarray) -> None:
        if len(rows):
            self.blocks.append(rows)
            if len(self.blocks) >= FOLD_BLOCKS:
                self.fold()

    def fold(self) -> None:
        if self.blocks:
            self.running.ticks(np.vstack(self.blocks))
            self.blocks.clear()


def _loop(
    resolved: Resolved,
    port: _native.HostPort,
    interp: Interpreter,
    handpiece: HandpieceView | None,
    out: Path,
    duration_s: float,
    prefix: str,
    telemetry: _Drained,
    swaps: ConstraintSwaps | None,
) -> dict[str, Any]:
    deadline = time.monotonic() + STARTUP_S
    row = None
    while row is None:
        if time.monotonic() > deadline:
            raise TargetLost(f"no state from the target within {STARTUP_S:.0f} s of start")
        port.wait(0.1)
        row = port.latest_state()
        if Stop.requested:
            raise KeyboardInterrupt
    first = StateView(row)
    if first.layout_version != LAYOUT_VERSION:
        raise SystemExit(f"target speaks DPM layout {first.layout_version}, this host {LAYOUT_VERSION}: rebuild both from one tree")
    t_start = first.time_s
    last_progress = 0.0
    gc.collect()
    gc.freeze()  # everything built so far stays out of the collector's way
    gc.disable()
    state = first
    rss_start = rss_mb()
    try:
        while not Stop.requested:
            if not port.wait(TARGET_LOST_S):
                raise TargetLost(f"no wake-up from the target for {TARGET_LOST_S:.1f} s")
            row = port.latest_state()
            if row is None:
                continue
            state = StateView(row)
            if handpiece is not None:
                newest = port.latest_handpiece()
                if newest is not None:
                    handpiece = HandpieceView.from_tuple(newest)
            cmd, compute = run_cycle(interp, state, time.monotonic(), port.publish, handpiece, swaps)
            rec = interp.last
            assert rec is not None  # a cycle always leaves its record
            # For the readers (live view, recorder), after the command is out.
            drawn_seq, drawn_result = swaps.answer if swaps is not None else (0, 0)
            swapped = swaps.swaps if swaps is not None else 0
            port.publish_cycle(rec.zone, cmd.seq, state.tick, state.time_s, rec.distance_m, compute, swapped, rec.rearm, drawn_seq, drawn_result)
            if swaps is not None:
                _take_drawn(port, swaps, interp, state)  # built and checked now, swapped in at the next cycle
            telemetry.running.cycle(state.tick, compute)
            telemetry.add(port.drain())
            if state.final:
                raise TargetLost("the target stopped on its own")
            elapsed = state.time_s - t_start
            if elapsed - last_progress >= 0.25:
                last_progress = elapsed
                role.emit(t=round(elapsed, 3), zone=rec.zone, distance_mm=round(rec.distance_m * 1e3, 3), safe=state.safe)
                telemetry.fold()
                gc.collect(0)  # in the slack after the command is out
            if elapsed >= duration_s:
                break
    finally:
        gc.enable()
    # The loop's own growth (the test of a long run's memory compares it over durations).
    rss = {"loop_start": rss_start, "loop_end": rss_mb()}
    # Stop: the target goes safe, publishes its final state and flushes the telemetry.
    role.emit(stage=STAGE_STOP)
    final = None
    give_up = time.monotonic() + 2.0
    while final is None and time.monotonic() < give_up:
        port.publish(interp.stop_command(state, time.monotonic()).to_vector())
        port.wait(0.05)
        part = port.drain()
        telemetry.add(part)
        if len(part) and part[-1, COL["flags"]].astype(np.int64) & _native.STATE_FLAGS["FINAL"]:
            final = part[-1]
    if final is None:
        raise TargetLost("the target did not confirm the stop")
    telemetry.fold()
    running = telemetry.running
    # commands_sent: the last seq (numbered from 1), so that the recording's losses can be counted.
    extra: dict[str, Any] = {"telemetry_blocks_lost": port.blocks_lost, "dpm_prefix": prefix, "host_foreign_samples": port.foreign_counts(), "commands_sent": interp.seq}
    if swaps is not None:  # the constraints drawn in the live view, each in force from its swap
        extra["live_constraints"] = swaps.swaps
    if table_cache.WARNINGS:  # a cached table refused here: this process's stderr is shown only when it fails
        extra["mesh_table_warnings"] = list(table_cache.WARNINGS)
    # What only the host can count; the launcher adds every tick's measure from the tables.
    summary: dict[str, Any] = {"mode": "run", **running.figures(), **extra, "host_rss_mb": rss}
    role.emit(stage=STAGE_CUT)
    if isinstance(resolved.cutting, MaterialCuttingConfig):
        initial = swaps.initial if swaps is not None else interp.constraint
        summary["cut"] = _cut(resolved, initial, out, bool(swaps is not None and swaps.history))
    # The swaps' drawings go to live_constraints.json (below), from which the launcher rebuilds
    # the constraint in force at each tick; the approximate percentiles serve a run unrecorded.
    summary["host_approximate"] = running.approximate()
    return summary


def _cut(resolved: Resolved, constraint: Constraint, out: Path, swapped: bool) -> dict[str, Any]:
    """The cut against the scenario's constraint, from the workpiece.npz the target process
    writes once its loop has ended (it owns the simulated rig); or why there is none."""
    path = out / WORKPIECE_NAME
    if not wait_for(path):
        return {"error": f"the target did not write {WORKPIECE_NAME} within {WAIT_S:.0f} s of its final state"}
    note = "constraints were drawn during the run; the cut is measured against the scenario's" if swapped else None
    try:
        return cut_summary(resolved, constraint, path, note)
    except (OSError, ValueError, KeyError) as e:
        return {"error": f"{WORKPIECE_NAME}: {type(e).__name__}: {e}"}


def _take_drawn(port: _native.HostPort, swaps: ConstraintSwaps, interp: Interpreter, state: StateView) -> None:
    """A drawing from the live view, if one came: the host builds and checks it itself. A
    sample that is not a drawing at all is ignored: the live view is a reader, not control."""
    try:
        taken = port.take_constraint()
    except _native.DpmError:
        return
    if taken is not None:
        seq, points = taken
        swaps.take(seq, points, interp.constraint, interp.arm, interp.arm.forward(state.q))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="knee_ctl.processes.host", description=__doc__)
    ap.add_argument("--config", required=True, type=Path, help="resolved scenario (scenario.json)")
    ap.add_argument("--prefix", required=True, help="the run's DPM prefix")
    ap.add_argument("--out", required=True, type=Path, help="run folder")
    ap.add_argument("--duration", required=True, type=float, help="seconds of target time (inf: until SIGINT)")
    ap.add_argument("--drawn", action="store_true", help="take constraints drawn in the live view from the DPM's constraint service")
    ap.add_argument("--handpiece-writer", default="none", help="publisher id (hex) of the run's handpiece process; none: no handpiece")
    ap.add_argument("--constraint-writer", default="none", help="publisher id (hex) of the run's live view's drawings; none: no drawings")
    role.add_config_sha256(ap)
    args = ap.parse_args(argv)
    from knee_ctl.log import configure

    configure("knee-ctl host")  # the level the command line chose, inherited
    Stop.install()
    resolved = role.read_config(args.config, args.config_sha256)
    cpu = resolved.realtime.host_cpu
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except OSError as e:
            log.warning("pinning to CPU %s refused (%s)", cpu, e.strerror)
    try:
        summary = run_host(resolved, args.prefix, args.out, args.duration, args.drawn, args.handpiece_writer, args.constraint_writer)
    except _native.DpmError as e:
        role.emit(error=f"shared memory: {e}")
        return 3
    except TargetLost as e:
        role.emit(error=f"target lost: {e}")
        return role.TARGET_LOST
    except KeyboardInterrupt:
        role.emit(error="interrupted before the target started")
        return 130
    role.emit(done=True, summary=summary, signal=Stop.caught)
    return 0


if __name__ == "__main__":
    sys.exit(main())
