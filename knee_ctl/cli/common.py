"""What every ``knee-ctl`` command shares: the console on stderr, the one-line error, the run
folder's --out, the option types that name their unit, the scenario with the command line's
overrides, and the progress bar.

Only the standard library is imported here (rich, msgspec and the scenario on first use), so
that ``--help`` and ``--version`` answer at once.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from knee_ctl.config.errors import ScenarioError

T = TypeVar("T")

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress


@cache
def rich_console() -> Console:
    """No emoji codes (a file named `:x:.toml` prints as such); user text is escaped or
    printed with markup=False where it is printed."""
    from rich.console import Console

    return Console(stderr=True, emoji=False)


class _Console:
    """rich's Console on stderr, made on first use."""

    def __getattr__(self, name: str) -> Any:
        return getattr(rich_console(), name)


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


def error(prefix: str, message: str) -> None:
    """One line on stderr, never wrapped (scripts and tests read it); -q does not hide it."""
    if rich_console().quiet:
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


def add_out(p: argparse.ArgumentParser, what: str = "run folder") -> None:
    """--out and --force of a command that writes a folder: by default a fresh one under runs/."""
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help=f"{what} (default: a fresh folder under runs/ named by the time and the scenario, printed)")
    p.add_argument("--force", action="store_true", help="write into --out even if it already holds files (they are replaced)")


def positive_in(unit: str, most: float = 1e6):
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


def positive_seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (v > 0 and v < 1e6):
        raise argparse.ArgumentTypeError(f"{text}: give a positive number of seconds")
    return v


def comma_list(text: str, parse: Callable[[str], T], ok: Callable[[T], bool], what: str, bounds: str) -> list[T]:
    """An option's list, comma-separated: each item parsed by `parse`, all of them `ok`; the
    message says what to give (`what`) and within which `bounds`."""
    try:
        v = [parse(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give {what} separated by commas") from None
    if not v or not all(ok(x) for x in v):
        raise argparse.ArgumentTypeError(f"{text!r}: give {bounds}")
    return v


def positive_floats(text: str) -> list[float]:
    return comma_list(text, float, lambda x: 0 < x < 1e9, "numbers", "positive numbers")


def elbow_angles(text: str) -> list[float]:
    return comma_list(text, float, lambda x: 0.0 <= x <= 180.0, "angles in degrees", "elbow angles from 0 to 180° (M(q) depends on cos θ2, so these cover every configuration)")


def port_number(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{text}: give a port from 1 to 65535, or 0 for any free one")
    return v


def add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", type=Path, default=None, help="scenario TOML file (default: the built-in thesis scenario)")
    p.add_argument("--duration", type=positive_seconds, default=None, metavar="SECONDS", help="run length (default: the scenario's duration_s)")
    add_out(p)
    add_can(p)
    p.add_argument(
        "--devices", choices=("emulated", "external"), default=None, help="handpiece devices: emulated in the handpiece process, or external (real ones, or `knee-ctl devices` in another process)"
    )


def add_can(p: argparse.ArgumentParser) -> None:
    p.add_argument("--can", default=None, metavar="INTERFACE:CHANNEL", help="the handpiece's CAN bus, e.g. virtual:knee, udp_multicast:239.74.163.2, socketcan:can0 (default: the scenario's)")


def scenario_of(args):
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


def progress_bar(duration: float | None, out: Console | None = None) -> Progress:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    out = out or rich_console()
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


def always(text: str) -> None:
    """A line the user needs even with -q (the URL to open)."""
    print(text, file=sys.stderr, flush=True)


def print_json(value: Any) -> None:
    print(json.dumps(value, indent=1, ensure_ascii=False))


def print_summary(summary: dict, out: Path, as_json: bool = False) -> None:
    print(json.dumps({**summary, "run_folder": str(out)} if as_json else summary, indent=2))
    console.print(f"[green]run folder:[/] {escape(str(out))}  (run.mcap, summary.json, telemetry.npz, host_cycles.npz, can.asc, xy.png)", soft_wrap=True)
