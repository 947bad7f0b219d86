"""The commands that describe or measure the product: ``bench`` (loop jitter, DPM latency,
host compute and more, against baselines in the same run), ``layout`` (the DPM's layout),
``schema`` (the scenario file's JSON Schema or reference) and ``mesh-from-slices``."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

from knee_ctl.cli.common import (
    add_out,
    console,
    error,
    escape,
    load,
    print_json,
    rich_console,
)


def cmd_bench(args) -> int:
    root = Path(__file__).resolve().parents[2]  # the checkout: knee_ctl/cli/info.py -> .
    if not (root / "bench" / "run.py").exists():
        console.print("[red]knee-ctl bench:[/] the benchmarks live in the source tree's bench/ folder; run from a checkout (make build)")
        return 2
    sys.path.insert(0, str(root))
    from bench.run import KINDS, run

    kinds = list(KINDS) if args.kind == "all" else [args.kind]
    with contextlib.nullcontext(None) if rich_console().quiet else console.status("benchmarking") as status:
        result = run(kinds, args.out, progress=lambda k: status and status.update(f"benchmark: {k}"), quick=args.quick)
    print(json.dumps({k: v for k, v in result.items() if k in kinds or (args.kind in ("all", "jitter") and k == "compute_growth") or k == "machine"}, indent=1))
    console.print(f"[green]written:[/] {escape(str(args.out / 'bench.json'))}", highlight=False, soft_wrap=True)
    return 0


def cmd_layout(args) -> int:
    if args.json:
        from knee_ctl import _native

        sizes = dict(_native.dpm_struct_sizes())
        print_json(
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
        print_json({"mesh": str(args.out), "faces": len(mesh.faces), "units": "mm", "centre_mm": centre, "rotation_deg": [0, 0, 0], "step_mm": args.step_mm})
        return 0
    console.print(
        f'written: {args.out} ({len(mesh.faces):,} faces); use it as [constraint] type = "mesh", units = "mm", centre_mm = {centre}, rotation_deg = [0, 0, 0]',
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
    return 0


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """bench, layout, schema and mesh-from-slices."""
    p = sub.add_parser(
        "bench",
        help="benchmarks: loop jitter, DPM latency, host compute, lockstep speed, the processes in real runs, the cut's measure",
        description=(
            "Measure knee-ctl against a baseline run in the same benchmark (a cyclictest-style loop, a UNIX socket and a seqlock, the host period, a scipy simulation); "
            "write DIR/bench.json and histogram plots."
        ),
    )
    p.add_argument("kind", choices=("jitter", "dpm", "host", "sim", "processes", "build", "cut", "memory", "all"), help="which benchmark")
    add_out(p, "output folder")
    p.add_argument("--quick", action="store_true", help="each benchmark at a small size (all of them in about two minutes on a 2-core VM): the same figures from fewer samples")
    p.set_defaults(func=cmd_bench)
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
