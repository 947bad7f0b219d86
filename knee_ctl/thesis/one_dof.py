"""Chapter 4's one-DOF system in lockstep: the one-link rig (``firmware_sim::one_dof``), the
target's law, emulation and plant, and the chapter's interpreter rule — every Δt the desired
position is the current one in zones I–II, and the zone II/III boundary X2 in zone III (4.1).

Units: the joint angle θ plays X (rad), torques play forces (N·m), the link's inertia with
the load plays M (kg·m²) and its viscous friction B plays K_c (eq. 4.2's cutting/damping
term); with those the chapter's formulas apply as printed (``knee_ctl.thesis.closed_form``).
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass

import numpy as np

from knee_ctl import _native
from knee_ctl.config.resolved import BARE_WORLD
from knee_ctl.control.host_cycle import run_cycle
from knee_ctl.wire.messages import CMD, COL, Command, HandpieceView, StateView


@dataclass(frozen=True)
class OneDofCase:
    """One lockstep experiment on the one-link rig."""

    kp: float  # N·m/rad, in every zone (the case's gains)
    kd: float  # N·m·s/rad
    dt_s: float = 0.002  # Δt, the interpreter's period (4.2: 2 ms)
    ts2_s: float = 50e-6  # the inner period (short, so the sampled law is close to the derivation's)
    duration_s: float = 2.0
    x2_rad: float = 100.0  # the zone II/III boundary (far away: zones I–II only)
    #: Where the rule's zone III begins (default X2). Below X2, a link the rule treats as in
    #: zone III is held with X_d = X2 as the derivations of 4.46 and 4.65 assume throughout.
    zone3_from_rad: float | None = None
    load_nm: float = 0.0  # a constant guiding torque (the hanging mass, "constant" model)
    v0_rad_s: float = 0.0  # the link's speed when the loop takes over (release at speed)
    q0_rad: float = 0.0  # where the link starts
    #: A step experiment (4.2.1): hold this θ_d from the start instead of the zone rule.
    theta_d_rad: float | None = None
    #: Modified damping in zone III (4.1.2, eq. 4.65): θ̇_d = K_f F_s from the measured force,
    #: rad/s per N·m (0: off; zones I–II keep θ̇_d = 0 in these experiments).
    kf: float = 0.0
    #: The link's inertia J and viscous friction B (K_c of 4.2), when not the rig file's
    #: (eq. 4.80: 0.023 kg·m², 1.86 N·m·s/rad); 0 viscous runs an equation derived with K_c = 0.
    inertia_kg_m2: float | None = None
    viscous_nm_s_per_rad: float | None = None
    #: The target's computation delay, a fraction of Ts2 (0: the derivations' instant law).
    compute_delay_ticks: float = 0.0
    friction: bool = False  # 4.1 assumes no Coulomb friction
    ideal_io: bool = True  # 4.1 assumes no quantisation


def _toml(d: dict, prefix: str = "") -> str:
    """A TOML document of nested tables of scalars and lists (enough for a rig file)."""
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {json.dumps(v)}")
    out = "\n".join(lines) + "\n"
    for k, v in tables:
        out += f"\n[{prefix}{k}]\n" + _toml(v, f"{prefix}{k}.")
    return out


def rig_toml(case: OneDofCase) -> str:
    rig = tomllib.loads(_native.one_dof_rig_toml())
    rig["ideal_io"] = case.ideal_io
    rig["link"]["friction"] = case.friction
    rig["link"]["dq0_rad_s"] = case.v0_rad_s
    rig["link"]["q0_rad"] = case.q0_rad
    if case.inertia_kg_m2 is not None:
        rig["link"]["inertia_kg_m2"] = case.inertia_kg_m2
    if case.viscous_nm_s_per_rad is not None:
        rig["link"]["viscous_nm_s_per_rad"] = case.viscous_nm_s_per_rad
    load = rig["load"]
    g, length = load["g_m_s2"], rig["link"]["length_m"]
    load.update(model="constant", mass_kg=case.load_nm / (g * length), adds_inertia=case.load_nm > 0, on_s=0.0)
    rig["sensor"]["force_noise_gw"] = 0.0
    return _toml(rig)


def inertia(case: OneDofCase) -> float:
    """M of the formulas: the link's J plus the load's m L² when it is on."""
    rig = json.loads(_native.parse_one_dof_rig(rig_toml(case)))
    m = rig["load"]["mass_kg"]
    return rig["link"]["inertia_kg_m2"] + (m * rig["link"]["length_m"] ** 2 if rig["load"]["adds_inertia"] else 0.0)


def viscous(case: OneDofCase) -> float:
    return json.loads(_native.parse_one_dof_rig(rig_toml(case)))["link"]["viscous_nm_s_per_rad"]


def _target_json(case: OneDofCase, io: dict) -> str:
    k = round(case.dt_s / case.ts2_s)
    return json.dumps(
        {
            "ts2_s": case.ts2_s,
            "ticks_per_host": k,
            "compute_delay_ticks": case.compute_delay_ticks,
            # θ̇ as the plain one-tick difference, barely filtered: the derivation's ideal derivative.
            "velocity_filter_hz": 0.45 / case.ts2_s,
            "velocity_window_s": case.ts2_s,
            "bounds": {"kp_max": [1e5, 1e5, 1e5], "kd_max": [1e3, 1e3, 1e3], "ki_max": [0, 0, 0], "effort_max": [13.0, 13.0, 100.0], "watchdog_min_s": 2e-3, "watchdog_max_s": 1.0},
            "monitor": {"force_limit_n": 1e4, "region": {"centre_m": [0.0, 0.0], "radius_m": 10.0, "z_min_m": -1.0, "z_max_m": 1.0}, "l1_m": 0.12, "l2_m": 1e-3},
            "io": io,
        }
    )


class OneDofRule:
    """Chapter 4's interpreter (4.1) for the one-link rig, run by the product's host cycle:
    X_d = X in zones I–II, X_d = ±X2 in zone III, and in zone III the desired velocity of 4.52
    from the sensed guiding torque."""

    def __init__(self, case: OneDofCase, length_m: float):
        self.case, self.length_m = case, length_m
        self.zone3_from = case.x2_rad if case.zone3_from_rad is None else case.zone3_from_rad
        self.kp = np.diag([case.kp, 0.0, 0.0])
        self.kd = np.diag([case.kd, 0.0, 0.0])
        self.seq = 0

    def update(self, s: StateView, host_time_s: float, handpiece: HandpieceView | None = None) -> Command:
        case = self.case
        theta = s.q[0]
        # 4.1's interpreter: X_d = X in zones I–II, X_d = ±X2 in zone III.
        if case.theta_d_rad is not None:
            theta_d = case.theta_d_rad
        else:
            theta_d = theta if abs(theta) < self.zone3_from else float(np.sign(theta)) * case.x2_rad
        # 4.52: the desired velocity from the sensed guiding torque, F_s = L × the force's
        # component along the tip's motion (the sensor turns with the link).
        fx, fy = s.force_n[0], s.force_n[1]
        tau_s = self.length_m * (-np.sin(theta) * fx + np.cos(theta) * fy)
        in_zone3 = case.theta_d_rad is None and abs(theta) >= self.zone3_from
        dq_d = np.array([case.kf * tau_s if in_zone3 else 0.0, 0.0, 0.0])
        self.seq += 1
        return Command(
            seq=self.seq,
            state_tick=s.tick,
            host_time_s=host_time_s,
            q_d=np.array([theta_d, 0.0, 0.0]),
            kp=self.kp,
            kd=self.kd,
            dq_d=dq_d,
            flags=CMD["SERVO_ENABLE"] | CMD["DEADMAN"] | (CMD["REARM"] if s.safe else 0),
            effort_limit=np.array([13.0, 13.0, 100.0]),
            watchdog_s=0.5,
        )


def run(case: OneDofCase) -> np.ndarray:
    """Runs the case; returns the telemetry (one row per tick, ``STATE_COLUMNS``)."""
    toml_text = rig_toml(case)
    io = json.loads(_native.parse_one_dof_rig(toml_text))["io"]
    k = round(case.dt_s / case.ts2_s)
    if abs(k * case.ts2_s - case.dt_s) > 1e-12:
        raise ValueError("OneDofCase: dt_s must be a whole multiple of ts2_s")
    sim = _native.Lockstep(json.dumps({"target": json.loads(_target_json(case, io)), "rig_toml": toml_text, **BARE_WORLD}), 1)
    rule = OneDofRule(case, tomllib.loads(toml_text)["link"]["length_m"])
    for _ in range(round(case.duration_s / case.dt_s)):
        s = StateView(sim.state())
        run_cycle(rule, s, s.time_s, sim.step)
    return sim.drain()


def theta(tel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(time s, θ rad) of the driven ticks."""
    return tel[:, COL["time_s"]], tel[:, COL["q0"]]
