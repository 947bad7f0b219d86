"""The ``knee-ctl registration-study`` command: the registration's accuracy over seeds, points
and sensor noise, the fit run on simulated touches (docs/registration.md)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

from knee_ctl.cli.common import comma_list

#: The study's bone when no scenario is given: an adult tibia, the plateau 3 mm below the
#: cutter's start height, within the arm's reach.
TIBIA = {"model": "material", "voxel_mm": 0.2, "workpiece": {"kind": "tibia", "position_mm": [150.0, 157.0, -3.0]}}


def _ints(text: str) -> list[int]:
    return comma_list(text, int, lambda x: x >= 1, "whole numbers (e.g. 6,10,20)", "at least one positive whole number")


def _floats(text: str) -> list[float]:
    return comma_list(text, float, lambda x: x >= 0, "numbers (e.g. 0,0.05)", "at least one number, none negative")


def cmd_registration_study(args: argparse.Namespace) -> int:
    from knee_ctl.config import resolved as r
    from knee_ctl.config.scenario import ScenarioError, load
    from knee_ctl.registration.study import run_study, write_plot

    try:
        res = load(args.scenario) if args.scenario else load(None, {"cutting": TIBIA})
    except ScenarioError as e:
        print(f"knee-ctl registration-study: {e}", file=sys.stderr)
        return 2
    if not isinstance(res.cutting, r.MaterialCuttingConfig) or isinstance(res.cutting.workpiece, r.BlockConfig | r.GridConfig):
        print("knee-ctl registration-study: the scenario's [cutting] must be the material model with a femur or tibia workpiece (the bone to register)", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    out = run_study(res.cutting, seeds=args.seeds, landmarks=args.landmarks, points=args.points, noise_mm=args.noise_mm, progress=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "registration_study.json").write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    write_plot(out, args.out / "registration_tre.png")
    if getattr(args, "json", False):
        print(json.dumps(out))
        return 0
    for row in out["cases"]:
        s = row["summary"]
        print(
            f"{row['surface_points']:3d} points, noise {row['noise_mm']:.3f} mm: TRE max p95 {s['tre_max_p95_mm']:.3f} mm, median {s['tre_max_median_mm']:.3f} mm; "
            f"fit RMS median {s['fit_rms_median_mm']:.3f} mm; checkpoint max {s['checkpoint_max_mm']:.3f} mm; refused {s['refused']} of {s['seeds']}"
        )
    logging.getLogger(__name__).info("written: %s, %s (%.0f s)", args.out / "registration_study.json", args.out / "registration_tre.png", time.monotonic() - t0)
    return 0


def add_commands(subparsers) -> None:
    p = subparsers.add_parser(
        "registration-study",
        help="the registration's TRE over seeds, surface points and sensor noise (the fit on simulated touches)",
        description=(
            "For each seed, the bone displaced within 5 mm and 5 degrees (the rig voxelises it there), landmarks touched where the eye finds them "
            "(1 mm), surface points touched by a ball probe that stops against the bone, the fit (Kabsch, then ICP), a checkpoint, and the TRE over "
            "the planned cut (the bone's section 8 mm under its frame's origin) against the true pose. The fit runs on simulated touches, not a "
            "full run per seed. Writes DIR/registration_study.json and DIR/registration_tre.png."
        ),
    )
    p.add_argument("--scenario", type=Path, default=None, metavar="FILE", help="a scenario with a femur or tibia workpiece (default: an adult tibia)")
    p.add_argument("--seeds", type=int, default=32, metavar="N", help="seeds per case (default 32)")
    p.add_argument("--landmarks", type=int, default=4, metavar="N", help="paired landmarks, 3-6 (default 4)")
    p.add_argument("--points", type=_ints, default=[20], metavar="N1,N2,...", help="surface points per case (default 20)")
    p.add_argument("--noise-mm", type=_floats, default=[0.0], metavar="S1,S2,...", help="added Gaussian noise per axis on each touch, mm (default 0: the rig's sensors alone)")
    p.add_argument("--out", type=Path, default=Path("runs/registration"), metavar="DIR", help="output folder (default: runs/registration)")
    p.set_defaults(func=cmd_registration_study)
