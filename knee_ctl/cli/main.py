"""The ``knee-ctl`` command line: the parser of every command (each module of ``knee_ctl.cli``
adds its own) and ``main``, which runs one.

Only the standard library is imported before the command is known (rich, numpy, the scenario
and the extension on first use), so that ``--help`` and ``--version`` answer at once.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any, NoReturn

from knee_ctl.cli import info, run, thesis
from knee_ctl.cli.common import OUT_DIR_COMMANDS, STEP, console, error, escape, fresh_out, log, out_dir_problem, out_dir_taken, rich_console
from knee_ctl.cli.registration import add_commands as add_registration_commands
from knee_ctl.cli.run_folder import add_commands as add_run_folder_commands
from knee_ctl.cli.tools import add_commands as add_tool_commands
from knee_ctl.config.errors import ScenarioError


class _Version(argparse.Action):
    """--version, the installed version read only when asked for."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS, **kw: Any):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kw)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option_string: str | None = None) -> NoReturn:
        import knee_ctl

        print(f"knee-ctl {knee_ctl.__version__}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="knee-ctl", description="Active-constraint controller for a hand-guided surgical robot (one process per role, meeting in iceoryx2 shared memory).")
    ap.add_argument("--version", action=_Version, help="show the version and exit")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (run.add_commands, thesis.add_commands, info.add_commands, add_run_folder_commands, add_tool_commands, add_registration_commands):
        add(sub)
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
    rich_console().quiet = args.quiet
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
