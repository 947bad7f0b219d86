"""The DPM's byte layout as a Markdown table (``knee-ctl layout``), from the Rust structs."""

from __future__ import annotations

from knee_ctl import _native


def _bits(flags: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in flags.items())


def _codes(names: list[str]) -> str:
    return ", ".join(f"{i} {n}" for i, n in enumerate(names))


_DOCS = {
    ("Command", "flags"): _bits(_native.COMMAND_FLAGS),
    ("Command", "fault_code"): "with FAULT: the safe-state cause asked for (a `safe_cause` code)",
    ("Command", "reserved"): "0",
    ("Command", "seq"): "strictly increasing; stale numbers are refused",
    ("Command", "state_tick"): "tick of the state the command was computed from",
    ("Command", "host_time_s"): "s, host clock",
    ("Command", "q_d"): "θ_d: rad, rad, m",
    ("Command", "dq_d"): "θ̇_d: rad/s, rad/s, m/s",
    ("Command", "kp"): "K_p row-major: N·m/rad (row 3: N/m)",
    ("Command", "kd"): "K_d row-major: N·m·s/rad (row 3: N·s/m)",
    ("Command", "ki"): "K_i row-major: N·m/(rad·s) (row 3: N/(m·s))",
    ("Command", "integral_limit"): "clamp of the integral term: N·m, N·m, N",
    ("Command", "tau_ff"): "feed-forward: N·m, N·m, N",
    ("Command", "effort_limit"): "saturation: N·m, N·m, N",
    ("Command", "watchdog_s"): "s without a fresh command before the safe state",
    ("State", "flags"): _bits(_native.STATE_FLAGS),
    ("State", "safe_cause"): _codes(_native.SAFE_CAUSES),
    ("State", "last_rejection"): _codes(_native.REJECTIONS),
    ("State", "time_s"): "s, tick × Ts2",
    ("State", "q"): "θ from encoder counts: rad, rad, m",
    ("State", "dq"): "θ̇ (filtered count difference): rad/s, rad/s, m/s",
    ("State", "q_d"): "θ_d in force",
    ("State", "effort"): "effort sent (after DAC quantisation): N·m, N·m, N",
    ("State", "force_n"): "calibrated hand force, base frame, N",
    ("State", "encoder_counts"): "raw counts",
    ("State", "adc_codes"): "raw 12-bit codes V_x, V_y, V_z",
    ("State", "dac_codes"): "raw 12-bit codes",
    ("State", "cmd_seq"): "seq of the command in force",
    ("State", "period_s"): "s since the previous tick",
    ("State", "lateness_s"): "s past the deadline at wake-up",
    ("State", "compute_s"): "s of work in the previous tick",
    ("TelemetryBlock", "count"): "valid states (the last block may be partial)",
    ("TelemetryBlock", "block_seq"): "+1 per block; a jump is a gap",
    ("TelemetryBlock", "states"): "consecutive ticks",
    ("HandpieceSample", "layout_version"): "1 (its own version)",
    ("HandpieceSample", "flags"): _bits(_native.HANDPIECE_FLAGS),
    ("HandpieceSample", "seq"): "strictly increasing; stale numbers are refused",
    ("HandpieceSample", "time_s"): "s, the handpiece process's clock at the poll",
    ("HandpieceSample", "spindle_speed_rpm"): "rpm, as the spindle reports it",
    ("HandpieceSample", "spindle_current_a"): "A, as the spindle reports it",
    ("HandpieceSample", "frames_received"): "CAN frames taken in so far",
    ("HostCycle", "layout_version"): "1 (its own version)",
    ("HostCycle", "zone"): "1, 2 or 3",
    ("HostCycle", "cmd_seq"): "seq of the command this cycle wrote",
    ("HostCycle", "state_tick"): "tick of the state the cycle read",
    ("HostCycle", "time_s"): "s, that state's target time",
    ("HostCycle", "distance_m"): "m to the zone II/III boundary (> 0 beyond it)",
    ("HostCycle", "compute_s"): "s, the host's compute for this cycle",
    ("HostCycle", "constraint_swaps"): "drawn constraints swapped in so far",
    ("HostCycle", "rearm"): "1 when the cycle asked for a re-arm",
    ("HostCycle", "drawn_seq"): "seq of the last drawn constraint the host answered (0: none)",
    ("HostCycle", "drawn_result"): _codes(list(_native.DRAWN_RESULTS)).lower(),
    ("HostCycle", "reserved"): "0",
    ("DrawnConstraint", "layout_version"): "1 (its own version)",
    ("DrawnConstraint", "count"): f"points used, at most {_native.DRAWN_MAX_POINTS}",
    ("DrawnConstraint", "seq"): "strictly increasing",
    ("DrawnConstraint", "points_m"): "the closed curve in the base frame's XY plane, m",
    ("HandInput", "layout_version"): "1 (its own version)",
    ("HandInput", "on_handle"): "1 holds the handle, 0 off",
    ("HandInput", "seq"): "strictly increasing; stale numbers are refused",
    ("HandInput", "anchor_m"): "X_E2 of eq. 5.49, base frame, m",
    ("WorkpieceBlocks", "layout_version"): "1 (its own version)",
    ("WorkpieceBlocks", "count"): f"blocks used, at most {_native.WORKPIECE_MAX_BLOCKS}",
    ("WorkpieceBlocks", "seq"): "increments by one per sample: a gap is a sample lost",
    ("WorkpieceBlocks", "time_s"): "s, target time of the tick after which the blocks were taken",
    ("WorkpieceBlocks", "removed_m3"): "m³ removed so far",
    ("WorkpieceBlocks", "origin_m"): "the grid's lowest corner, base frame, m",
    ("WorkpieceBlocks", "voxel_m"): "m, the voxels' edge",
    ("WorkpieceBlocks", "dims"): "voxels along x, y, z",
    ("WorkpieceBlocks", "more"): "1: blocks taken before `time_s` follow in the next samples",
    ("WorkpieceBlocks", "blocks"): "(bi, bj, bk) of each 8³ block: voxels 8bi..8bi + 8, …",
    ("WorkpieceBlocks", "voxels"): "each block's 512 material codes (0 empty), (i, j, k) at (i·8 + j)·8 + k; past the grid 0",
}


def markdown() -> str:
    sizes = dict(_native.dpm_struct_sizes())
    v = _native.LAYOUT_VERSION
    lines = [
        f"Layout version {v}; little-endian, `#[repr(C)]`, no padding; iceoryx2 type names "
        f"`knee_ctl.Command.v{v}`, `knee_ctl.State.v{v}`, `knee_ctl.TelemetryBlock.v{v}`; the samples of the other services carry "
        "versions of their own (`knee_ctl.Handpiece.v1`, `knee_ctl.HostCycle.v1`, `knee_ctl.DrawnConstraint.v1`, `knee_ctl.HandInput.v1`, `knee_ctl.CanFrame.v1`, `knee_ctl.WorkpieceBlocks.v1`).",
        "",
        "| struct | field | offset | bytes | type | meaning |",
        "| --- | --- | ---: | ---: | --- | --- |",
    ]
    for structure, name, offset, size, rust_type in _native.dpm_layout():
        lines.append(f"| {structure} ({sizes[structure]} B) | `{name}` | {offset} | {size} | `{rust_type}` | {_DOCS.get((structure, name), '')} |")
    return "\n".join(lines)
