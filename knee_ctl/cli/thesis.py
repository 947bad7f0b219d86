"""The commands that check the system against the thesis and its analysis: ``reproduce`` (the
thesis's figures and tables), ``stability`` (the inner loop's and the wall's maps) and
``identify`` (a joint's J, B and friction from step responses, 4.2.1)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from knee_ctl.cli.common import (
    STEP,
    add_out,
    console,
    elbow_angles,
    error,
    escape,
    log,
    positive_floats,
    positive_in,
    print_json,
    rich_console,
    scenario_of,
)

#: The joint map's default inner periods, µs.
JOINT_TS2_US = [100.0, 200.0, 300.0, 400.0, 500.0, 625.0, 750.0, 1000.0, 1500.0, 2000.0, 3000.0, 5000.0]


def chapters() -> tuple[str, ...]:
    # The report's chapters, named here without importing the reproductions (a fast --help).
    return ("chapter4", "chapter6", "chapter7", "cuts", "appendixB")


def cmd_reproduce(args) -> int:
    import time

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from knee_ctl.thesis.reproduce import CHAPTERS, all_checks, run
    from knee_ctl.thesis.verdict import strict_ok

    chapters = tuple(args.chapter) if args.chapter else CHAPTERS
    t0 = time.perf_counter()
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=rich_console(), disable=rich_console().quiet) as bar:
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
        print_json({"checks": results, "counts": n, "report": str(args.out / "report.json")})
    if args.strict:
        return 0 if strict_ok(results) else 1
    return 0 if all(r["pass"] for r in results) else 1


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

    resolved = scenario_of(args)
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
        print_json(r)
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
        print_json(json.loads((args.out / "stability.json").read_text()))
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
        print_json({**{key: v for _, _, v, key in rows}, "rms_residual_rad": est.rms_residual_rad, "rig_file": truth})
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
        found = identify_friction(scenario_of(args), progress=step)
    except IdentifyFrictionError as e:
        error("identify", str(e))
        return 2
    if args.json:
        print_json(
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


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """reproduce, identify and stability."""
    p = sub.add_parser(
        "reproduce",
        help="check our system against the thesis (chapter 4's equations, chapter 6's simulations, chapter 7's experiments)",
        description="Run the thesis reproductions in lockstep and write DIR/report.json (id, thesis, ours, unit, pass per check) and DIR/report.md.",
    )
    add_out(p, "output folder")
    p.add_argument("--strict", action="store_true", help="exit 0 when every check passes or is a known difference whose cause the run measured (the report names them); else 1")
    p.add_argument("--chapter", action="append", choices=chapters(), default=None, metavar="NAME", help=f"only this chapter's checks (again for more; one of {', '.join(chapters())}; default: all)")
    p.add_argument("--quick", action="store_true", help="the quick case: 4 seeds where a check pairs seeds, the cuts at a third of their size (for a first look; the full report is the one to quote)")
    p.set_defaults(func=cmd_reproduce)
    p = sub.add_parser(
        "identify",
        help="estimate a joint's J, B and Coulomb friction from step responses (4.2.1)",
        description=(
            "Run the step experiments of 4.2.1 (a P loop stepping θ_d) on the simulated one-link rig, or read a recorded run with --log, and fit eq. "
            "4.78 (J θ̈ + B θ̇ + K_p θ = K_p θ_d − τ_f) by least squares to the rise to the first peak. The two steps are sized so that "
            "K_p·step stays within 90 %% of the DAC's full scale at any K_p; a log without one step response from rest is refused, naming why."
        ),
    )
    p.add_argument("--kp", type=positive_in("N·m/rad"), default=100.0, help="K_p of the step experiment, N·m/rad (default 100)")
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
    p.add_argument("--stiffness-max", type=positive_in("N/m", 1e9), default=1.0e6, metavar="N_PER_M", help="with --wall: the map's largest k, N/m (default 1e6, the target's bound)")
    p.add_argument("--damping-max", type=positive_in("N·s/m", 1e9), default=1000.0, metavar="N_S_PER_M", help="with --wall: the map's largest b, N·s/m (default 1000)")
    p.add_argument("--inertia", type=positive_in("kg·m²"), default=0.0132, help="joint inertia, kg·m² (default 0.0132)")
    p.add_argument("--viscous", type=float, default=0.0, help="viscous friction, N·m·s/rad (default 0)")
    p.add_argument("--ts2-us", type=positive_floats, default=None, metavar="LIST", help="inner periods, µs, comma-separated (default: 100 to 5000; with --wall the scenario's Ts2)")
    p.add_argument("--kp", type=positive_floats, default=[100, 200, 400, 700, 1000, 1350, 2000, 3000], metavar="LIST", help="K_p values, N·m/rad")
    p.add_argument("--kd", type=positive_floats, default=[2.7, 10.8], metavar="LIST", help="K_d values, N·m·s/rad")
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
        type=elbow_angles,
        default=None,
        metavar="LIST",
        help="the coupled arm's elbow angles scanned for the worst radius, degrees 0 to 180 (default 0 to 180 by 5; 90: the thesis's configuration)",
    )
    add_out(p, "output folder")
    p.set_defaults(func=cmd_stability)
