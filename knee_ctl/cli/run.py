"""The commands that run the scenario: ``run`` (every role its own process, in real time),
``sim`` (the same loops in lockstep on simulated time) and ``devices`` (the emulated handpiece
devices on a CAN bus)."""

from __future__ import annotations

import argparse
import contextlib
import time
from pathlib import Path

from knee_ctl.cli.common import (
    FOXGLOVE_PORT,
    add_can,
    add_common,
    always,
    console,
    error,
    log,
    port_number,
    positive_seconds,
    print_summary,
    progress_bar,
    scenario_of,
)
from knee_ctl.config.errors import ScenarioError


def cmd_sim(args) -> int:
    from knee_ctl.processes.lockstep import process_age_s, run_sim

    age = process_age_s()  # the summary's command_wall_s counts from the process's start
    started = time.perf_counter() - age if age is not None else None
    resolved = scenario_of(args)
    duration = args.duration or resolved.duration_s
    with progress_bar(duration) as bar:
        task = bar.add_task("sim", total=duration, status="")
        summary = run_sim(
            resolved, duration, args.out, progress=lambda t, s: bar.update(task, completed=t), stage=lambda text: bar.update(task, completed=duration, status=text), command_start=started
        )
        bar.update(task, completed=duration, status="done")
    print_summary(summary, args.out, args.json)
    return 0


def cmd_run(args) -> int:
    from knee_ctl.config.scenario import with_spring_hand
    from knee_ctl.processes.launcher import RunError, run

    if args.port is not None and not (args.live or args.foxglove):
        error("knee-ctl run", "--port: only with --live or --foxglove (it is the live view's port, or Foxglove's); add one or drop --port")
        return 2
    # --port is the live view's with --live, else Foxglove's; Foxglove's own default otherwise.
    foxglove_port = (args.port if args.port is not None and not args.live else FOXGLOVE_PORT) if args.foxglove else None
    resolved = scenario_of(args)
    if args.live:
        resolved, note = with_spring_hand(resolved)
        if note:
            log.info("note: %s", note)
    # --live runs until Ctrl-C unless a duration is given.
    duration = args.duration or (None if args.live else resolved.duration_s)
    with progress_bar(duration) as bar:
        task = bar.add_task("run", total=duration, status="starting target")

        def show(msg: dict) -> None:
            if "stage" in msg:  # after the run: what it is doing now
                bar.update(task, completed=duration, status=msg["stage"])
                return
            status = f"zone {msg['zone']} · {msg['distance_mm']:+.2f} mm to boundary" + (" · SAFE" if msg.get("safe") else "")
            bar.update(task, completed=msg["t"] if duration is None else min(msg["t"], duration), status=status)

        def live(url: str) -> None:
            always(f"live view: {url}")
            always("  (the token in the URL lets the page move the robot; Ctrl-C ends the run)")

        def foxglove(url: str) -> None:
            always(f"Foxglove: {url}  (in Foxglove: Open connection → Foxglove WebSocket)")

        try:
            summary = run(
                resolved,
                duration,
                args.out,
                progress=show,
                live_port=(args.port or 0) if args.live else None,
                on_live=live,
                foxglove_port=foxglove_port,
                on_foxglove=foxglove,
                # Foxglove's default port gives way to a free one when another run holds it;
                # a port given with --port is that port or a one-line refusal.
                foxglove_any_if_taken=args.port is None or bool(args.live),
            )
        except RunError as e:
            error("knee-ctl run failed", str(e).splitlines()[0])
            for line in str(e).splitlines()[1:]:
                console.print(line, soft_wrap=True, markup=False, highlight=False)
            return 1
        if summary.get("interrupted"):
            bar.update(task, status=("stopped by SIGTERM" if summary.get("terminated") else "interrupted") + ": robot in the safe state")
        else:
            bar.update(task, completed=duration, status="done")
    print_summary(summary, args.out, args.json)
    if summary.get("recorder_error"):
        log.warning("no recording: %s", summary["recorder_error"])
    if summary.get("failures"):
        for line in summary["failures"]:
            error("knee-ctl run", f"{line} (summary.json: process_events)")
        return 1
    if summary.get("terminated"):
        return 143  # 128 + SIGTERM, as a shell reports it
    if summary.get("interrupted") and args.live and args.duration is None:
        return 0  # Ctrl-C is how a live run ends
    return 130 if summary.get("interrupted") else 0


def cmd_devices(args) -> int:
    import signal

    from knee_ctl.peripherals.handpiece import run_devices

    resolved = scenario_of(args)
    spec = resolved.peripherals.can
    if spec in ("none", "virtual") or spec.startswith("virtual:"):
        raise ScenarioError("devices: give a bus other processes can reach with --can (e.g. udp_multicast:239.74.163.2 or socketcan:can0)")
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    log.info("emulated handle, spindle and e-stop on %s; Ctrl-C to stop", spec)
    with contextlib.suppress(KeyboardInterrupt):
        run_devices(resolved.peripherals, spec, args.duration or 1e9, should_stop=lambda: stop["now"])
    return 0


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """run, sim and devices."""
    p = sub.add_parser(
        "run",
        help="run the target, host and handpiece processes (and the live view) in real time on the simulated rig",
        description=(
            "Launch the target (Rust inner loop + simulated rig), the host (interpreter), the handpiece (CAN) and, with --live, the live view, "
            "each its own process, meeting only in iceoryx2 shared memory; "
            "stop at the end or on Ctrl-C with the robot in the safe state."
        ),
    )
    add_common(p)
    p.add_argument(
        "--live",
        action="store_true",
        help=(
            "serve the live view (the thesis's screen, Fig. 7.34) on 127.0.0.1 and print its URL with the run's token; "
            "drag the cutter with the mouse, draw a constraint. With --live the run lasts until Ctrl-C unless --duration is given"
        ),
    )
    p.add_argument(
        "--foxglove",
        action="store_true",
        help=f"serve the recording's channels live over the Foxglove WebSocket protocol on 127.0.0.1 (port {FOXGLOVE_PORT}, any free one if taken; or --port without --live), from its own process",
    )
    p.add_argument("--port", type=port_number, default=None, metavar="N", help="the live view's port (default: any free one), or without --live Foxglove's (0: any free one)")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser(
        "sim",
        help="run the same scenario in lockstep on simulated time",
        description="Step the same interpreter, law, sensor emulation and plant in one process on simulated time; bit-reproducible for a seed.",
    )
    add_common(p)
    p.set_defaults(func=cmd_sim)
    p = sub.add_parser(
        "devices",
        help="run the emulated handpiece devices as their own process on a CAN bus",
        description=(
            "Run the emulated dead-man handle, spindle and e-stop of the scenario's [peripherals] on a CAN bus other processes reach; start `knee-ctl run --can SAME --devices external` beside it."
        ),
    )
    p.add_argument("--scenario", type=Path, default=None, help="scenario TOML file for the devices' scripts (default: the built-in one)")
    p.add_argument("--duration", type=positive_seconds, default=None, metavar="SECONDS", help="stop after this long (default: run until Ctrl-C)")
    add_can(p)
    p.set_defaults(func=cmd_devices)
