"""The ``knee-ctl calibrate``, ``knee-ctl sweep`` and ``knee-ctl breakaway`` commands.

``knee_ctl.cli.main`` registers them with ``add_commands(sub)``. Options are checked here, at the
edge: a bad one is answered with a single line on stderr naming the flag (or the grid key,
file, line and column) and exit code 2, before anything runs. A sweep that starts but cannot
finish (scheduler unreachable, a worker died, a case failed) exits 1. Results go to stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def _fail(command: str, message: str, code: int = 2) -> int:
    print(f"knee-ctl {command}: {' '.join(str(message).split())}", file=sys.stderr)
    return code


# ---------------------------------------------------------------------------------------
# calibrate


def _calibration_text(cal) -> str:
    from knee_ctl.calibration.force_sensor import rig_toml

    cmp = cal.comparison()
    k, v = cal.xy.k, cal.xy.offset
    lines = [
        f"two-axis sensor (B.1, F = K V + v), method {cal.xy.method}, {cal.xy.source}, {cal.xy.rows} rows:",
        f"  K  = [[{k[0, 0]:.4f}, {k[0, 1]:.4f}], [{k[1, 0]:.4f}, {k[1, 1]:.4f}]] gw/code    B.4: {cmp['B.4']['printed']['k_xy_gw_per_code']}",
        f"  v  = [{v[0]:.3f}, {v[1]:.3f}] gw                                   B.4: {cmp['B.4']['printed']['offset_xy_gw']}",
        f"  residuals F - (K V + v): RMS {cal.xy.rms_gw[0]:.2f}, {cal.xy.rms_gw[1]:.2f} gw; max {cal.xy.max_abs_gw[0]:.2f}, {cal.xy.max_abs_gw[1]:.2f} gw",
        f"z-axis sensor (B.5, F_z = K_z V_z + v_z), method {cal.z.method}, {cal.z.source}, {cal.z.rows} rows:",
        f"  K_z = {float(cal.z.k):.4f} gw/code, v_z = {float(cal.z.offset):.3f} gw",
    ]
    if cal.z.inverse:
        lines.append(
            f"  as B.6 prints its numbers (V_z = a F_z + c): a = {cal.z.inverse['slope_code_per_gw']:.4f}, c = {cal.z.inverse['intercept_code']:.3f}"
            f"    B.6: {cmp['B.6']['printed']['slope']}, {cmp['B.6']['printed']['intercept']}"
        )
    lines.append(f"  residuals F_z - (K_z V_z + v_z): RMS {float(cal.z.rms_gw):.2f} gw; max {float(cal.z.max_abs_gw):.2f} gw")
    if cal.xy.method == "thesis":
        lines.append("notes:")
        lines += [f"  - {n}" for n in cmp["notes"]]
    lines.append("")
    lines.append(rig_toml(cal).rstrip())
    return "\n".join(lines)


def cmd_calibrate(args: argparse.Namespace) -> int:
    from knee_ctl.calibration.force_sensor import Calibration, CalibrationError, fit_xy, fit_z, read_table, rig_toml

    fits: dict[str, Any] = {}
    for flag, kind, path, fit in (("--x-table", "xy", args.x_table, fit_xy), ("--z-table", "z", args.z_table, fit_z)):
        try:
            fits[kind] = fit(read_table(path, kind), args.method)
        except CalibrationError as e:
            return _fail("calibrate", f"{flag}: {e}")
    cal = Calibration(fits["xy"], fits["z"])
    if args.toml:
        print(rig_toml(cal), end="")
    elif args.json:
        print(json.dumps(cal.to_dict(), indent=1))
    else:
        print(_calibration_text(cal))
    return 0


# ---------------------------------------------------------------------------------------
# sweep


def cmd_sweep(args: argparse.Namespace) -> int:
    from knee_ctl.tools.sweep import SweepError, SweepRunError, over_seeds, over_seeds_table, parse_grid_arg, results_table, sweep

    grid: dict[str, list[Any]] = {}
    for text in args.grid or []:
        try:
            key, values = parse_grid_arg(text)
        except SweepError as e:
            return _fail("sweep", f"--grid: {e}")
        if key in grid:
            return _fail("sweep", f"--grid: {key} is given twice; list all its values in one --grid {key}=V1,V2,...")
        grid[key] = values
    if not grid:
        return _fail("sweep", "--grid: give at least one KEY=V1,V2,... (e.g. --grid rates.ts1_ms=5,10)")
    # Only the text → number conversion here: sweep() checks the ranges (SweepError, below).
    try:
        duration = None if args.duration is None else float(args.duration)
    except ValueError:
        return _fail("sweep", f"--duration: {args.duration!r} is not a number of seconds")
    try:
        workers = None if args.workers is None else int(args.workers)
    except ValueError:
        return _fail("sweep", f"--workers: {args.workers!r} is not a whole number")
    try:
        rows = sweep(args.scenario, grid, duration, workers, args.out, scheduler=args.scheduler, progress=not args.quiet)
    except SweepRunError as e:
        return _fail("sweep", f"--{e.option}: {e}", 1)
    except SweepError as e:
        return _fail("sweep", f"--{e.option}: {e}")
    if args.json:
        print(json.dumps({"cases": rows, "sweep_json": str(Path(args.out) / "sweep.json")}, indent=1, default=str))
    else:
        from rich.console import Console

        console = Console(width=None if sys.stdout.isatty() else 200, emoji=False)
        console.print(results_table(rows, list(grid)))
        if "seed" in grid:
            others = [k for k in grid if k != "seed"]
            console.print(over_seeds_table(over_seeds(rows, others), others))
    if not args.quiet:
        print(f"written: {Path(args.out) / 'sweep.json'}, {Path(args.out) / 'sweep.csv'}", file=sys.stderr)
    failed = [r for r in rows if r["error"]]
    if failed:
        return _fail("sweep", f"{len(failed)} of {len(rows)} cases failed; the first, case {failed[0]['case']}: {failed[0]['error']}", 1)
    return 0


def cmd_breakaway(args: argparse.Namespace) -> int:
    from knee_ctl.config.load import with_strategy
    from knee_ctl.strategies import NAMES
    from knee_ctl.tools.breakaway import DIRECTIONS_DEG, every_direction, worst

    names = args.strategy or list(NAMES)
    unknown = [n for n in names if n not in NAMES]
    if unknown:
        return _fail("breakaway", f"--strategy {unknown[0]}: not a strategy; give one of {', '.join(NAMES)}")
    if not 0.0 < args.rate <= 100.0:
        return _fail("breakaway", f"--rate {args.rate}: give a ramp between 0 and 100 N/s")
    if not 1 <= args.directions <= 36:
        return _fail("breakaway", f"--directions {args.directions}: give 1 to 36 (evenly spaced from +x; default 6)")

    directions = DIRECTIONS_DEG if args.directions == 6 else tuple(360.0 * i / args.directions for i in range(args.directions))
    if args.json:
        rows = []
        for name in names:
            found = every_direction(with_strategy(name, args.scenario), directions, rate_n_per_s=args.rate)
            b = worst(found)
            rows.append(
                {"strategy": name, "worst_breakaway_force_n": b.force_n, "worst_direction_deg": b.direction_deg, "breakaway_force_n_by_direction": {f"{f.direction_deg:g}": f.force_n for f in found}}
            )
        print(json.dumps(rows, indent=1))
        return 0
    print(f"strategy              worst breakaway force (sensor), N   direction   over {len(directions)} directions, N")
    for name in names:
        found = every_direction(with_strategy(name, args.scenario), directions, rate_n_per_s=args.rate)
        b = worst(found)
        shown = "did not move up to 10 N" if b.force_n is None else f"{b.force_n:.2f}"
        moved = [f.force_n for f in found if f.force_n is not None]
        spread = f"{min(moved):.2f}–{max(moved):.2f}" if moved else "none moved"
        print(f"{name:<22}{shown:<36}{b.direction_deg:>5.0f}°      {spread}")
    return 0


def add_commands(subparsers) -> None:
    """Adds ``calibrate``, ``sweep`` and ``breakaway`` to a parser's subparsers."""
    p = subparsers.add_parser(
        "calibrate",
        help="fit the force sensors' models (Appendix B) by least squares; print a rig file's [io.force]",
        description=(
            "Fit the two-axis force sensor's F = K V + v (eq. B.1) and the z-axis sensor's F_z = K_z V_z + v_z (B.5) to "
            "tables of applied forces (gram-weight) and ADC codes, by least squares as Appendix B does; compare with B.4 "
            "and B.6; print the coefficients, residuals and a TOML [io.force] table for a rig file. Without tables, the "
            "thesis's Tables B.1 and B.2 (shipped)."
        ),
    )
    p.add_argument("--x-table", type=Path, default=None, metavar="CSV", help="two-axis readings: CSV with columns fx_gw, fy_gw, vx_code, vy_code (default: the thesis's Table B.1)")
    p.add_argument("--z-table", type=Path, default=None, metavar="CSV", help="z-axis readings: CSV with columns fz_gw, vz_code (default: the thesis's Table B.2)")
    p.add_argument(
        "--method",
        choices=("thesis", "direct"),
        default="thesis",
        help="thesis: fit V on F per loading axis (B.2/B.3) and invert, as the thesis does (default); direct: 2-D least squares of F on V (B.1)",
    )
    out = p.add_mutually_exclusive_group()
    out.add_argument("--toml", action="store_true", help="print only the [io.force] table (to paste into a rig file)")
    out.add_argument("--json", action="store_true", help="print everything as JSON, with the residual of every row")
    p.set_defaults(func=cmd_calibrate)

    p = subparsers.add_parser(
        "sweep",
        help="run a grid of lockstep scenarios in parallel; tabulate penetration, speed, safe states",
        description=(
            "Run every combination of the --grid values on a scenario in lockstep (knee-ctl sim), in parallel processes or on "
            "a Dask cluster, and write DIR/sweep.json, DIR/sweep.csv and one run folder per case (DIR/caseNNN). Every case is "
            "validated before any runs. Runs without the CAN handpiece unless the grid sets peripherals.can."
        ),
    )
    p.add_argument("--scenario", type=Path, default=None, metavar="FILE", help="base scenario TOML (default: the built-in thesis scenario)")
    p.add_argument(
        "--grid",
        action="append",
        metavar="KEY=V1,V2,...",
        help="a dotted path into the scenario TOML and its values, e.g. rates.ts1_ms=5,10 or "
        "strategy.kp_boundary=[1350,1350,40000],[900,900,40000]; repeat for more keys (the cases are their product)",
    )
    p.add_argument("--duration", default=None, metavar="S", help="simulated seconds per case (default: the scenario's duration_s)")
    p.add_argument("--workers", default=None, metavar="N", help="parallel processes (default: one per CPU; ignored with --scheduler)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="run on an existing Dask cluster, e.g. tcp://10.0.0.5:8786 (needs dask[distributed]; workers must see --out)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="output folder (default: a fresh folder under runs/ named by the time and the scenario, printed)")
    p.add_argument("--force", action="store_true", help="write into --out even if it already holds files (they are replaced)")
    p.set_defaults(func=cmd_sweep)

    p = subparsers.add_parser(
        "breakaway",
        help="the hand force that starts the cutter moving in zone I, per strategy (lockstep)",
        description=(
            "Ramp eq. 5.49's spring hand from rest in the free zone, in lockstep, and print the force sensor's reading when "
            "the cutter has moved 0.1 mm: the breakaway force the thesis reports in 7.3 (3.5 N implicit, 0.5 N modified damping)."
        ),
    )
    p.add_argument("--scenario", type=Path, default=None, metavar="FILE", help="scenario TOML (default: the built-in thesis scenario)")
    p.add_argument("--strategy", action="append", metavar="NAME", help="a strategy to measure (repeat; default: every one)")
    p.add_argument("--rate", type=float, default=2.0, metavar="N_PER_S", help="the hand force's ramp, N/s (default 2)")
    p.add_argument("--directions", type=int, default=6, metavar="N", help="ramp along N directions evenly spaced from +x and report the worst (default 6)")
    p.set_defaults(func=cmd_breakaway)
