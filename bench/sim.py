"""``knee-ctl bench sim``: lockstep speed (simulated seconds per wall second) of the whole
system, against a plain scipy ``solve_ivp`` simulation of the same closed loop — the Table
6.1 arm with Coulomb friction, the implicit-joint law and gains, the eq. 6.17 hand — written
the way a MATLAB user would, as the thesis's chapter 6 did: an interpreter step every Ts1,
and an ODE solve over every Ts2 with the torque held.
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from bench.common import default_resolved
from knee_ctl.config.resolved import Resolved, ScriptedHandConfig
from knee_ctl.processes.lockstep import simulate
from knee_ctl.recording.mcap_writer import Recording


def scipy_reference(resolved: Resolved, duration_s: float) -> float:
    """Runs the reference for `duration_s` of simulated time; returns wall seconds."""
    from scipy.integrate import solve_ivp

    rig, s, c, h = resolved.rig, resolved.strategy, resolved.constraint, resolved.hand
    l1, l2 = rig.arm.l1_m, rig.arm.l2_m
    m1, m2 = rig.arm.link_mass_kg
    pm1, pm2 = rig.arm.point_mass_kg
    cf = np.array(rig.arm.coulomb_nm)
    alpha = (pm1 + pm2 + m1 / 3 + m2) * l1**2 + (pm2 + m2 / 3) * l2**2
    beta = (pm2 + m2 / 2) * l1 * l2
    delta = (pm2 + m2 / 3) * l2**2
    ts1, ts2 = resolved.rates.ts1_s, resolved.rates.ts2_s
    cx, cy = c["centre_m"]
    R, D = c["circle_radius_m"], c["zone2_width_m"]
    kpf, kdf = np.array(s.kp_free[:2]), np.array(s.kd_free[:2])
    kpb, kdb = np.array(s.kp_boundary[:2]), np.array(s.kd_boundary[:2])
    lim = np.array(resolved.interpreter.effort_limit[:2])
    rng = np.random.default_rng(resolved.seed)

    def fk(q):
        return np.array([l1 * math.cos(q[0]) + l2 * math.cos(q[0] + q[1]), l1 * math.sin(q[0]) + l2 * math.sin(q[0] + q[1])])

    def jac(q):
        s1, c1, s12, c12 = math.sin(q[0]), math.cos(q[0]), math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
        return np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])

    def ik(x, y):
        c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2 * l1 * l2)
        t2 = math.acos(max(-1.0, min(1.0, c2)))
        return np.array([math.atan2(y, x) - math.atan2(l2 * math.sin(t2), l1 + l2 * math.cos(t2)), t2])

    def rhs(t, y, tau, f):
        q, dq = y[:2], y[2:]
        c2, s2 = math.cos(q[1]), math.sin(q[1])
        M = np.array([[alpha + 2 * beta * c2, delta + beta * c2], [delta + beta * c2, delta]])
        hv = np.array([-beta * s2 * (2 * dq[0] * dq[1] + dq[1] ** 2), beta * s2 * dq[0] ** 2])
        # Coulomb friction with the smoothed sign a MATLAB user writes so ode45 does not stall
        # at every velocity reversal (and no stiction, which needs event handling).
        acc = np.linalg.solve(M, tau + jac(q).T @ f - hv - cf * np.tanh(dq / 1e-3))
        return np.concatenate((dq, acc))

    y = np.array([rig.arm.q0_rad[0], rig.arm.q0_rad[1], 0.0, 0.0])
    t = 0.0
    wall0 = time.perf_counter()
    for _ in range(round(duration_s / ts1)):
        q, dq = y[:2], y[2:]
        x = fk(q)
        d = x - np.array([cx, cy])
        r = math.hypot(*d)
        u = d / r if r > 1e-9 else np.array([1.0, 0.0])
        # Interpreter: zone, gains (Fig. 5.7), desired position (5.2.1).
        depth = (r - (R - D)) / D
        outward = float(u @ (jac(q) @ dq)) > 0
        if r >= R:
            kp, kd, qd = kpb, kdb, ik(cx + R * u[0], cy + R * u[1])
        elif depth > 0:
            f = depth * (1.0 if outward else s.inward_factor)
            kp, kd, qd = kpf + f * (kpb - kpf), kdf + f * (kdb - kdf), q.copy()
        else:
            kp, kd, qd = kpf, kdf, q.copy()
        # The hand, eq. 6.17.
        if not isinstance(h, ScriptedHandConfig) or t < h.start_s:
            fh = np.zeros(2)
        elif r >= h.boundary_radius_m:
            fh = h.force_n * np.array([-u[1], u[0]]) + h.noise_n * rng.random() * u
        else:
            fh = h.force_n * u
        for _ in range(resolved.rates.ticks_per_host):
            tau = np.clip(kp * (qd - y[:2]) - kd * y[2:], -lim, lim)
            sol = solve_ivp(rhs, (t, t + ts2), y, args=(tau, fh), rtol=1e-6, atol=1e-9)
            y = sol.y[:, -1]
            t += ts2
    return time.perf_counter() - wall0


def _knee_wall(resolved: Resolved, seconds: float) -> tuple[float, float]:
    """Wall and CPU seconds of the lockstep (the CPU's: what a loaded VM's waits leave out)."""
    simulate(resolved, 0.2)  # warm-up: imports and first calls
    t0, c0 = time.perf_counter(), time.process_time()
    simulate(resolved, seconds)
    return time.perf_counter() - t0, time.process_time() - c0


def _recorded_wall(resolved: Resolved, seconds: float) -> tuple[float, float]:
    """As ``knee-ctl sim`` steps it: recorded into a run.mcap as it goes (the files derived
    after the run are not timed: they are not the lockstep's). Wall and CPU seconds."""
    with tempfile.TemporaryDirectory() as tmp:
        rec = Recording(Path(tmp) / "run.mcap", resolved, "sim")
        rec.anchor(0, 0)
        try:
            t0, c0 = time.perf_counter(), time.process_time()
            simulate(resolved, seconds, recording=rec)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        finally:
            rec.close()
    return wall, cpu


def state_encoding(resolved: Resolved, seconds: float) -> dict[str, float]:
    """The recording's ``/knee/state`` messages of `seconds` of a lockstep's ticks, encoded in
    blocks of 0.1 s as the recording does: in bulk (``_native.json_rows``, what it runs)
    against the Python encoder (msgspec, field by field: the baseline it replaced), on the
    same rows; the messages read back the same (``tests/test_recording_bulk.py``)."""
    from knee_ctl.config.scenario import build_arm
    from knee_ctl.recording import channels as ch

    tel, _, _ = simulate(resolved, seconds)
    arm = build_arm(resolved)
    block = max(1, round(0.1 / resolved.rates.ts2_s))
    timed = {}
    for label, encode in (("bulk", ch.state_messages), ("python", ch._state_messages_python)):
        t0 = time.perf_counter()
        for i in range(0, len(tel), block):
            encode(tel[i : i + block], arm)
        timed[label] = (time.perf_counter() - t0) / len(tel) * 1e6
    return {
        "state_encode_us_per_tick": round(timed["bulk"], 2),
        "state_encode_python_us_per_tick": round(timed["python"], 2),
        "state_encode_speedup": round(timed["python"] / timed["bulk"], 1),
    }


def sim_command(seconds: float) -> dict[str, float]:
    """``knee-ctl sim --duration `seconds``` on the default scenario as a whole command (its
    process started, imports, the run recorded, the folder's files written): its summary's
    real_time_factor (the run and its recording) and command_real_time_factor (all of it)."""
    import json
    import subprocess
    import sys

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "knee_ctl.cli.main", "sim", "--duration", str(seconds), "--out", str(Path(tmp) / "run"), "-q"], capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if done.returncode != 0:
            raise RuntimeError(f"knee-ctl sim failed: {done.stderr.strip().splitlines()[-1:]}")
        summary = json.loads((Path(tmp) / "run" / "summary.json").read_text())
    return {
        "seconds": seconds,
        "real_time_factor": summary["real_time_factor"],
        "command_real_time_factor": summary["command_real_time_factor"],
        "command_wall_s": summary["command_wall_s"],
        "measured_outside_s": round(wall, 2),
    }


class _Pairwise:
    """The measure before the index: every point against every segment (the baseline)."""

    def __init__(self, vertices: np.ndarray):
        self.a, self.ab = vertices, np.roll(vertices, -1, axis=0) - vertices

    def nearest(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        from knee_ctl.constraint.polar_table import nearest_on_segments

        parts = [nearest_on_segments(p[s : s + 512], self.a, self.ab) for s in range(0, len(p), 512)]
        return np.concatenate([x[0] for x in parts]), np.concatenate([x[1] for x in parts]), np.concatenate([x[2] for x in parts])


def end_of_run(resolved: Resolved, seconds: float, out: Path) -> dict[str, Any]:
    """The end of a run: the penetration measure over `seconds` of a lockstep's ticks (the run
    folder's `measure`: every tick, and the boundary's normal at those near it) through the
    constraint's index, against the pairwise form it replaced, on the same ticks; and
    ``knee-ctl sim --duration 0.5`` on the 10,000-point contour, as a whole command."""
    import subprocess
    import sys

    from bench.common import contour_scenario
    from knee_ctl.config.scenario import build_arm, build_constraint
    from knee_ctl.run_folder.write import measure

    tel, _, _ = simulate(resolved, seconds)
    arm = build_arm(resolved)
    timed = {}
    for label in ("index", "pairwise"):
        constraint = build_constraint(resolved)  # a fresh one: the index is built in the time
        if label == "pairwise":
            for _, table in constraint.slices:  # type: ignore[attr-defined]
                table.__dict__["chain"] = _Pairwise(table.outer_curve)
        t0 = time.perf_counter()
        m = measure(tel, constraint, arm)
        timed[label] = (time.perf_counter() - t0, m.penetration_m)
    assert np.max(np.abs(timed["index"][1] - timed["pairwise"][1])) <= 1e-9, "the index measures what the pairwise form does"
    with tempfile.TemporaryDirectory() as tmp:
        scenario_file = contour_scenario(Path(tmp) / "contour.toml")
        t0 = time.perf_counter()
        done = subprocess.run(
            [sys.executable, "-m", "knee_ctl.cli.main", "sim", "--scenario", str(scenario_file), "--duration", "0.5", "--out", str(Path(tmp) / "run")], capture_output=True, text=True
        )
        contour_s = time.perf_counter() - t0
        if done.returncode != 0:
            raise RuntimeError(f"knee-ctl sim on the contour failed: {done.stderr.strip().splitlines()[-1:]}")
    return {
        "ticks": len(tel),
        "measure_s": round(timed["index"][0], 3),
        "measure_pairwise_s": round(timed["pairwise"][0], 3),
        "measure_speedup": round(timed["pairwise"][0] / timed["index"][0], 1),
        "contour_points": 10_000,
        "contour_sim_0_5_s_command_s": round(contour_s, 2),
    }


def run(out: Path, quick: bool = False) -> dict[str, Any]:
    # Simulated seconds. The scipy reference is tens of times slower, so it simulates less; the
    # quick run still reaches the hand's push on the boundary (the stiff part of its ODE), and
    # the lockstep runs long enough that building the scenario does not dominate its speed.
    knee_s, scipy_s = (5.0, 0.5) if quick else (10.0, 1.0)
    resolved = default_resolved()
    knee_wall, knee_cpu = _knee_wall(resolved, knee_s)
    recorded_wall, recorded_cpu = _recorded_wall(resolved, knee_s)
    # The same scenario without the CAN handpiece (python-can and cantools in the host cycle),
    # as a parameter sweep would run it; the scipy reference has no handpiece either.
    bare = msgspec.structs.replace(resolved, peripherals=msgspec.structs.replace(resolved.peripherals, can="none"))
    bare_wall, _ = _knee_wall(bare, knee_s)
    ref_wall = scipy_reference(resolved, scipy_s)
    rtf, bare_rtf, ref_rtf = knee_s / knee_wall, knee_s / bare_wall, scipy_s / ref_wall
    return {
        "rtf": round(rtf, 2),
        "rtf_without_can": round(bare_rtf, 2),
        # knee-ctl sim's: with the recording; its cost per tick of target time.
        "rtf_recording": round(knee_s / recorded_wall, 2),
        "recording_cost_us_per_tick": round((recorded_wall - knee_wall) / (knee_s / resolved.rates.ts2_s) * 1e6, 1),
        # The same in CPU seconds: on a VM shared with other work, the wall clock also counts the waits.
        "cpu": {
            "rtf": round(knee_s / knee_cpu, 2),
            "rtf_recording": round(knee_s / recorded_cpu, 2),
            "recording_cost_us_per_tick": round((recorded_cpu - knee_cpu) / (knee_s / resolved.rates.ts2_s) * 1e6, 1),
        },
        "scipy_rtf": round(ref_rtf, 4),
        "speedup_vs_scipy": round(rtf / ref_rtf, 1),
        "speedup_vs_scipy_without_can": round(bare_rtf / ref_rtf, 1),
        "simulated_s": {"knee": knee_s, "scipy": scipy_s},
        "wall_s": {"knee": round(knee_wall, 3), "knee_recording": round(recorded_wall, 3), "knee_without_can": round(bare_wall, 3), "scipy": round(ref_wall, 3)},
        # The pairwise baseline takes about 1 ms a tick: the quick run measures 1 s of ticks.
        "end_of_run": end_of_run(resolved, 1.0 if quick else knee_s, out),
        "recording": state_encoding(resolved, 2.0 if quick else knee_s),
        "command": sim_command(knee_s),
    }
