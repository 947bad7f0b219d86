"""The JSON Schemas of the recording's and the export's channels (``/knee/state``,
``/knee/host_cycle``, ``/knee/summary``), and the builders that the live channels of
:mod:`knee_ctl.recording.channels` use too: one description per field, with its unit.

A leaf module: the recorder writing run.mcap and the export writing export.mcap after the fact
(:mod:`knee_ctl.run_folder.export_mcap`, whose docstring tables every field) read the same schemas.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from knee_ctl.wire.columns import FLAG_BITS
from knee_ctl.wire.messages import REJECTIONS, SAFE_CAUSES, STATE

STATE_TOPIC = "/knee/state"
HOST_TOPIC = "/knee/host_cycle"
SUMMARY_TOPIC = "/knee/summary"

SCHEMA_URI = "https://json-schema.org/draft/2020-12/schema"


def num(desc: str) -> dict[str, Any]:
    return {"type": "number", "description": desc}


def integer(desc: str) -> dict[str, Any]:
    return {"type": "integer", "description": desc}


def boolean(desc: str) -> dict[str, Any]:
    return {"type": "boolean", "description": desc}


def vec3(desc: str, kind: str = "number") -> dict[str, Any]:
    return {"type": "array", "items": {"type": kind}, "minItems": 3, "maxItems": 3, "description": desc}


def obj(title: str, desc: str, props: dict[str, Any], required: list[str] | None = None, extra: bool = False) -> dict[str, Any]:
    return {
        "$schema": SCHEMA_URI,
        "title": title,
        "description": desc,
        "type": "object",
        "properties": props,
        "required": list(props) if required is None else required,
        "additionalProperties": extra,
    }


FLAG_FIELDS = {name.lower(): name for name, _ in sorted(STATE.items(), key=lambda kv: kv[1])}

STATE_SCHEMA = obj(
    "knee_ctl.State",
    "One tick of the target (the DSP role), every Ts2. Joint vectors are [θ1, θ2, z].",
    {
        "tick": integer("tick number: Ts2 periods since the start"),
        "time_s": num("target time, tick × Ts2, s"),
        "flags": integer(f"state bits: {FLAG_BITS}"),
        **{k: boolean(f"{bit} bit of flags") for k, bit in FLAG_FIELDS.items()},
        "safe_cause": {"type": "string", "enum": SAFE_CAUSES, "description": "why the target is in the safe state (none when it is not)"},
        "last_rejection": {"type": "string", "enum": REJECTIONS, "description": "fault of the last command the target refused (none: no refusal yet)"},
        "q": vec3("joint position from the encoders: θ1 rad, θ2 rad, z m"),
        "dq": vec3("joint velocity (filtered count difference): rad/s, rad/s, m/s"),
        "q_d": vec3("desired position in force: rad, rad, m"),
        "effort": vec3("effort sent, after DAC quantisation: N·m, N·m, N"),
        "force_n": vec3("calibrated hand force in the base frame: N along x, y, z"),
        "cutter_xyz_m": vec3("cutter position by forward kinematics (eq. 6.1) of q, base frame: m, m, m"),
        "encoder_counts": vec3("raw encoder counts per joint", "integer"),
        "adc_codes": vec3("raw 12-bit ADC codes of the force bridges V_x, V_y, V_z", "integer"),
        "dac_codes": vec3("raw 12-bit DAC codes per joint", "integer"),
        "cmd_seq": integer("sequence number of the command in force (0: none yet)"),
        "cmd_state_tick": integer("tick of the state the command in force was computed from"),
        "cmd_accepted_tick": integer("tick at which the command in force was accepted"),
        "commands_accepted": integer("commands accepted so far"),
        "commands_rejected": integer("commands refused so far"),
        "safe_entries": integer("entries into the safe state so far"),
        "overruns": integer("deadlines skipped so far"),
        "period_s": num("time since the previous tick, s"),
        "lateness_s": num("time past the deadline at wake-up, s (0 on simulated time)"),
        "compute_s": num("work of the previous tick, s (0 on simulated time)"),
        "wall_force_n": num("the wall's force along its normal this tick, N (≤ 0; 0 off the wall or without one)"),
        "wall_energy_j": num("the wall's passivity observer: energy the wall has absorbed, J (≥ 0)"),
        "layout_version": integer("DPM layout version"),
    },
)
STATE_SCHEMA["required"].remove("cutter_xyz_m")

HOST_SCHEMA = obj(
    "knee_ctl.HostCycle",
    "One cycle of the host (the PC role), every Ts1: what it read and what it decided.",
    {
        "state_tick": integer("tick of the state the cycle read"),
        "state_time_s": num("time of that state, s"),
        "seq": integer("sequence number of the command written"),
        "compute_s": num("host compute of the cycle, s (0 on simulated time)"),
        "zone": {"type": "integer", "enum": [1, 2, 3], "description": "zone of the cutter: 1 free, 2 resistive, 3 forbidden"},
        "distance_m": num("distance inside the zone II/III boundary, m (negative: penetration into zone III)"),
        "rearm": boolean("the cycle asked the target to re-arm after an automatic safe state"),
    },
)


def percentiles(desc: str) -> dict[str, Any]:
    n = {"type": ["number", "null"]}
    return {"type": "object", "description": desc, "properties": {"p50": n, "p99": n, "max": n}}


SUMMARY_SCHEMA = obj(
    "knee_ctl.Summary",
    "summary.json of the run (keys documented in the README); a real-time run adds keys.",
    {
        "mode": {"type": "string", "enum": ["run", "sim"], "description": "run: the processes in real time; sim: lockstep"},
        "strategy": {"type": "string", "description": "force-control strategy"},
        "duration_s": num("time from the first to the last tick, s"),
        "ts1_s": num("host period Ts1, s"),
        "ts2_s": num("target period Ts2, s"),
        "seed": integer("seed of the hand's noise"),
        "ticks": integer("ticks logged"),
        "host_cycles": integer("host cycles logged"),
        "max_penetration_mm": num("largest distance past the zone II/III boundary, mm"),
        "mean_free_zone_speed_mm_s": num("mean cutter speed in zone I while driven, mm/s"),
        "overruns": integer("target deadlines skipped"),
        "missed_host_cycles": integer("host periods with no command"),
        "safe_state_entries": {
            "type": "array",
            "description": "each entry into the safe state after start-up",
            "items": {"type": "object", "properties": {"tick": {"type": "integer"}, "time_s": {"type": "number"}, "cause": {"type": "string", "enum": SAFE_CAUSES}}},
        },
        "telemetry_gaps": integer("ticks missing from the log"),
        "layout_version": integer("DPM layout version"),
        "commands_accepted": integer("commands the target accepted"),
        "commands_rejected": integer("commands the target refused"),
        "commands_in_force": integer("distinct commands that were in force"),
        "time_in_zone_s": {"type": "object", "description": "time spent in each zone, s", "additionalProperties": {"type": "number"}},
        "host_compute_us": {**percentiles("host compute per cycle, µs (real-time runs; null in lockstep, which has no host clock)"), "type": ["object", "null"]},
        "tick_lateness_us": percentiles("tick lateness, µs (real-time runs)"),
        "tick_compute_us": percentiles("tick compute, µs (real-time runs)"),
        "command_age_ms": percentiles("age of the command in force, ms (real-time runs)"),
    },
    required=["mode", "strategy", "duration_s", "ts1_s", "ts2_s", "ticks", "host_cycles", "max_penetration_mm"],
    extra=True,
)

SCHEMAS = {STATE_TOPIC: STATE_SCHEMA, HOST_TOPIC: HOST_SCHEMA, SUMMARY_TOPIC: SUMMARY_SCHEMA}


def json_rows(values: np.ndarray) -> list[list[Any]]:
    """Rows as Python floats, with None where a value is not finite (JSON has no NaN)."""
    finite = np.isfinite(values)
    if finite.all():
        out: list[list[Any]] = values.tolist()
        return out
    obj = values.astype(object)
    obj[~finite] = None
    rows_: list[list[Any]] = obj.tolist()
    return rows_
