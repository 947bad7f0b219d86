"""The ``knee-ctl export``, ``plot`` and ``report`` commands, for a finished run folder.

``knee_ctl.cli.main`` registers them with ``add_commands(sub)``. Each handler checks RUN before
doing anything and answers a bad one with a single line naming the folder and what is
missing, and exit code 2 (as the run commands do for a bad scenario); a file that cannot be
written gives exit code 1. The paths written go to stdout, one a line, so they can be piped.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

_RUN_HELP = "run folder written by knee-ctl run or knee-ctl sim (summary.json, telemetry.npz, ...)"


def _fail(command: str, message: str) -> None:
    print(f"knee-ctl {command}: {message}", file=sys.stderr)


def _guarded(command: str, also: tuple[str, ...], work: Callable[[argparse.Namespace], list[Path]]) -> Callable[[argparse.Namespace], int]:
    """A handler: checks RUN, runs `work`, prints what it wrote; errors become one line."""

    def handler(args: argparse.Namespace) -> int:
        from knee_ctl.run_folder.read import RunFolderError, check_run_folder
        from knee_ctl.run_folder.salvage import ensure_summary

        note = ensure_summary(Path(args.run)) if Path(args.run).is_dir() else None  # a killed launcher's run
        if note:
            _fail(command, note)
        problem = check_run_folder(args.run, also)
        if problem:
            _fail(command, problem)
            return 2
        try:
            written = work(args)
        except RunFolderError as e:
            _fail(command, str(e))
            return 2
        except ModuleNotFoundError as e:
            from knee_ctl.extras import missing

            _fail(command, missing(e))
            return 1
        except OSError as e:
            _fail(command, f"cannot write into {args.run}: {e.strerror or e} ({e.filename or args.run})")
            return 1
        if getattr(args, "json", False):
            print(json.dumps({"written": [str(p) for p in written]}, indent=1))
            return 0
        for path in written:
            print(path)
        return 0

    handler.__name__ = f"cmd_{command}"
    return handler


def _export(args: argparse.Namespace) -> list[Path]:
    both = not (args.csv or args.mcap or args.mesh)
    written: list[Path] = []
    if args.mcap or both:
        from knee_ctl.run_folder.export_mcap import write_mcap

        written.append(write_mcap(args.run))
    if args.csv or both:
        from knee_ctl.run_folder.export import export_csv

        written += export_csv(args.run)
    if args.mesh or (both and (Path(args.run) / "workpiece.npz").is_file()):
        from knee_ctl.run_folder.export import export_cut_mesh

        written.append(export_cut_mesh(args.run, args.mesh or "ply"))
    return written


def _plot(args: argparse.Namespace) -> list[Path]:
    from knee_ctl.run_folder.plots import plot_run

    return plot_run(args.run)


def _report(args: argparse.Namespace) -> list[Path]:
    from knee_ctl.run_folder.report import write_report

    return [write_report(args.run)]


cmd_export = _guarded("export", (), _export)
cmd_plot = _guarded("plot", ("scenario.json",), _plot)
cmd_report = _guarded("report", ("scenario.json",), _report)


def add_commands(subparsers) -> None:
    """Adds ``export``, ``plot`` and ``report`` to a parser's subparsers."""
    p = subparsers.add_parser(
        "export",
        help="write a run's log as MCAP (Foxglove, PlotJuggler) and CSV",
        description=(
            "Write RUN/export.mcap (the tables written after the fact, for folders without the run.mcap recorded during the run: "
            "every tick on /knee/state, every host cycle on /knee/host_cycle, the summary on /knee/summary; "
            "JSON with a JSON Schema per channel, units in its descriptions) and RUN/telemetry.csv, RUN/host_cycles.csv (header with units); "
            "for a run that cut a workpiece, RUN/cut.ply or RUN/cut.stl: the surface it left, in mm in the base frame, the PLY with each vertex's deviation from the plan (deviation_mm, "
            "> 0 past it), a flag for the cut surface (cut) and a colour. Without --csv, --mcap or --mesh, all that the folder has."
        ),
    )
    p.add_argument("run", type=Path, metavar="RUN", help=_RUN_HELP)
    p.add_argument("--csv", action="store_true", help="write telemetry.csv and host_cycles.csv")
    p.add_argument("--mcap", action="store_true", help="write export.mcap")
    p.add_argument("--mesh", choices=("ply", "stl"), help="write the cut's surface as cut.ply (with the deviation per vertex) or cut.stl")
    p.set_defaults(func=cmd_export)

    p = subparsers.add_parser(
        "plot",
        help="draw a run's plots as PNGs in its folder",
        description=(
            "Draw the thesis's plots of RUN into RUN: hand force and cutter displacement against time per axis (Figs. 7.11-7.13), the strategy's gains against position (Fig. 5.7), timing histograms; "
            "xy.png (Figs. 6.4, 7.14) is kept as the run wrote it. Needs RUN/scenario.json."
        ),
    )
    p.add_argument("run", type=Path, metavar="RUN", help=_RUN_HELP)
    p.set_defaults(func=cmd_plot)

    p = subparsers.add_parser(
        "report",
        help="write a one-page HTML report of a run",
        description="Write RUN/report.html: the summary, every plot (embedded, so the page can be mailed on its own) and the configuration. Draws the plots first. Needs RUN/scenario.json.",
    )
    p.add_argument("run", type=Path, metavar="RUN", help=_RUN_HELP)
    p.set_defaults(func=cmd_report)
