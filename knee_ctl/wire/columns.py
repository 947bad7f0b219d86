"""The unit and meaning of every column of ``telemetry.npz`` and ``host_cycles.npz``.

One table, so that the CSV header, the MCAP schema's descriptions and the plots' labels agree
with each other and with the DPM table of docs/dpm.md. Joint vectors are [θ1, θ2, z]: the first two
elements are rotations (rad), the third is the Z ball screw (m); hand forces are in the base
frame (N).
"""

from __future__ import annotations

from knee_ctl.wire.messages import REJECTIONS, SAFE_CAUSES, STATE


def _codes(names: list[str]) -> str:
    return ", ".join(f"{i} {n}" for i, n in enumerate(names))


#: The state bits, from the compiled layout (so the text follows the target's).
FLAG_BITS = ", ".join(f"{name} {bit}" for name, bit in sorted(STATE.items(), key=lambda kv: kv[1]))

_JOINT = ("rad", "rad", "m")
_JOINT_RATE = ("rad/s", "rad/s", "m/s")
_EFFORT = ("N·m", "N·m", "N")

#: Telemetry column → (unit or "" when it is a count, a code or a bit set, meaning).
STATE_COLUMN_DOCS: dict[str, tuple[str, str]] = {
    "tick": ("", "tick number (counts Ts2 periods from the start)"),
    "time_s": ("s", "tick × Ts2, the target's clock"),
    "flags": ("", f"state bits: {FLAG_BITS}"),
    "safe_cause": ("", f"why the target is in the safe state: {_codes(SAFE_CAUSES)}"),
    "last_rejection": ("", f"fault of the last refused command: {_codes(REJECTIONS)}"),
    **{f"q{i}": (_JOINT[i], f"joint position θ{i + 1}" if i < 2 else "Z position") for i in range(3)},
    **{f"dq{i}": (_JOINT_RATE[i], f"joint velocity θ̇{i + 1}" if i < 2 else "Z velocity") for i in range(3)},
    **{f"q_d{i}": (_JOINT[i], f"desired position θ_d{i + 1}" if i < 2 else "desired Z position") for i in range(3)},
    **{f"effort{i}": (_EFFORT[i], f"effort sent to joint {i + 1}, after DAC quantisation") for i in range(3)},
    **{f"force_n{i}": ("N", f"calibrated hand force along {'XYZ'[i]}, base frame") for i in range(3)},
    **{f"counts{i}": ("", f"raw encoder counts, joint {i + 1}") for i in range(3)},
    **{f"adc{i}": ("", f"raw 12-bit ADC code V_{'xyz'[i]}") for i in range(3)},
    **{f"dac{i}": ("", f"raw 12-bit DAC code, joint {i + 1}") for i in range(3)},
    "cmd_seq": ("", "sequence number of the command in force"),
    "cmd_state_tick": ("", "tick of the state the command in force was computed from"),
    "cmd_accepted_tick": ("", "tick at which the command in force was accepted"),
    "commands_accepted": ("", "commands accepted so far"),
    "commands_rejected": ("", "commands refused so far"),
    "safe_entries": ("", "entries into the safe state so far"),
    "overruns": ("", "deadlines skipped so far"),
    "period_s": ("s", "time since the previous tick"),
    "lateness_s": ("s", "time past the deadline at wake-up (0 on simulated time)"),
    "compute_s": ("s", "work of the previous tick (0 on simulated time)"),
    "wall_force_n": ("N", "the wall's force along its normal (≤ 0; 0 off the wall or without one)"),
    "wall_energy_j": ("J", "the wall's passivity observer: energy the wall has absorbed (≥ 0)"),
    "layout_version": ("", "DPM layout version"),
}

#: Host-cycle column → (unit, meaning); the columns of ``knee_ctl.run_folder.write.HOST_COLUMNS``.
HOST_COLUMN_DOCS: dict[str, tuple[str, str]] = {
    "state_tick": ("", "tick of the state the cycle read"),
    "state_time_s": ("s", "time of that state"),
    "seq": ("", "sequence number of the command written"),
    "compute_s": ("s", "host compute of the cycle (0 on simulated time)"),
    "zone": ("", "zone of the cutter: 1 free, 2 resistive, 3 forbidden"),
    "distance_m": ("m", "distance inside the zone II/III boundary (negative: into zone III)"),
    "rearm": ("", "1 if the cycle asked the target to re-arm"),
}

#: Columns whose values are whole numbers (written as integers in CSV and JSON).
INTEGER_STATE_COLUMNS = frozenset(
    ["tick", "flags", "safe_cause", "last_rejection", "cmd_seq", "cmd_state_tick", "cmd_accepted_tick", "commands_accepted", "commands_rejected", "safe_entries", "overruns", "layout_version"]
    + [f"{p}{i}" for p in ("counts", "adc", "dac") for i in range(3)]
)
INTEGER_HOST_COLUMNS = frozenset(["state_tick", "seq", "zone", "rearm"])


def unit(column: str, docs: dict[str, tuple[str, str]] = STATE_COLUMN_DOCS) -> str:
    """The column's unit, "" when it has none or is unknown."""
    return docs.get(column, ("", ""))[0]
