"""From the checked scenario file (its own units) to the resolved scenario (SI).

The field checks are the schema's (:mod:`knee_ctl.config.check`); what is left here are the
checks between fields (Ts2 against Ts1, the boundary against the arm's reach, the gains
against eqs. 4.50/4.51 and the target's bounds) and the conversions: gains in controller units
(the DAC input, 0.135 N·m each on joints 1–2, eq. 4.71) become SI.
"""

from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from knee_ctl import _native
from knee_ctl.arm.kinematics import Arm
from knee_ctl.arm.rig_model import IoScales, RigModel, decode_rig
from knee_ctl.config import input_bounds as inputs
from knee_ctl.config import resolved as r
from knee_ctl.config import schema as s
from knee_ctl.config import target_limits
from knee_ctl.config.can_spec import CanSpecError, parse_can_spec
from knee_ctl.config.errors import ScenarioError
from knee_ctl.config.feasibility import coupled_stability, gain_bounds, wall_stability
from knee_ctl.config.resolve_constraint import offset_for_cutter, resolve_constraint
from knee_ctl.config.resolve_cutting import resolve_cutting, resolve_registration
from knee_ctl.config.resolved import encode_json
from knee_ctl.config.units import GW_N, UNITS_PER_VOLT, at_most, vec2, vec3
from knee_ctl.constraint import Constraint


def _rig_text(rig: s.Rig, base: Path) -> str:
    if rig.file == "thesis":
        return str(_native.default_rig_toml())
    p = Path(rig.file) if Path(rig.file).is_absolute() else base / rig.file
    try:  # bounded here: the Rust parser quotes a bad line whole and recurses into arrays
        text = inputs.read_text(p, inputs.RIG_MAX_BYTES, "rig file")
        inputs.toml_depth(text, inputs.TOML_MAX_DEPTH, f"rig file {p}")
        inputs.check_tree(tomllib.loads(text), f"rig file {p}", inputs.TOML_MAX_DEPTH, inputs.TOML_MAX_ARRAY)
    except inputs.InputError as e:
        raise ScenarioError(str(e)) from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"rig file {p}: not valid TOML ({inputs.one_line(str(e))}); fix the line it names") from None
    return text


def resolve_rates(rates: s.Rates) -> r.Rates:
    """[rates] in SI, the host delay within a host period. Ts1 need not be a whole multiple of
    Ts2: the target then wakes the host at the first tick after each multiple of Ts1 (its
    own clock), every ⌊Ts1/Ts2⌋ or ⌊Ts1/Ts2⌋ + 1 ticks."""
    ts1_s = rates.ts1_ms * 1e-3
    # Divided, not multiplied: a whole number of µs is then the f64 nearest its value in
    # seconds, as the target's bounds are written (20 × 1e-6 is one ULP below 20 µs, and the
    # target reads it exactly).
    ts2_s = rates.ts2_us / 1e6
    equal_rates = rates.allow_equal_rates
    if equal_rates and abs(ts2_s - ts1_s) > 1e-12:
        raise ScenarioError("rates.allow_equal_rates: only for Ts2 = Ts1 (Fig. 6.11's study); remove it or set ts2_us = 1000 × ts1_ms")
    if ts2_s >= ts1_s and not equal_rates:
        raise ScenarioError(
            f"rates: Ts2 = {ts2_s * 1e6:g} µs is not shorter than Ts1 = {ts1_s * 1e3:g} ms; the inner loop must run faster than the host (with Ts2 = Ts1 the thesis's Fig. 6.11 goes unstable)"
        )
    k = ts1_s / ts2_s
    whole = abs(k - round(k)) <= 1e-6
    ticks = round(k) if whole else math.floor(k)
    if rates.host_delay_ticks > ticks:
        raise ScenarioError(f"rates.host_delay_ticks = {rates.host_delay_ticks}: must not exceed ⌊Ts1/Ts2⌋ = {ticks}")
    return r.Rates(ts1_s=ticks * ts2_s if whole else ts1_s, ts2_s=ts2_s, ticks_per_host=ticks, host_delay_ticks=rates.host_delay_ticks, lockstep_only=equal_rates, whole_ticks=whole)


def _strategy(st: s.Strategy, io: IoScales, rig: RigModel, ts1_s: float, effort_limit: r.Vec3) -> r.AnyStrategy:
    per_unit = np.array(io.effort_per_volt, dtype=float) / UNITS_PER_VOLT  # effort per controller unit (eq. 4.71)
    scale = per_unit if st.units == "controller" else np.ones(3)

    def joint(v: tuple[float, float, float]) -> r.Vec3:
        return vec3(np.array(v) * scale)

    common: dict[str, Any] = {
        "kp_free": joint(st.kp_free),
        "kd_free": joint(st.kd_free),
        "kp_boundary": joint(st.kp_boundary),
        "kd_boundary": joint(st.kd_boundary),
        "inward_factor": st.inward_factor,
        "ki": joint(st.ki),
        "integral_limit": vec3(st.integral_limit),
        "integral_distance_m": st.integral_distance_mm * 1e-3,
        "integral_at": st.integral_at,
        # Eq. 5.32's decoupling feed-forward (M*θ̈_d + h* + f* + c*), from the host's model of the rig
        # (knee_ctl.arm.dynamics); always on for "damping-decoupled", optional for the others (Fig. 6.14).
        "decoupling": st.decoupling,
        "friction_compensation": st.friction_compensation,
        "cutting_compensation_n_s_per_m": st.cutting_compensation_n_s_per_m,
        "decoupling_filter_s": st.decoupling_filter_ms * 1e-3,
        "model": rig,
        "ts1_s": ts1_s,
        "effort_limit": effort_limit,
    }
    if isinstance(st, s.ImplicitCartesian):
        # Cartesian gains, N/m and N·s/m ([normal, tangent] at the boundary), 5.3.1.2 / 7.3.2.
        return r.ImplicitCartesianConfig(
            **common,
            kpc_free=float(st.kpc_free * scale[0]),
            kdc_free=float(st.kdc_free * scale[0]),
            kpc_boundary=vec2(np.array(st.kpc_boundary) * scale[0]),
            kdc_boundary=vec2(np.array(st.kdc_boundary) * scale[0]),
            kp_floor=vec2(np.array(st.kp_floor) * scale[:2]),
            kd_floor=vec2(np.array(st.kd_floor) * scale[:2]),
            damping_ratio_min=st.damping_ratio_min,
        )
    if isinstance(st, s.Damping):
        if isinstance(st, s.DampingDecoupled) and not st.decoupling:
            raise ScenarioError('strategy.decoupling = false: "damping-decoupled" is modified damping with decoupling; use name = "damping" instead')
        # K_f in (m/s)/N; with units = "controller", the thesis's (mm/s)/gw (6.2.2: 0.02, 0.01).
        controller = st.units == "controller"
        kf_scale = 1e-3 / GW_N if controller else 1.0
        force_scale = GW_N if controller else 1.0  # f1, f2 of Fig. 7.20 in gw
        dead = st.force_dead_zone * force_scale if st.force_dead_zone is not None else s.FORCE_DEAD_ZONE_N
        sat = st.force_saturation * force_scale if st.force_saturation is not None else s.FORCE_SATURATION_N
        if sat <= dead:
            raise ScenarioError("strategy.force_saturation: must be above strategy.force_dead_zone (Fig. 7.20)")
        cls = r.DampingDecoupledConfig if isinstance(st, s.DampingDecoupled) else r.DampingConfig
        return cls(
            **common,
            kf_free=at_most("kf_free", st.kf_free, 1.0 / kf_scale) * kf_scale,
            kf_boundary=at_most("kf_boundary", st.kf_boundary, 1.0 / kf_scale) * kf_scale,
            force_dead_zone_n=dead,
            force_saturation_n=sat,
            normal_feedforward=st.normal_feedforward,
        )
    if isinstance(st, s.WallStrategy):
        # Its joint image Jᵀ b n nᵀ J is largest, b (l1 + l2)², with the arm stretched along n.
        reach = rig.arm.l1_m + rig.arm.l2_m
        b_max = min(target_limits.KD_MAX[0], target_limits.KD_MAX[1]) / reach**2
        if st.normal_damping_n_s_per_m > b_max:
            raise ScenarioError(f"strategy.normal_damping_n_s_per_m = {st.normal_damping_n_s_per_m:g}: its joint image would pass the target's K_d bound; give at most {b_max:.0f} N·s/m")
        return r.WallStrategyConfig(**common, normal_damping_n_s_per_m=st.normal_damping_n_s_per_m)
    return r.ImplicitJointConfig(**common)


def _mill_hand(h: s.MillHand, centre: tuple[float, float], start_z: float) -> r.MillHandConfig:
    """The milling hand in SI; its top relative to the start height, as the constraint's z."""
    if h.lag_mm <= h.margin_mm:
        raise ScenarioError(f"hand.lag_mm = {h.lag_mm:g}: must exceed hand.margin_mm = {h.margin_mm:g} (else the hand waits forever where the constraint holds the cutter short of a line's end)")
    hc = (h.centre_mm[0] * 1e-3, h.centre_mm[1] * 1e-3) if h.centre_mm is not None else centre
    return r.MillHandConfig(
        centre_m=(float(hc[0]), float(hc[1])),
        half_size_m=(h.half_size_mm[0] * 1e-3, h.half_size_mm[1] * 1e-3),
        round=h.round,
        bottom_half_size_m=None if h.bottom_half_size_mm is None else (h.bottom_half_size_mm[0] * 1e-3, h.bottom_half_size_mm[1] * 1e-3),
        top_m=start_z + h.top_mm * 1e-3,
        depth_m=h.depth_mm * 1e-3,
        layer_m=h.layer_mm * 1e-3,
        step_over_m=h.step_over_mm * 1e-3,
        feed_m_per_s=h.feed_mm_s * 1e-3,
        margin_m=h.margin_mm * 1e-3,
        stiffness_n_per_m=h.stiffness_n_per_m,
        damping_n_s_per_m=h.damping_n_s_per_m,
        force_limit_n=h.force_limit_n,
        lag_m=h.lag_mm * 1e-3,
        wait_s=h.wait_s,
        noise_n=h.noise_n,
        resample_s=h.resample_s,
        start_s=h.start_s,
    )


def _hand(h: s.Hand, centre: tuple[float, float], radius: float | None, shape: str, start_z: float = 0.0) -> r.AnyHand:
    if isinstance(h, s.MillHand):
        return _mill_hand(h, centre, start_z)
    if isinstance(h, s.SpringHand):  # and its alias eq5.49
        # Eq. 5.49: a spring-damper toward the hand position X_E2, which the live view's
        # mouse (or a script) sets at run time over the `hand` service.
        return r.SpringHandConfig(stiffness_n_per_m=h.stiffness_n_per_m, damping_n_s_per_m=h.damping_n_s_per_m, force_limit_n=h.force_limit_n)
    if isinstance(h, s.ScriptedHand):
        hc = (h.centre_mm[0] * 1e-3, h.centre_mm[1] * 1e-3) if h.centre_mm is not None else centre
        if h.boundary_radius_mm is not None:
            hr = h.boundary_radius_mm * 1e-3
        elif radius is not None:
            hr = radius
        else:
            raise ScenarioError(f"hand.boundary_radius_mm: eq. 6.17 needs the radius at which the hand turns along the boundary, and a {shape} constraint has no single radius; give it")
        if h.along_within_mm * 1e-3 >= hr:
            raise ScenarioError(f"hand.along_within_mm = {h.along_within_mm:g}: must be below the radius where the hand turns ({hr * 1e3:g} mm)")
        return r.ScriptedHandConfig(
            force_n=h.force_n, noise_n=h.noise_n, centre_m=(float(hc[0]), float(hc[1])), boundary_radius_m=hr, start_s=h.start_s, resample_s=h.resample_s, along_within_m=h.along_within_mm * 1e-3
        )
    return r.NoHandConfig()


def _peripherals(p: s.Peripherals) -> r.PeripheralsConfig:
    """[peripherals]: the handpiece's CAN bus and, for the simulated rig, its emulated devices."""
    if p.can not in ("none", "virtual"):
        try:
            parse_can_spec(p.can)
        except CanSpecError as e:
            raise ScenarioError(f"peripherals.can: {e}") from None
    for name, script in (("deadman", p.deadman), ("estop", p.estop)):
        if [t for t, _ in script] != sorted(t for t, _ in script):
            raise ScenarioError(f"peripherals.{name}: give a list of [time_s, pressed] pairs in time order, e.g. [[0.0, true], [2.0, false]]")
    return r.PeripheralsConfig(
        can=p.can,
        devices=p.devices,
        deadman=tuple((float(t), b) for t, b in p.deadman),
        estop=tuple((float(t), b) for t, b in p.estop),
        heartbeat_timeout_s=p.heartbeat_timeout_ms * 1e-3,
        service_timeout_s=p.service_timeout_ms * 1e-3,
        spindle_rpm=p.spindle_rpm,
    )


def _cpu(name: str, v: Any, auto: int | None) -> int | None:
    if v == "auto":
        return auto
    if v == "none":
        return None
    n = os.cpu_count() or 1
    if not 0 <= v < n:
        raise ScenarioError(f'realtime.{name} = {v!r}: give "auto", "none" or a CPU number from 0 to {n - 1}')
    return int(v)


def _realtime(t: s.Realtime, ts2_s: float) -> r.RealtimeConfig:
    """[realtime]: how the target and host processes ask the OS for real-time service (falls back with a
    warning where refused). "auto" pins the target to the last CPU and the host to the first
    when there are at least two."""
    n = os.cpu_count() or 1
    if t.spin_us > ts2_s * 1e6 * 0.9:
        raise ScenarioError(f"realtime.spin_us = {t.spin_us}: must be at most {ts2_s * 1e6 * 0.9:g} (0.9 × Ts2)")
    return r.RealtimeConfig(
        target_fifo_priority=t.target_fifo_priority or None,
        target_cpu=_cpu("target_cpu", t.target_cpu, n - 1 if n > 1 else None),
        host_cpu=_cpu("host_cpu", t.host_cpu, 0 if n > 1 else None),
        lock_memory=t.lock_memory,
        spin_us=t.spin_us,
    )


def _monitor(safety: s.Safety, constraint: Constraint, arm: Arm) -> r.Monitor:
    """[safety]: the target's own checks (2.4 layers 1 and 3) — the force limit, and the position
    monitor's region: the constraint's bounding cylinder, `monitor_margin_mm` beyond it."""
    margin = safety.monitor_margin_mm * 1e-3
    reg = constraint.monitor_region()
    region = r.Region(centre_m=vec2(reg["centre_m"]), radius_m=float(reg["radius_m"]) + margin, z_min_m=float(reg["z_min_m"]) - margin, z_max_m=float(reg["z_max_m"]) + margin)
    return r.Monitor(force_limit_n=safety.force_limit_n, region=region, l1_m=arm.l1_m, l2_m=arm.l2_m)


def _friction(fc: s.FrictionCompensation) -> r.FrictionModel | None:
    """[friction_compensation] as the target's model; its two efforts are required when it is on."""
    if not fc.enabled:
        return None
    for key in ("coulomb_effort", "stiction_effort"):
        if getattr(fc, key) is None:
            raise ScenarioError(f"friction_compensation.{key}: required with enabled = true; run `knee-ctl identify --friction` on the rig and paste the table it prints")
    assert fc.coulomb_effort is not None and fc.stiction_effort is not None
    for j in range(3):
        if fc.stiction_effort[j] < fc.coulomb_effort[j]:
            raise ScenarioError(
                f"friction_compensation.stiction_effort[{j}] = {fc.stiction_effort[j]:g}: below coulomb_effort[{j}] = {fc.coulomb_effort[j]:g}; break-away is at least the sliding friction"
            )
    return r.FrictionModel(coulomb_effort=vec3(fc.coulomb_effort), stiction_effort=vec3(fc.stiction_effort), velocity_band=vec3(fc.velocity_band), share=fc.share)


def _target(tg: s.Target, rates: r.Rates, io: IoScales, monitor: r.Monitor, peripherals: r.PeripheralsConfig, wall: s.Wall, friction: r.FrictionModel | None) -> r.TargetConfig:
    ts2_s = rates.ts2_s
    effort_max = target_limits.dac_effort_max(io.effort_per_volt, io.dac_full_scale_v, io.dac_bits)
    for j in range(3):
        if tg.effort_limit[j] > effort_max[j]:
            raise ScenarioError(f"target.effort_limit[{j}] = {tg.effort_limit[j]:g}: exceeds what the DAC can command ({effort_max[j]:.2f})")
    if tg.velocity_filter_hz > 0.5 / ts2_s:
        raise ScenarioError(f"target.velocity_filter_hz = {tg.velocity_filter_hz}: must be at most {0.5 / ts2_s:g} (half the inner rate, 1/(2·Ts2))")
    lo_us, hi_us = ts2_s * 1e6, min(target_limits.VELOCITY_WINDOW_S_MAX, target_limits.VELOCITY_WINDOW_TICKS_MAX * ts2_s) * 1e6
    if not lo_us <= tg.velocity_window_us <= hi_us:
        raise ScenarioError(
            f"target.velocity_window_us = {tg.velocity_window_us}: must be between Ts2 = {lo_us:g} and {hi_us:g} µs "
            f"({target_limits.VELOCITY_WINDOW_TICKS_MAX} ticks, at most {target_limits.VELOCITY_WINDOW_S_MAX * 1e3:g} ms)"
        )
    bounds = r.Bounds(
        kp_max=target_limits.KP_MAX,
        kd_max=target_limits.KD_MAX,
        ki_max=target_limits.KI_MAX,
        effort_max=effort_max,
        watchdog_min_s=target_limits.WATCHDOG_S_MIN,
        watchdog_max_s=target_limits.WATCHDOG_S_MAX,
        # A wall the scenario asks for is the most the target takes; without one, none.
        wall_stiffness_max_n_per_m=wall.stiffness_n_per_m if wall.enabled else 0.0,
        wall_damping_max_n_s_per_m=wall.damping_n_s_per_m if wall.enabled else 0.0,
    )
    # The target reads the handpiece service itself (2.4, layer 2) when the run has one.
    handpiece_timeout_s = None if peripherals.can == "none" else peripherals.service_timeout_s
    return r.TargetConfig(
        ts2_s=ts2_s,
        ticks_per_host=rates.ticks_per_host,
        ts1_s=None if rates.whole_ticks else rates.ts1_s,
        compute_delay_ticks=tg.compute_delay_ticks,
        velocity_filter_hz=tg.velocity_filter_hz,
        velocity_window_s=tg.velocity_window_us / 1e6,
        handpiece_timeout_s=handpiece_timeout_s,
        bounds=bounds,
        io=io,
        monitor=monitor,
        friction=friction,
        wall_hand_force_share=wall.hand_force_share if wall.enabled else 0.0,
    )


def resolve_scenario(sc: s.Scenario, base: Path) -> r.Resolved:
    """The checked scenario file `sc` (relative paths from `base`) in SI, with the checks
    between fields."""
    rates = resolve_rates(sc.rates)
    rig_toml = _rig_text(sc.rig, base)
    try:
        rig = decode_rig(_native.parse_rig(rig_toml))
    except _native.ConfigError as e:
        raise ScenarioError(inputs.one_line(str(e))) from None
    except msgspec.ValidationError as e:
        raise ScenarioError(f"rig.file = {sc.rig.file!r}: its driver describes a robot this host cannot model ({e}); a scenario needs a three-axis arm rig (as thesis-3dof)") from None
    arm = Arm(rig.arm.l1_m, rig.arm.l2_m)
    q0 = list(rig.q0)
    start = arm.forward(q0)

    plan = None
    if isinstance(sc.cutting, s.MaterialCutting):
        stated_spec, cuts = None, sc.cutting
        if cuts.plan == "surface":
            # The cutter's centre obeys the surface to leave offset inward by the cutter.
            stated_spec = resolve_constraint(sc.constraint, start, arm, base, sc.safety.monitor_margin_mm * 1e-3)[0]
            sc = msgspec.structs.replace(sc, constraint=offset_for_cutter(sc.constraint, cuts.cutter))
        plan = r.PlanConfig(stated=cuts.plan, constraint=stated_spec)
    constraint, volume, radius = resolve_constraint(sc.constraint, start, arm, base, sc.safety.monitor_margin_mm * 1e-3)
    at_start = volume.query(*start)
    if at_start.zone == 3:
        # The first cycle would pull the cutter onto the boundary: a jump.
        raise ScenarioError(
            f"constraint: the cutter's start ({start[0] * 1e3:.1f}, {start[1] * 1e3:.1f}, {start[2] * 1e3:.1f}) mm is in zone III, "
            f"{-at_start.distance_m * 1e3:.2f} mm past the boundary; move the constraint (centre_mm, points_mm) so that the start is inside it"
        )
    io = rig.io
    effort_limit = vec3(sc.target.effort_limit)
    strategy = _strategy(sc.strategy, io, rig, rates.ts1_s, effort_limit)
    hand = _hand(sc.hand, (constraint["centre_m"][0], constraint["centre_m"][1]), radius, constraint["shape"], float(start[2]))
    monitor = _monitor(sc.safety, volume, arm)
    peripherals = _peripherals(sc.peripherals)
    # The wall strategy is the free zone's gains and the wall: [wall] is on with it.
    wall = sc.wall if sc.wall.enabled or not isinstance(sc.strategy, s.WallStrategy) else msgspec.structs.replace(sc.wall, enabled=True)
    friction = _friction(sc.friction_compensation)
    target = _target(sc.target, rates, io, monitor, peripherals, wall, friction)
    wall_stability(wall, volume, strategy, rig, target)
    realtime = _realtime(sc.realtime, rates.ts2_s)
    cutting, cutting_warnings = resolve_cutting(sc.cutting, arm, (float(start[0]), float(start[1]), float(start[2])), base)
    warnings = list(cutting_warnings)
    if isinstance(hand, r.MillHandConfig) and isinstance(cutting, r.MaterialCuttingConfig) and hand.step_over_m >= cutting.cutter.diameter_m:
        raise ScenarioError(
            f"hand.step_over_mm = {hand.step_over_m * 1e3:g}: must be under the cutter's diameter "
            f"(cutting.cutter.diameter_mm = {cutting.cutter.diameter_m * 1e3:g}), or the raster leaves ridges uncut between its lines"
        )
    if isinstance(hand, r.SpringHandConfig) and hand.force_limit_n >= monitor.force_limit_n:
        warnings.append(
            f"hand.force_limit_n = {hand.force_limit_n:g} N reaches safety.force_limit_n = {monitor.force_limit_n:g} N: "
            "a hard pull will put the robot in the safe state (cause force); lower it to feel the constraint instead"
        )
    if wall.enabled and wall.hand_force_share > 0.0 and isinstance(strategy, r.DampingConfig) and strategy.normal_feedforward:
        # 5.41's θ̇_d2 is the torque −Jᵀ F_n through the law's K_d; the wall's take-up is the
        # same −F_n at the inner rate. Both would cancel the push twice and hold the cutter
        # F/k inside the plane.
        strategy = msgspec.structs.replace(strategy, normal_feedforward=False)
        warnings.append(
            "strategy.normal_feedforward: off with [wall] hand_force_share > 0, which takes up the hand's outward push in the target "
            "(eq. 5.39 at the inner rate); with both the push is cancelled twice. Set strategy.normal_feedforward = false, "
            "or wall.hand_force_share = 0 to keep 5.41"
        )
    warnings = gain_bounds(sc.safety, strategy, rig, q0) + coupled_stability(sc.safety, constraint, volume, strategy, rig, target) + warnings
    for key, lim in (("kp_boundary", target_limits.KP_MAX), ("kd_boundary", target_limits.KD_MAX), ("kp_free", target_limits.KP_MAX), ("kd_free", target_limits.KD_MAX)):
        gains = getattr(strategy, key)
        for j in range(3):
            if gains[j] > lim[j]:
                raise ScenarioError(f"strategy.{key}[{j}] = {gains[j]:g} (SI): above the target's bound {lim[j]:g}; lower it")
    try:
        _native.check_target_config(encode_json(target))
    except _native.ConfigError as e:
        raise ScenarioError(str(e)) from None
    return r.Resolved(
        seed=sc.seed,
        duration_s=sc.duration_s,
        rates=rates,
        rig_toml=rig_toml,
        rig=rig,
        constraint=constraint,
        strategy=strategy,
        hand=hand,
        cutting=cutting,
        target=target,
        interpreter=r.InterpreterSettings(
            watchdog_s=sc.target.watchdog_ms * 1e-3,
            effort_limit=effort_limit,
            cutter=sc.target.cutter,
            wall=r.WallSettings(stiffness_n_per_m=wall.stiffness_n_per_m, damping_n_s_per_m=wall.damping_n_s_per_m, lead_s=0.5 * rates.ts1_s) if wall.enabled else None,
        ),
        realtime=realtime,
        peripherals=peripherals,
        warnings=tuple(warnings),
        plan=plan,
        registration=resolve_registration(sc.registration, cutting),
    )
