"""The stability analyses' own models, run in lockstep (Figs. 6.10–6.11): each loop held by a
constant command (the zone logic held), started off it, and asked whether it grows or decays.

- The thesis's per-joint analysis models each joint alone with its own inertia: the one-link
  rig with that inertia, no friction, ideal I/O, the law's gains and sampling.
- Ours, the coupled arm's, models the two joints sharing M(q): the shipped two-link rig with
  its joints' Coulomb friction and stiction off, started at the configuration analysed.

Growing: the error ends more than 3 times the start and the effort reaches its 13 N·m limit;
decaying: it ends inside half the start (five encoder counts of the two-link arm: a stable
loop settles within a count or two of the command). The run lasts until ρ's growth or decay would reach 1e6 (0.4 to 2 s): the offset's share
of the growing mode, or of the slowest, can be small.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from dataclasses import dataclass

import numpy as np

from knee_ctl import _native
from knee_ctl.config.resolved import BARE_WORLD
from knee_ctl.control.host_cycle import run_cycle
from knee_ctl.wire.messages import CMD, COL, Command, StateView

#: The start's offset from the held command on each joint: ten encoder counts.
OFFSET_RAD = 3e-4
EFFORT_LIMIT_NM = 13.0


@dataclass(frozen=True)
class Held:
    """A held loop's outcome: the error over the last 20 ticks against the start, the largest
    |effort| (N·m), and how long it ran (s)."""

    growth: float
    effort_nm: float
    duration_s: float

    @property
    def grew(self) -> bool:
        return self.growth > 3.0 and self.effort_nm > EFFORT_LIMIT_NM - 0.1

    @property
    def decayed(self) -> bool:
        return self.growth < 0.5 and self.effort_nm < EFFORT_LIMIT_NM - 0.1

    def agrees(self, rho: float) -> bool:
        """Grew where ρ > 1, decayed where ρ < 1."""
        return self.grew if rho > 1.0 else self.decayed

    def text(self) -> str:
        return f"{'grew' if self.grew else 'decayed' if self.decayed else 'neither'} (error ×{self.growth:.3g}, effort {self.effort_nm:.3g} N·m in {self.duration_s:.2g} s)"


def duration_for(rho: float, ts2_s: float) -> float:
    return min(2.0, max(0.4, math.log(1e6) / max(abs(math.log(rho)), 1e-9) * ts2_s))


def frictionless_arm_toml(theta2_rad: float = math.pi / 2) -> str:
    """The shipped rig without the joints' Coulomb friction and stiction, started at θ2."""
    text = _native.default_rig_toml()
    text, n1 = re.subn(r"coulomb_nm = \[[^\]]*\]", "coulomb_nm = [0.0, 0.0]", text)
    text, n2 = re.subn(r"stiction_nm = \[[^\]]*\]", "stiction_nm = [0.0, 0.0]", text)
    text, n3 = re.subn(r"q0_rad = \[[^\]]*\]", f"q0_rad = [0.0, {theta2_rad!r}]", text)
    if not n1 == n2 == n3 == 1:
        raise RuntimeError("the shipped rig's friction or start moved; update knee_ctl/thesis/held.py")
    return text


def _target(ts2_s: float, ticks_per_host: int, delay: float, fc: float | None, io: dict, l1_m: float, l2_m: float) -> str:
    return json.dumps(
        {
            "ts2_s": ts2_s,
            "ticks_per_host": ticks_per_host,
            "compute_delay_ticks": delay,
            "velocity_filter_hz": fc,
            "velocity_window_s": ts2_s,
            "bounds": {
                "kp_max": [1e5, 1e5, 1e5],
                "kd_max": [1e3, 1e3, 1e3],
                "ki_max": [0, 0, 0],
                "effort_max": [EFFORT_LIMIT_NM, EFFORT_LIMIT_NM, 100.0],
                "watchdog_min_s": 2e-3,
                "watchdog_max_s": 1.0,
            },
            "monitor": {"force_limit_n": 1e4, "region": {"centre_m": [0.0, 0.0], "radius_m": 10.0, "z_min_m": -1.0, "z_max_m": 1.0}, "l1_m": l1_m, "l2_m": l2_m},
            "io": io,
        }
    )


class _Hold:
    """The host's rule: one command, the same every period."""

    def __init__(self, q_d: np.ndarray, kp: np.ndarray, kd: np.ndarray):
        self.q_d, self.kp, self.kd, self.seq = q_d, kp, kd, 0

    def update(self, s: StateView, host_time_s: float, handpiece: object = None) -> Command:
        self.seq += 1
        return Command(
            seq=self.seq,
            state_tick=s.tick,
            host_time_s=host_time_s,
            q_d=self.q_d,
            kp=self.kp,
            kd=self.kd,
            dq_d=np.zeros(3),
            flags=CMD["SERVO_ENABLE"] | CMD["DEADMAN"] | (CMD["REARM"] if s.safe else 0),
            effort_limit=np.array([EFFORT_LIMIT_NM, EFFORT_LIMIT_NM, 100.0]),
            watchdog_s=0.5,
        )


def _hold(target: str, rig: str, q_d: np.ndarray, kp: np.ndarray, kd: np.ndarray, joints: list[int], period_s: float, duration_s: float) -> Held:
    sim = _native.Lockstep(json.dumps({"target": json.loads(target), "rig_toml": rig, **BARE_WORLD}), 1)
    rule = _Hold(q_d, kp, kd)
    for _ in range(max(1, round(duration_s / period_s))):
        s = StateView(sim.state())
        run_cycle(rule, s, s.time_s, sim.step)
    tel = sim.drain()
    err = np.abs(tel[-20:][:, [COL[f"q{j}"] for j in joints]] - q_d[joints])
    effort = np.abs(tel[:, [COL[f"effort{j}"] for j in joints]]).max()
    return Held(float(err.max()) / OFFSET_RAD, float(effort), duration_s)


def two_link(
    ts2_s: float, kp: np.ndarray, kd: np.ndarray, rho: float | None = None, theta2_rad: float = math.pi / 2, delay: float = 0.0, fc: float | None = None, *, duration_s: float | None = None
) -> Held:
    """The coupled analysis's model: the frictionless two-link arm at θ2 held by 2×2 joint gains
    kp, kd (N·m/rad, N·m·s/rad), started OFFSET_RAD off the command on both joints (opposite
    signs); the run lasts `duration_s`, or as long as the radius `rho` needs to show."""
    if duration_s is None:
        if rho is None:
            raise ValueError("two_link: give the radius rho or the run's duration_s")
        duration_s = duration_for(rho, ts2_s)
    rig = frictionless_arm_toml(theta2_rad)
    io = json.loads(_native.parse_rig(rig))["io"]
    a = tomllib.loads(rig)["arm"]
    k = max(1, round(5e-3 / ts2_s))
    q_d = np.array([*a["q0_rad"], 0.0]) + np.array([OFFSET_RAD, -OFFSET_RAD, 0.0])
    kp3, kd3 = np.zeros((3, 3)), np.zeros((3, 3))
    kp3[:2, :2], kd3[:2, :2] = kp, kd
    return _hold(_target(ts2_s, k, delay, fc, io, a["l1_m"], a["l2_m"]), rig, q_d, kp3, kd3, [0, 1], k * ts2_s, duration_s)


def one_joint(inertia_kg_m2: float, ts2_s: float, kp: float, kd: float, rho: float, delay: float = 0.0, fc: float | None = None) -> Held:
    """The per-joint analysis's model: one link of the given inertia, no friction, no viscous
    damping, ideal I/O, held at 0 from OFFSET_RAD."""
    from knee_ctl.thesis.one_dof import OneDofCase, rig_toml

    rig = rig_toml(OneDofCase(kp=kp, kd=kd, ts2_s=ts2_s, inertia_kg_m2=inertia_kg_m2, viscous_nm_s_per_rad=0.0, q0_rad=OFFSET_RAD, friction=False, ideal_io=True))
    io = json.loads(_native.parse_one_dof_rig(rig))["io"]
    k = max(1, round(5e-3 / ts2_s))
    return _hold(_target(ts2_s, k, delay, fc, io, 0.12, 1e-3), rig, np.zeros(3), np.diag([kp, 0.0, 0.0]), np.diag([kd, 0.0, 0.0]), [0], k * ts2_s, duration_for(rho, ts2_s))
