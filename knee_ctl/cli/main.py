"""The ``knee-ctl`` command line.

Only the standard library is imported before the command is known (rich, numpy, the scenario
and the extension on first use), so that ``--help`` and ``--version`` answer at once.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import sys
import time
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from knee_ctl.cli.registration import add_commands as add_registration_commands
from knee_ctl.cli.run_folder import add_commands
from knee_ctl.cli.tools import add_commands as add_tool_commands
from knee_ctl.config.errors import ScenarioError

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress


@cache
def _rich_console() -> Console:
    """No emoji codes (a file named `:x:.toml` prints as such); user text is escaped or
    printed with markup=False where it is printed."""
    from rich.console import Console

    return Console(stderr=True, emoji=False)


class _Console:
    """rich's Console on stderr, made on first use."""

    def __getattr__(self, name: str) -> Any:
        return getattr(_rich_console(), name)


console = _Console()
log = logging.getLogger("knee_ctl.cli")
#: -v's level: each step a command takes (the run's processes' steps too).
STEP = logging.INFO - 5
#: The Foxglove app's own default WebSocket port.
FOXGLOVE_PORT = 8765


def escape(text: str) -> str:
    from rich.markup import escape as rich_escape

    return rich_escape(text)


def load(path: Path | None):
    from knee_ctl.config.scenario import load as load_scenario

    return load_scenario(path)


class _Version(argparse.Action):
    """--version, the installed version read only when asked for."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS, **kw: Any):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kw)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option_string: str | None = None) -> NoReturn:
        import knee_ctl

        print(f"knee-ctl {knee_ctl.__version__}")
        parser.exit()


def error(prefix: str, message: str) -> None:
    """One line on stderr, never wrapped (scripts and tests read it); -q does not hide it."""
    if _rich_console().quiet:
        print(f"{prefix}: {' '.join(str(message).splitlines())}", file=sys.stderr, flush=True)
        return
    console.print(f"[red]{prefix}:[/] ", end="")
    console.print(str(message).replace("\n", " "), soft_wrap=True, markup=False, highlight=False)


#: The commands whose --out is a folder they write into.
OUT_DIR_COMMANDS = ("run", "sim", "bench", "reproduce", "stability", "sweep")


def out_dir_problem(out: Path) -> str | None:
    """None if `out` is a folder that can be written, or can be made where it is; else a
    one-line reason. Nothing is left behind (the nearest existing folder is probed with a
    temporary file: permission bits do not tell for root or a read-only mount)."""
    if out.exists() and not out.is_dir():
        return f"--out {out}: is a file, not a folder; give a folder (it is made if missing)"
    probe = out
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        return f"--out {out}: {probe} is a file, so no folder can be made there; give another path"
    import tempfile

    try:
        with tempfile.NamedTemporaryFile(dir=probe):
            pass
    except OSError as e:
        return f"--out {out}: {probe} cannot be written ({e.strerror or e}); give a folder you can write to"
    return None


def fresh_out(command: str, scenario: Path | None, root: Path = Path("runs")) -> Path:
    """A folder no run has used: runs/<date>-<time>-<command>-<scenario>, with -2, -3, ... when
    two start in the same second."""
    import time

    stem = "".join(c if c.isalnum() or c in "-_." else "_" for c in (scenario.stem if scenario is not None else "default"))
    base = root / f"{time.strftime('%Y%m%d-%H%M%S')}-{command}-{stem}"
    out, n = base, 1
    while out.exists():
        n += 1
        out = base.with_name(f"{base.name}-{n}")
    return out


def out_dir_taken(out: Path) -> str | None:
    """A one-line refusal if `out` already holds files (an earlier run's): writing into it would
    replace them without a word. An empty folder is taken as given."""
    if out.is_dir() and any(out.iterdir()):
        held = sorted(p.name for p in out.iterdir())
        shown = ", ".join(held[:3]) + (", ..." if len(held) > 3 else "")
        return f"--out {out}: already holds files ({shown}); give a new folder, leave out --out for a fresh one under runs/, or add --force to write over them"
    return None


def _out(p: argparse.ArgumentParser, what: str = "run folder") -> None:
    """--out and --force of a command that writes a folder: by default a fresh one under runs/."""
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help=f"{what} (default: a fresh folder under runs/ named by the time and the scenario, printed)")
    p.add_argument("--force", action="store_true", help="write into --out even if it already holds files (they are replaced)")


def _positive_in(unit: str, most: float = 1e6):
    """An option's type: a positive number below `most`, the message naming its unit."""

    def positive(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number ({unit})") from None
        if not (v > 0 and v < most):
            raise argparse.ArgumentTypeError(f"{text}: give a positive number, {unit}")
        return v

    positive.__name__ = f"positive number, {unit}"  # argparse names the type by it
    return positive


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (v > 0 and v < 1e6):
        raise argparse.ArgumentTypeError(f"{text}: give a positive number of seconds")
    return v


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", type=Path, default=None, help="scenario TOML file (default: the built-in thesis scenario)")
    p.add_argument("--duration", type=_positive, default=None, metavar="SECONDS", help="run length (default: the scenario's duration_s)")
    _out(p)
    _can(p)
    p.add_argument(
        "--devices", choices=("emulated", "external"), default=None, help="handpiece devices: emulated in the handpiece process, or external (real ones, or `knee-ctl devices` in another process)"
    )


def _can(p: argparse.ArgumentParser) -> None:
    p.add_argument("--can", default=None, metavar="INTERFACE:CHANNEL", help="the handpiece's CAN bus, e.g. virtual:knee, udp_multicast:239.74.163.2, socketcan:can0 (default: the scenario's)")


def _load(args):
    """The scenario with the command line's overrides, all validated at the edge."""
    import msgspec

    resolved = load(args.scenario)
    log.log(
        STEP, "scenario %s: strategy %s, Ts1 %g ms, Ts2 %g µs, %g s", args.scenario or "built-in", resolved.strategy.name, resolved.rates.ts1_s * 1e3, resolved.rates.ts2_s * 1e6, resolved.duration_s
    )
    for w in resolved.warnings:
        log.warning("%s", w)
    p = resolved.peripherals
    if getattr(args, "can", None) is not None:
        from knee_ctl.peripherals import CanSpecError, parse_can_spec

        if args.can.split(":", 1)[0] == "virtual" and args.can != "virtual":
            raise ScenarioError(f"--can {args.can}: a virtual bus has no channel (it lives inside one process); give virtual, or udp_multicast:239.74.163.2 or socketcan:can0 to reach other processes")
        if args.can not in ("none", "virtual"):
            try:
                parse_can_spec(args.can)
            except CanSpecError as e:
                raise ScenarioError(str(e)) from None
        p = msgspec.structs.replace(p, can=args.can)
    if getattr(args, "devices", None) is not None:
        p = msgspec.structs.replace(p, devices=args.devices)
    return msgspec.structs.replace(resolved, peripherals=p)


def _progress(duration: float | None, out: Console | None = None) -> Progress:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    out = out or _rich_console()
    if duration is None:  # until Ctrl-C: no bar to fill
        return Progress(
            TextColumn("[bold]{task.description}"), TextColumn("{task.completed:7.1f} s"), TextColumn("{task.fields[status]}"), TimeElapsedColumn(), console=out, transient=False, disable=out.quiet
        )
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        # :g, so that a run of 0.5 s reads 0.5, not 0 (and one of 10 s, 10); the time run with
        # as many decimals as the total needs (0.05 s: 0.05/0.05, not 0.1/0.05).
        TextColumn(f"{{task.completed:5.{max(1, -math.floor(math.log10(duration)))}f}}/{{task.total:g}} s"),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        console=out,
        transient=False,
        disable=out.quiet,
    )


def _always(text: str) -> None:
    """A line the user needs even with -q (the URL to open)."""
    print(text, file=sys.stderr, flush=True)


def _print_json(value: Any) -> None:
    print(json.dumps(value, indent=1, ensure_ascii=False))


def _print_summary(summary: dict, out: Path, as_json: bool = False) -> None:
    print(json.dumps({**summary, "run_folder": str(out)} if as_json else summary, indent=2))
    console.print(f"[green]run folder:[/] {escape(str(out))}  (run.mcap, summary.json, telemetry.npz, host_cycles.npz, can.asc, xy.png)", soft_wrap=True)


def cmd_sim(args) -> int:
    from knee_ctl.processes.lockstep import process_age_s, run_sim

    age = process_age_s()  # the summary's command_wall_s counts from the process's start
    started = time.perf_counter() - age if age is not None else None
    resolved = _load(args)
    duration = args.duration or resolved.duration_s
    with _progress(duration) as bar:
        task = bar.add_task("sim", total=duration, status="")
        summary = run_sim(
            resolved, duration, args.out, progress=lambda t, s: bar.update(task, completed=t), stage=lambda text: bar.update(task, completed=duration, status=text), command_start=started
        )
        bar.update(task, completed=duration, status="done")
    _print_summary(summary, args.out, args.json)
    return 0


def cmd_run(args) -> int:
    from knee_ctl.config.scenario import with_spring_hand
    from knee_ctl.processes.launcher import RunError, run

    if args.port is not None and not (args.live or args.foxglove):
        error("knee-ctl run", "--port: only with --live or --foxglove (it is the live view's port, or Foxglove's); add one or drop --port")
        return 2
    # --port is the live view's with --live, else Foxglove's; Foxglove's own default otherwise.
    foxglove_port = (args.port if args.port is not None and not args.live else FOXGLOVE_PORT) if args.foxglove else None
    resolved = _load(args)
    if args.live:
        resolved, note = with_spring_hand(resolved)
        if note:
            log.info("note: %s", note)
    # --live runs until Ctrl-C unless a duration is given.
    duration = args.duration or (None if args.live else resolved.duration_s)
    with _progress(duration) as bar:
        task = bar.add_task("run", total=duration, status="starting target")

        def show(msg: dict) -> None:
            if "stage" in msg:  # after the run: what it is doing now
                bar.update(task, completed=duration, status=msg["stage"])
                return
            status = f"zone {msg['zone']} · {msg['distance_mm']:+.2f} mm to boundary" + (" · SAFE" if msg.get("safe") else "")
            bar.update(task, completed=msg["t"] if duration is None else min(msg["t"], duration), status=status)

        def live(url: str) -> None:
            _always(f"live view: {url}")
            _always("  (the token in the URL lets the page move the robot; Ctrl-C ends the run)")

        def foxglove(url: str) -> None:
            _always(f"Foxglove: {url}  (in Foxglove: Open connection → Foxglove WebSocket)")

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
    _print_summary(summary, args.out, args.json)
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


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{text}: give a port from 1 to 65535, or 0 for any free one")
    return v


def cmd_devices(args) -> int:
    import signal

    from knee_ctl.peripherals.handpiece import run_devices

    resolved = _load(args)
    spec = resolved.peripherals.can
    if spec in ("none", "virtual") or spec.startswith("virtual:"):
        raise ScenarioError("devices: give a bus other processes can reach with --can (e.g. udp_multicast:239.74.163.2 or socketcan:can0)")
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    log.info("emulated handle, spindle and e-stop on %s; Ctrl-C to stop", spec)
    with contextlib.suppress(KeyboardInterrupt):
        run_devices(resolved.peripherals, spec, args.duration or 1e9, should_stop=lambda: stop["now"])
    return 0


def cmd_reproduce(args) -> int:
    import time

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from knee_ctl.thesis.reproduce import CHAPTERS, all_checks, run
    from knee_ctl.thesis.verdict import strict_ok

    chapters = tuple(args.chapter) if args.chapter else CHAPTERS
    t0 = time.perf_counter()
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=_rich_console(), disable=_rich_console().quiet) as bar:
        task = bar.add_task("reproducing", total=len(all_checks(chapters)))
        started: list[str] = []

        def step(cid: str) -> None:
            if started:
                bar.advance(task)
            started.append(cid)
            bar.update(task, description=f"reproducing {cid}")

        results = run(args.out, progress=step, chapters=chapters, quick=args.quick)
        bar.advance(task)
        bar.update(task, description="reproduced")
    for r in results:
        mark = {"pass": "[green]pass[/]", "known difference": "[yellow]known[/]"}.get(r["status"], "[red]FAIL[/]")
        err = "" if r.get("rel_error") is None else f" ({100 * r['rel_error']:.2f} %)"
        thesis, ours = (f"{v:.6g}" if isinstance(v, float) else str(v) for v in (r["thesis"], r["ours"]))
        console.print(f"{mark} {r['id']} ({r['kind']}): thesis {thesis}, ours {ours} {r['unit']}{err}", highlight=False, soft_wrap=True)
    n = {k: sum(r["status"] == k for r in results) for k in ("pass", "known difference", "FAIL")}
    console.print(f"{len(results)} checks: {n['pass']} pass, {n['known difference']} known differences, {n['FAIL']} fail", highlight=False)
    console.print(f"[green]written:[/] {args.out / 'report.json'}, {args.out / 'report.md'} ({time.perf_counter() - t0:.0f} s)")
    if args.json:
        _print_json({"checks": results, "counts": n, "report": str(args.out / "report.json")})
    if args.strict:
        return 0 if strict_ok(results) else 1
    return 0 if all(r["pass"] for r in results) else 1


def _chapters() -> tuple[str, ...]:
    # The report's chapters, named here without importing the reproductions (a fast --help).
    return ("chapter4", "chapter6", "chapter7", "cuts", "appendixB")


def _floats(text: str) -> list[float]:
    try:
        v = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give comma-separated numbers") from None
    if not v or not all(x > 0 and x < 1e9 for x in v):
        raise argparse.ArgumentTypeError(f"{text!r}: give positive numbers")
    return v


def _angles(text: str) -> list[float]:
    try:
        v = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give comma-separated angles in degrees") from None
    if not v or not all(0.0 <= x <= 180.0 for x in v):
        raise argparse.ArgumentTypeError(f"{text!r}: give elbow angles from 0 to 180° (M(q) depends on cos θ2, so these cover every configuration)")
    return v


#: The joint map's default inner periods, µs.
JOINT_TS2_US = [100.0, 200.0, 300.0, 400.0, 500.0, 625.0, 750.0, 1000.0, 1500.0, 2000.0, 3000.0, 5000.0]


def stability_sentence(ts2_us: list[float], stable) -> str:
    """Where the loop is stable among the Ts2 values tried, in words."""
    pairs = sorted(zip(ts2_us, (bool(x) for x in stable), strict=True))
    ok = [t for t, s in pairs if s]
    bad = [t for t, s in pairs if not s]
    tried = f"{pairs[0][0]:g} µs" if len(pairs) == 1 else f"{pairs[0][0]:g}–{pairs[-1][0]:g} µs"
    if not bad:
        return f"stable at every Ts2 tried ({tried})"
    if not ok:
        return f"unstable at every Ts2 tried ({tried}); lower the gains or try a shorter Ts2"
    if max(ok) < min(bad):
        return f"stable for Ts2 up to {max(ok):g} µs, unstable from {min(bad):g} µs"
    return f"stable at Ts2 = {', '.join(f'{t:g}' for t in ok)} µs, unstable at {', '.join(f'{t:g}' for t in bad)} µs"


def cmd_stability_wall(args) -> int:
    """--wall: ρ of the wall's sampled loop over (k, b) at the scenario's Ts2 (or --ts2-us) and
    computation delay (or --delay), at the lightest boundary point."""
    import msgspec

    from knee_ctl.tools import wall_stability as ws

    resolved = _load(args)
    if args.delay is not None:
        if not 0.0 <= args.delay <= 1.0:
            error("stability", f"--delay {args.delay:g}: the target's computation delay is 0 to 1 tick")
            return 2
        resolved = msgspec.structs.replace(resolved, target=msgspec.structs.replace(resolved.target, compute_delay_ticks=args.delay))
    ts2_s = [t * 1e-6 for t in args.ts2_us] if args.ts2_us is not None else [resolved.rates.ts2_s]
    if (fc := resolved.target.velocity_filter_hz) > 0.5 / min(ts2_s):
        error("stability", f"--ts2-us: the velocity filter's {fc:g} Hz must be at most half the inner rate; give Ts2 of at most {0.5 / fc * 1e6:g} µs")
        return 2
    r = ws.write(args.out, resolved, ts2_s, args.stiffness_max, args.damping_max)
    a, g = r["axis"], r["scenario_gains"]
    import math

    console.print(
        f"lightest boundary point ({r['boundary_points']} sampled): m_n = {a['mass_kg']:.4f} kg (range {r['mass_kg_range'][0]:.3f}–{r['mass_kg_range'][1]:.3f} kg); "
        f"the strategy adds k_s = {a['strategy_stiffness_n_per_m']:.4g} N/m, b_s = {a['strategy_damping_n_s_per_m']:.4g} N·s/m; delay {r['delay_ticks']:g} tick",
        soft_wrap=True,
        highlight=False,
    )
    for row in r["per_ts2"]:
        lim = row["max_stable_stiffness_at_scenario_damping"]
        edge = {"below": f"{(lim['stiffness_n_per_m'] or 0.0):.4g} N/m", "throughout": f"above {args.stiffness_max:g} N/m", "nowhere": "none"}[lim["kind"]]
        console.print(
            f"Ts2 {row['ts2_s'] * 1e6:g} µs: ρ = {row['rho_at_scenario_gains']:.4f} at the scenario's k = {g['stiffness_n_per_m']:g} N/m, b = {g['damping_n_s_per_m']:g} N·s/m "
            f"(default gains: {row['rho_at_default_gains']:.4f}); largest stable k at b = {g['damping_n_s_per_m']:g}: {edge}",
            soft_wrap=True,
            highlight=False,
        )
        if (c := row["coupled_zone_iii"]) is not None:
            verdict = "stable" if c["stable"] else f"[red]unstable[/] (safety.coupled_stability's rule: at its own Ts2 the scenario warns, or is refused): {escape(c['message'])}"
            console.print(
                f"  coupled arm, the strategy's zone III gains over {c['configurations']} boundary configurations: worst ρ = {c['spectral_radius']:.4f} "
                f"at θ2 = {math.degrees(c['q_rad'][1]):.0f}°, {verdict}",
                soft_wrap=True,
                highlight=False,
            )
    console.print(f"[green]written:[/] {escape(str(args.out / 'stability.json'))}, {escape(str(args.out / 'stability.png'))}", highlight=False, soft_wrap=True)
    if args.json:
        _print_json(r)
    return 0


def cmd_stability(args) -> int:
    from knee_ctl import _native
    from knee_ctl.config.schema import Target
    from knee_ctl.tools.stability_map import write

    if args.wall:
        return cmd_stability_wall(args)
    if args.scenario is not None:
        error("stability", "--scenario: used with --wall only (the joint map takes --inertia, --viscous and the gains)")
        return 2
    args.ts2_us = args.ts2_us if args.ts2_us is not None else JOINT_TS2_US
    delay = Target().compute_delay_ticks if args.delay is None else args.delay
    if not 0.0 <= delay <= 2.0:
        error("stability", f"--delay {delay:g}: give a delay from 0 to 2 ticks")
        return 2

    import numpy as np

    from knee_ctl.arm.dynamics import ArmDynamics
    from knee_ctl.arm.rig_model import decode_rig
    from knee_ctl.control import coupled_stability as sc

    ts2_s = [t * 1e-6 for t in args.ts2_us]
    theta2_deg = args.theta2_deg if args.theta2_deg is not None else list(sc.THETA2_DEG)
    arm = ArmDynamics.from_rig(decode_rig(_native.parse_rig(_native.default_rig_toml())))
    try:
        worst, where = sc.worst_map(arm, ts2_s, args.kp, args.kd, delay, args.velocity_filter_hz, theta2_deg)
        coupled = {
            "rig": "built-in (Table 6.1's arm)",
            "theta2_deg": list(theta2_deg),
            "gains": "K_p, K_d of the grid on both joints",
            "worst_spectral_radius": worst.tolist(),
            "worst_theta2_deg": where.tolist(),
        }
        r = write(args.out, args.inertia, args.viscous, ts2_s, args.kp, args.kd, delay, args.velocity_filter_hz, coupled)
    except _native.ConfigError as e:
        error("stability", str(e))
        return 2
    rho = np.array(r["spectral_radius"])
    span = f"θ2 {min(theta2_deg):g}–{max(theta2_deg):g}°"
    for i, kd in enumerate(args.kd):
        for j, kp in enumerate(args.kp):
            console.print(
                f"K_d {kd:g}, K_p {kp:g}: per joint (the thesis's analysis, M = {args.inertia:g} kg·m²) " + stability_sentence(args.ts2_us, rho[:, j, i] < 1), soft_wrap=True, highlight=False
            )
            console.print(f"  coupled arm (both joints, worst over {span}): " + stability_sentence(args.ts2_us, worst[:, j, i] < 1), soft_wrap=True, highlight=False)
        if len(args.kp) * len(args.kd) <= 4:  # a few lines: the radii themselves
            for j, kp in enumerate(args.kp):
                radii = ", ".join(f"{t:g} µs {rho[m, j, i]:.3f}" for m, t in enumerate(args.ts2_us))
                console.print(f"  K_p {kp:g}, K_d {kd:g}, delay {delay:g}: ρ per joint = {radii}", soft_wrap=True, highlight=False)
                radii = ", ".join(f"{t:g} µs {worst[m, j, i]:.3f} at θ2 {where[m, j, i]:g}°" for m, t in enumerate(args.ts2_us))
                console.print(f"  K_p {kp:g}, K_d {kd:g}, delay {delay:g}: ρ coupled, worst = {radii}", soft_wrap=True, highlight=False)
    console.print(f"[green]written:[/] {escape(str(args.out / 'stability.json'))}, {escape(str(args.out / 'stability.png'))}", highlight=False, soft_wrap=True)
    if args.json:
        _print_json(json.loads((args.out / "stability.json").read_text()))
    return 0


def cmd_identify(args) -> int:
    from knee_ctl.tools.identify import IdentifyError, identify_log, identify_simulated

    def step(text: str) -> None:
        log.log(STEP, "identify: %s", text)

    if args.friction:
        return _identify_friction(args, step)
    if args.scenario is not None or args.share is not None:
        error("identify", "--scenario and --share: only with --friction (the step experiment runs on the one-link rig)")
        return 2
    try:
        if args.log is None:
            est, truth = identify_simulated(kp=args.kp, progress=step)
        else:
            if not args.log.exists():
                error("identify", f"--log {args.log}: no such run folder or file")
                return 2
            est, truth = identify_log(args.log, args.kp, progress=step), None
    except IdentifyError as e:
        error("identify", f"--log {args.log}: {e}" if args.log is not None else str(e))
        return 2
    except (ValueError, OSError, KeyError) as e:
        error("identify", f"--log {args.log}: cannot be read ({e})")
        return 2
    rows = [("J", "kg·m²", est.j_kg_m2, "j_kg_m2"), ("B", "N·m·s/rad", est.b_nm_s_per_rad, "b_nm_s_per_rad"), ("τ_f", "N·m", est.tau_f_nm, "tau_f_nm")]
    if args.json:
        _print_json({**{key: v for _, _, v, key in rows}, "rms_residual_rad": est.rms_residual_rad, "rig_file": truth})
        return 0
    for name, unit, v, key in rows:
        extra = f"  (rig file {truth[key]:.4g}: {100 * (v - truth[key]) / truth[key]:+.2f} %)" if truth else ""
        print(f"{name:4} = {v:.5g} {unit}{extra}")
    print(f"rms residual {est.rms_residual_rad:.3g} rad")
    return 0


def _identify_friction(args, step) -> int:
    from knee_ctl.config.target_limits import FRICTION_SHARE_MAX
    from knee_ctl.tools.identify_friction import IdentifyFrictionError, identify_friction

    if args.log is not None:
        error("identify", "--log: not with --friction (the friction experiments drive the scenario's rig in lockstep)")
        return 2
    share = 0.85 if args.share is None else args.share
    if not 0.0 <= share <= FRICTION_SHARE_MAX:
        error("identify", f"--share {share:g}: give a share between 0 and {FRICTION_SHARE_MAX:g} (at 1 or more a joint the hand lets go of would drift)")
        return 2
    try:
        found = identify_friction(_load(args), progress=step)
    except IdentifyFrictionError as e:
        error("identify", str(e))
        return 2
    if args.json:
        _print_json(
            {
                "joints": [
                    {"joint": j, "unit": "N·m, N·m·s/rad" if j < 2 else "N, N·s/m", "break_away": est.stiction_effort, "sliding": est.coulomb_effort, "viscous": est.viscous}
                    for j, est in enumerate(found.joints)
                ],
                "table_toml": found.table(share),
            }
        )
        return 0
    print("joint  break-away          sliding             viscous              (rig file: break-away, sliding, viscous)")
    for j, (est, true) in enumerate(zip(found.joints, found.truth, strict=True)):
        unit, vunit = ("N·m", "N·m·s/rad") if j < 2 else ("N", "N·s/m")
        print(f"{j:<7}{est.stiction_effort:<8.4g}{unit:<12}{est.coulomb_effort:<8.4g}{unit:<12}{est.viscous:<9.4g}{vunit:<12}({true.stiction_effort:g}, {true.coulomb_effort:g}, {true.viscous:g})")
    print()
    print(found.table(share), end="")
    return 0


def cmd_layout(args) -> int:
    if args.json:
        from knee_ctl import _native

        sizes = dict(_native.dpm_struct_sizes())
        _print_json(
            {
                "layout_version": _native.LAYOUT_VERSION,
                "struct_bytes": sizes,
                "fields": [{"struct": st, "field": name, "offset_bytes": off, "size_bytes": size, "type": ty} for st, name, off, size, ty in _native.dpm_layout()],
            }
        )
        return 0
    from knee_ctl.wire.layout_table import markdown

    print(markdown())
    return 0


def cmd_schema(args) -> int:
    """The scenario file's JSON Schema (for TOML editors) or, with --markdown, its reference."""
    from knee_ctl.config.reference import json_schema, markdown

    if args.markdown and args.json:
        error("knee-ctl schema", "--markdown and --json: give one (the JSON Schema is the default output)")
        return 2
    text = markdown() if args.markdown else json.dumps(json_schema(), indent=1, ensure_ascii=False) + "\n"
    if args.out is None:
        print(text, end="")
        return 0
    try:
        args.out.write_text(text, encoding="utf-8")
    except OSError as e:
        error("knee-ctl schema", f"--out {args.out}: cannot be written ({e.strerror}); check the folder")
        return 2
    console.print(f"[green]written:[/] {escape(str(args.out))}", highlight=False, soft_wrap=True)
    return 0


def cmd_bench(args) -> int:
    root = Path(__file__).resolve().parents[2]  # the checkout: knee_ctl/cli/main.py -> .
    if not (root / "bench" / "run.py").exists():
        console.print("[red]knee-ctl bench:[/] the benchmarks live in the source tree's bench/ folder; run from a checkout (make build)")
        return 2
    sys.path.insert(0, str(root))
    from bench.run import KINDS, run

    kinds = list(KINDS) if args.kind == "all" else [args.kind]
    with contextlib.nullcontext(None) if _rich_console().quiet else console.status("benchmarking") as status:
        result = run(kinds, args.out, progress=lambda k: status and status.update(f"benchmark: {k}"), quick=args.quick)
    print(json.dumps({k: v for k, v in result.items() if k in kinds or (args.kind in ("all", "jitter") and k == "compute_growth") or k == "machine"}, indent=1))
    console.print(f"[green]written:[/] {escape(str(args.out / 'bench.json'))}", highlight=False, soft_wrap=True)
    return 0


def cmd_mesh_from_slices(args) -> int:
    """A closed-volume scenario's boundary as a triangle mesh (marching cubes), for a `mesh` constraint."""
    from knee_ctl.config.scenario import build_arm, build_constraint
    from knee_ctl.constraint import GeometryError
    from knee_ctl.constraint.mesh_from_slices import frame_of, slices_mesh

    if args.out.suffix.lower() not in (".stl", ".obj", ".ply"):
        error("knee-ctl mesh-from-slices", f"--out {args.out}: give a file name ending .stl, .obj or .ply")
        return 2
    if not 0.05 <= args.step_mm <= 2.0:
        error("knee-ctl mesh-from-slices", f"--step-mm {args.step_mm:g}: give a grid step from 0.05 to 2 mm")
        return 2
    resolved = load(args.scenario)
    spec = resolved.constraint
    if spec["type"] != "closed-volume":
        error("knee-ctl mesh-from-slices", f'the scenario\'s constraint is a {spec["shape"]!r}; give one whose [constraint] type is "slices" (or "points", "circle")')
        return 2
    start = build_arm(resolved).forward(resolved.rig.q0)
    origin, rotation = frame_of(spec, float(start[2]))
    try:
        mesh = slices_mesh(build_constraint(resolved), origin, rotation, args.step_mm * 1e-3)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        mesh.export(str(args.out))
    except GeometryError as e:
        error("knee-ctl mesh-from-slices", str(e))
        return 2
    except OSError as e:
        error("knee-ctl mesh-from-slices", f"--out {args.out}: cannot be written ({e.strerror}); check the folder")
        return 2
    centre = [round(float(c) * 1e3, 3) for c in origin[:2]]
    if args.json:
        _print_json({"mesh": str(args.out), "faces": len(mesh.faces), "units": "mm", "centre_mm": centre, "rotation_deg": [0, 0, 0], "step_mm": args.step_mm})
        return 0
    console.print(
        f'written: {args.out} ({len(mesh.faces):,} faces); use it as [constraint] type = "mesh", units = "mm", centre_mm = {centre}, rotation_deg = [0, 0, 0]',
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="knee-ctl", description="Active-constraint controller for a hand-guided surgical robot (one process per role, meeting in iceoryx2 shared memory).")
    ap.add_argument("--version", action=_Version, help="show the version and exit")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser(
        "run",
        help="run the target, host and handpiece processes (and the live view) in real time on the simulated rig",
        description=(
            "Launch the target (Rust inner loop + simulated rig), the host (interpreter), the handpiece (CAN) and, with --live, the live view, "
            "each its own process, meeting only in iceoryx2 shared memory; "
            "stop at the end or on Ctrl-C with the robot in the safe state."
        ),
    )
    _common(p)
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
    p.add_argument("--port", type=_port, default=None, metavar="N", help="the live view's port (default: any free one), or without --live Foxglove's (0: any free one)")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser(
        "sim",
        help="run the same scenario in lockstep on simulated time",
        description="Step the same interpreter, law, sensor emulation and plant in one process on simulated time; bit-reproducible for a seed.",
    )
    _common(p)
    p.set_defaults(func=cmd_sim)
    p = sub.add_parser(
        "bench",
        help="benchmarks: loop jitter, DPM latency, host compute, lockstep speed, the processes in real runs, the cut's measure",
        description=(
            "Measure knee-ctl against a baseline run in the same benchmark (a cyclictest-style loop, a UNIX socket and a seqlock, the host period, a scipy simulation); "
            "write DIR/bench.json and histogram plots."
        ),
    )
    p.add_argument("kind", choices=("jitter", "dpm", "host", "sim", "processes", "build", "cut", "memory", "all"), help="which benchmark")
    _out(p, "output folder")
    p.add_argument("--quick", action="store_true", help="each benchmark at a small size (all of them in under a minute): the same figures from fewer samples")
    p.set_defaults(func=cmd_bench)
    p = sub.add_parser(
        "devices",
        help="run the emulated handpiece devices as their own process on a CAN bus",
        description=(
            "Run the emulated dead-man handle, spindle and e-stop of the scenario's [peripherals] on a CAN bus other processes reach; start `knee-ctl run --can SAME --devices external` beside it."
        ),
    )
    p.add_argument("--scenario", type=Path, default=None, help="scenario TOML file for the devices' scripts (default: the built-in one)")
    p.add_argument("--duration", type=_positive, default=None, metavar="SECONDS", help="stop after this long (default: run until Ctrl-C)")
    _can(p)
    p.set_defaults(func=cmd_devices)
    p = sub.add_parser(
        "reproduce",
        help="check our system against the thesis (chapter 4's equations, chapter 6's simulations, chapter 7's experiments)",
        description="Run the thesis reproductions in lockstep and write DIR/report.json (id, thesis, ours, unit, pass per check) and DIR/report.md.",
    )
    _out(p, "output folder")
    p.add_argument("--strict", action="store_true", help="exit 0 when every check passes or is a known difference whose cause the run measured (the report names them); else 1")
    p.add_argument("--chapter", action="append", choices=_chapters(), default=None, metavar="NAME", help=f"only this chapter's checks (again for more; one of {', '.join(_chapters())}; default: all)")
    p.add_argument("--quick", action="store_true", help="the quick case: 4 seeds where a check pairs seeds, the cuts at a third of their size (for a first look; the full report is the one to quote)")
    p.set_defaults(func=cmd_reproduce)
    p = sub.add_parser(
        "layout",
        help="print the shared-memory (DPM) layout as a Markdown table",
        description="Print every field of the DPM structs with its byte offset, size, type and unit, from the compiled layout.",
    )
    p.set_defaults(func=cmd_layout)
    p = sub.add_parser(
        "schema",
        help="print the scenario file's JSON Schema (for TOML editors) or its reference",
        description="Print the JSON Schema (draft-07) of a scenario file, generated from the typed schema in knee_ctl/config/schema.py, "
        "for TOML editors (Taplo, Even Better TOML: point their schema setting at the file); "
        "--markdown prints the scenario reference of docs/scenario.md instead.",
    )
    p.add_argument("--out", type=Path, default=None, metavar="FILE", help="write it to FILE (default: standard output)")
    p.add_argument("--markdown", action="store_true", help="the scenario reference as a Markdown table instead of the JSON Schema")
    p.set_defaults(func=cmd_schema)
    p = sub.add_parser(
        "mesh-from-slices",
        help="turn a scenario's slices constraint into a triangle mesh (STL, OBJ, PLY) for a mesh constraint",
        description="Marching cubes (scikit-image) on the signed distance of the scenario's closed-volume constraint (its slices, 5.1.1); the mesh is written in mm in the constraint's frame.",
    )
    p.add_argument("scenario", type=Path, help="scenario TOML file whose [constraint] is slices (or points, circle)")
    p.add_argument("--out", type=Path, required=True, metavar="FILE", help="the mesh file: .stl, .obj or .ply")
    p.add_argument("--step-mm", type=float, default=0.5, help="the marching-cubes grid step, mm (default 0.5)")
    p.set_defaults(func=cmd_mesh_from_slices)
    add_commands(sub)
    add_tool_commands(sub)
    add_registration_commands(sub)
    p = sub.add_parser(
        "identify",
        help="estimate a joint's J, B and Coulomb friction from step responses (4.2.1)",
        description=(
            "Run the step experiments of 4.2.1 (a P loop stepping θ_d) on the simulated one-link rig, or read a recorded run with --log, and fit eq. "
            "4.78 (J θ̈ + B θ̇ + K_p θ = K_p θ_d − τ_f) by least squares to the rise to the first peak. The two steps are sized so that "
            "K_p·step stays within 90 %% of the DAC's full scale at any K_p; a log without one step response from rest is refused, naming why."
        ),
    )
    p.add_argument("--kp", type=_positive_in("N·m/rad"), default=100.0, help="K_p of the step experiment, N·m/rad (default 100)")
    p.add_argument("--log", type=Path, default=None, metavar="RUN", help="a recorded run folder instead of the simulated rig (joint 0, one step)")
    p.add_argument(
        "--friction",
        action="store_true",
        help="instead: every joint's break-away and sliding friction and viscous damping on the scenario's rig (lockstep), and the [friction_compensation] table to paste",
    )
    p.add_argument("--scenario", type=Path, default=None, help="with --friction: the scenario whose rig is measured (default: the built-in one)")
    p.add_argument("--share", type=float, default=None, help="with --friction: the share the printed table cancels (default 0.85)")
    p.set_defaults(func=cmd_identify)
    p = sub.add_parser(
        "stability",
        help="map the inner loop's stability over (Ts2, K_p, K_d), or with --wall the wall's over (k, b)",
        description=(
            "Eigenvalues of the sampled PD loop with its computation delay (Rust, faer) for a joint of given inertia; "
            "writes DIR/stability.json and DIR/stability.png. Defaults: joint 2 of Table 6.1 (M = 0.0132 kg·m²). "
            "With --wall: the wall rendered at the inner rate along its normal, at the scenario's lightest boundary point "
            "(m_n = 1/(nᵀ J M⁻¹ Jᵀ n)) with the strategy's zone-III gains, over the wall's stiffness and damping, "
            "at the scenario's Ts2 (or --ts2-us) and target.compute_delay_ticks (or --delay); the scenario's and the default gains marked "
            "(docs/wall.md, Stability of the wall)."
        ),
    )
    p.add_argument("--wall", action="store_true", help="map the wall's gains (k, b) instead of a joint's (K_p, K_d)")
    p.add_argument("--scenario", type=Path, default=None, help="with --wall: the scenario TOML file (default: the built-in one)")
    p.add_argument("--stiffness-max", type=_positive_in("N/m", 1e9), default=1.0e6, metavar="N_PER_M", help="with --wall: the map's largest k, N/m (default 1e6, the target's bound)")
    p.add_argument("--damping-max", type=_positive_in("N·s/m", 1e9), default=1000.0, metavar="N_S_PER_M", help="with --wall: the map's largest b, N·s/m (default 1000)")
    p.add_argument("--inertia", type=_positive_in("kg·m²"), default=0.0132, help="joint inertia, kg·m² (default 0.0132)")
    p.add_argument("--viscous", type=float, default=0.0, help="viscous friction, N·m·s/rad (default 0)")
    p.add_argument("--ts2-us", type=_floats, default=None, metavar="LIST", help="inner periods, µs, comma-separated (default: 100 to 5000; with --wall the scenario's Ts2)")
    p.add_argument("--kp", type=_floats, default=[100, 200, 400, 700, 1000, 1350, 2000, 3000], metavar="LIST", help="K_p values, N·m/rad")
    p.add_argument("--kd", type=_floats, default=[2.7, 10.8], metavar="LIST", help="K_d values, N·m·s/rad")
    p.add_argument(
        "--delay",
        type=float,
        default=None,
        metavar="TICKS",
        help="computation delay in samples, whole or not, 0 to 2 (default: the scenario's target.compute_delay_ticks, 0, the model the lockstep runs; 1: a DSP that writes at the next tick)",
    )
    p.add_argument("--velocity-filter-hz", type=float, default=None, help="low-pass on the velocity estimate (default none)")
    p.add_argument(
        "--theta2-deg",
        type=_angles,
        default=None,
        metavar="LIST",
        help="the coupled arm's elbow angles scanned for the worst radius, degrees 0 to 180 (default 0 to 180 by 5; 90: the thesis's configuration)",
    )
    _out(p, "output folder")
    p.set_defaults(func=cmd_stability)
    for name, command in sub.choices.items():
        command.add_argument("-v", "--verbose", action="count", default=0, help="say each step (-vv: debug detail too)")
        command.add_argument("-q", "--quiet", action="store_true", help="only errors and the result (no progress, notes or warnings)")
        if name in JSON_COMMANDS and not any("--json" in a.option_strings for a in command._actions):
            command.add_argument("--json", action="store_true", help="print the result as JSON on standard output (units in the keys)")
    return ap


#: The commands that print a result, and so take --json (devices prints none: it serves a bus).
JSON_COMMANDS = (
    "run",
    "sim",
    "bench",
    "reproduce",
    "registration-study",
    "layout",
    "schema",
    "mesh-from-slices",
    "export",
    "plot",
    "report",
    "calibrate",
    "sweep",
    "breakaway",
    "identify",
    "stability",
)


def _unknown_command(argv: list[str], commands: list[str]) -> str | None:
    """'did you mean' for a misspelled command, before argparse's list of every choice."""
    import difflib

    first = next((a for a in argv if not a.startswith("-")), None)
    if first is None or first in commands or any(a in ("-h", "--help", "--version") for a in argv[: argv.index(first)]):
        return None
    close = difflib.get_close_matches(first, commands, n=3, cutoff=0.6)
    hint = f"did you mean {' or '.join(repr(c) for c in close)}?" if close else "`knee-ctl --help` lists the commands"
    return f"{first!r} is not a knee-ctl command; {hint}"


def _complete(parser: argparse.ArgumentParser) -> None:
    """Shell completion (argcomplete): only when the shell asks, so a command pays nothing."""
    if "_ARGCOMPLETE" not in os.environ:
        return
    try:
        import argcomplete
    except ModuleNotFoundError:
        return  # completion is the optional [completion] extra
    argcomplete.autocomplete(parser)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    _complete(parser)
    argv = sys.argv[1:] if argv is None else argv
    sub = next(a for a in parser._actions if a.dest == "command")
    if (unknown := _unknown_command(argv, list(sub.choices or ()))) is not None:
        print(f"knee-ctl: {unknown}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    from knee_ctl.log import configure, level_of

    configure("knee-ctl", level_of(args.verbose, args.quiet))
    _rich_console().quiet = args.quiet
    log.log(STEP, "knee-ctl %s %s", args.command, " ".join(argv[1:]))
    if args.command in OUT_DIR_COMMANDS:
        if args.out is None:
            args.out = fresh_out(args.command, getattr(args, "scenario", None))
            console.print(f"[green]{args.command} folder:[/] {escape(str(args.out))}", soft_wrap=True, highlight=False)
        if (problem := out_dir_problem(Path(args.out)) or (None if args.force else out_dir_taken(Path(args.out)))) is not None:
            error(f"knee-ctl {args.command}", problem)
            return 2
    from knee_ctl.peripherals.bus import CanOpenError

    try:
        return args.func(args)
    except ScenarioError as e:
        from knee_ctl.config.errors import problems_of

        for line in problems_of(e):  # each problem of the file its own line
            error("scenario error", line)
        return 2
    except CanOpenError as e:
        error("CAN error", str(e))
        return 2
    except ModuleNotFoundError as e:
        from knee_ctl.extras import MODULE_EXTRA, missing

        if (e.name or "").split(".")[0] not in MODULE_EXTRA:
            raise
        error(f"knee-ctl {args.command}", missing(e, "this scenario" if getattr(args, "scenario", None) else ""))
        return 1
    except KeyboardInterrupt:
        console.print("[yellow]interrupted[/]")
        return 130
    except BrokenPipeError:
        # The reader went away (`knee-ctl layout | head`): no traceback, and no second error
        # when Python flushes stdout at exit. 141 is 128 + SIGPIPE, as a shell tool reports it.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
