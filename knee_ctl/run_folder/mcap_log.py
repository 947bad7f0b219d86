"""``DIR/export.mcap``: a run folder's tables written after the fact as MCAP (for folders from
before the recorder, whose log is telemetry.npz; a run's own log is run.mcap, recorded as it
went — knee_ctl.recording), the full-rate log in MCAP, the robotics log format that Foxglove and
PlotJuggler open directly.

Messages are JSON (message encoding ``json``) and each channel carries a JSON Schema (schema
encoding ``jsonschema``) whose ``description``s give every field's unit. Times are in
nanoseconds on the target's clock, which is the only clock of a run: a message's
``log_time`` (= ``publish_time``) is the tick's target time, tick × Ts2. Joint vectors are
[θ1, θ2, z]; Cartesian vectors [x, y, z] in the base frame. Bit and cause names come from
the compiled layout (``knee_ctl.wire.messages``: ``STATE``, ``SAFE_CAUSES``, ``REJECTIONS``), so
the schemas follow the target's layout version.

``/knee/state`` — one message per tick (schema ``knee_ctl.State``), ``sequence`` = tick mod 2³²:

=====================  ==================  ==========================================
field                  unit                meaning
=====================  ==================  ==========================================
tick                   —                   tick number (Ts2 periods from the start)
time_s                 s                   tick × Ts2
flags                  —                   state bits (SAFE 1, SERVO_ON 2, BRAKE_ON 4, CUTTER_ON 8, FINAL 16, ...)
safe, servo_on,        —                   each bit as a boolean, named after it in lower case
brake_on, cutter_on,
final, ...
safe_cause             —                   name (none, startup, watchdog, stop, host_fault, ...)
last_rejection         —                   name of the last refused command's fault (none: none yet)
q                      rad, rad, m         joint position from the encoders
dq                     rad/s, rad/s, m/s   joint velocity
q_d                    rad, rad, m         desired position in force
effort                 N·m, N·m, N         effort sent, after DAC quantisation
force_n                N, N, N             calibrated hand force, base frame
cutter_xyz_m           m, m, m             cutter position, forward kinematics (6.1) of q;
                                           only when the folder has scenario.json
encoder_counts         counts              raw encoder counts
adc_codes              codes               raw 12-bit ADC codes V_x, V_y, V_z
dac_codes              codes               raw 12-bit DAC codes
cmd_seq                —                   sequence number of the command in force
cmd_state_tick         —                   tick of the state that command was computed from
cmd_accepted_tick      —                   tick at which it was accepted
commands_accepted      —                   running count
commands_rejected      —                   running count
safe_entries           —                   running count of entries into the safe state
overruns               —                   running count of skipped deadlines
period_s               s                   time since the previous tick
lateness_s             s                   past the deadline at wake-up (0 on simulated time)
compute_s              s                   work of the previous tick (0 on simulated time)
wall_force_n           N                   the wall's force along its normal (≤ 0; 0 without one)
wall_energy_j          J                   the wall's passivity observer (≥ 0)
layout_version         —                   DPM layout version
=====================  ==================  ==========================================

``/knee/host_cycle`` — one message per host cycle (schema ``knee_ctl.HostCycle``), at the
time of the state it read, ``sequence`` = the command's seq mod 2³²:

=====================  ==================  ==========================================
state_tick             —                   tick of the state the cycle read
state_time_s           s                   its time
seq                    —                   sequence number of the command written
compute_s              s                   host compute (0 on simulated time)
zone                   —                   1 free, 2 resistive, 3 forbidden
distance_m             m                   inside the zone II/III boundary (< 0: into zone III)
rearm                  —                   the cycle asked the target to re-arm
=====================  ==================  ==========================================

``/knee/summary`` — one message at the last tick's time (schema ``knee_ctl.Summary``):
summary.json as written by the run (its keys are documented in docs/running.md); the schema
names the keys every run has, a real-time run adds more.

The file also holds scenario.json as an attachment (``application/json``) and the run's
mode, strategy, seed and rates as metadata ``knee_ctl``. JSON has no NaN or infinity: a
non-finite value (never produced by the target, so a sign of damage) is written as null,
which the schema then refuses.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

import knee_ctl
from knee_ctl.run_folder.columns import FLAG_BITS
from knee_ctl.run_folder.read import RunFolder
from knee_ctl.run_folder.write import write_atomically
from knee_ctl.wire.messages import REJECTIONS, SAFE_CAUSES, STATE, STATE_COLUMNS

STATE_TOPIC = "/knee/state"
HOST_TOPIC = "/knee/host_cycle"
SUMMARY_TOPIC = "/knee/summary"
#: Not run.mcap: that is the recording made during the run, which this export never replaces.
FILE_NAME = "export.mcap"

_SCHEMA_URI = "https://json-schema.org/draft/2020-12/schema"


def _num(desc: str) -> dict[str, Any]:
    return {"type": "number", "description": desc}


def _int(desc: str) -> dict[str, Any]:
    return {"type": "integer", "description": desc}


def _bool(desc: str) -> dict[str, Any]:
    return {"type": "boolean", "description": desc}


def _vec3(desc: str, kind: str = "number") -> dict[str, Any]:
    return {"type": "array", "items": {"type": kind}, "minItems": 3, "maxItems": 3, "description": desc}


def _obj(title: str, desc: str, props: dict[str, Any], required: list[str] | None = None, extra: bool = False) -> dict[str, Any]:
    return {
        "$schema": _SCHEMA_URI,
        "title": title,
        "description": desc,
        "type": "object",
        "properties": props,
        "required": list(props) if required is None else required,
        "additionalProperties": extra,
    }


_FLAG_FIELDS = {name.lower(): name for name, _ in sorted(STATE.items(), key=lambda kv: kv[1])}

STATE_SCHEMA = _obj(
    "knee_ctl.State",
    "One tick of the target (the DSP role), every Ts2. Joint vectors are [θ1, θ2, z].",
    {
        "tick": _int("tick number: Ts2 periods since the start"),
        "time_s": _num("target time, tick × Ts2, s"),
        "flags": _int(f"state bits: {FLAG_BITS}"),
        **{k: _bool(f"{bit} bit of flags") for k, bit in _FLAG_FIELDS.items()},
        "safe_cause": {"type": "string", "enum": SAFE_CAUSES, "description": "why the target is in the safe state (none when it is not)"},
        "last_rejection": {"type": "string", "enum": REJECTIONS, "description": "fault of the last command the target refused (none: no refusal yet)"},
        "q": _vec3("joint position from the encoders: θ1 rad, θ2 rad, z m"),
        "dq": _vec3("joint velocity (filtered count difference): rad/s, rad/s, m/s"),
        "q_d": _vec3("desired position in force: rad, rad, m"),
        "effort": _vec3("effort sent, after DAC quantisation: N·m, N·m, N"),
        "force_n": _vec3("calibrated hand force in the base frame: N along x, y, z"),
        "cutter_xyz_m": _vec3("cutter position by forward kinematics (eq. 6.1) of q, base frame: m, m, m"),
        "encoder_counts": _vec3("raw encoder counts per joint", "integer"),
        "adc_codes": _vec3("raw 12-bit ADC codes of the force bridges V_x, V_y, V_z", "integer"),
        "dac_codes": _vec3("raw 12-bit DAC codes per joint", "integer"),
        "cmd_seq": _int("sequence number of the command in force (0: none yet)"),
        "cmd_state_tick": _int("tick of the state the command in force was computed from"),
        "cmd_accepted_tick": _int("tick at which the command in force was accepted"),
        "commands_accepted": _int("commands accepted so far"),
        "commands_rejected": _int("commands refused so far"),
        "safe_entries": _int("entries into the safe state so far"),
        "overruns": _int("deadlines skipped so far"),
        "period_s": _num("time since the previous tick, s"),
        "lateness_s": _num("time past the deadline at wake-up, s (0 on simulated time)"),
        "compute_s": _num("work of the previous tick, s (0 on simulated time)"),
        "wall_force_n": _num("the wall's force along its normal this tick, N (≤ 0; 0 off the wall or without one)"),
        "wall_energy_j": _num("the wall's passivity observer: energy the wall has absorbed, J (≥ 0)"),
        "layout_version": _int("DPM layout version"),
    },
)
STATE_SCHEMA["required"].remove("cutter_xyz_m")

HOST_SCHEMA = _obj(
    "knee_ctl.HostCycle",
    "One cycle of the host (the PC role), every Ts1: what it read and what it decided.",
    {
        "state_tick": _int("tick of the state the cycle read"),
        "state_time_s": _num("time of that state, s"),
        "seq": _int("sequence number of the command written"),
        "compute_s": _num("host compute of the cycle, s (0 on simulated time)"),
        "zone": {"type": "integer", "enum": [1, 2, 3], "description": "zone of the cutter: 1 free, 2 resistive, 3 forbidden"},
        "distance_m": _num("distance inside the zone II/III boundary, m (negative: penetration into zone III)"),
        "rearm": _bool("the cycle asked the target to re-arm after an automatic safe state"),
    },
)


def _pct(desc: str) -> dict[str, Any]:
    n = {"type": ["number", "null"]}
    return {"type": "object", "description": desc, "properties": {"p50": n, "p99": n, "max": n}}


SUMMARY_SCHEMA = _obj(
    "knee_ctl.Summary",
    "summary.json of the run (keys documented in the README); a real-time run adds keys.",
    {
        "mode": {"type": "string", "enum": ["run", "sim"], "description": "run: the processes in real time; sim: lockstep"},
        "strategy": {"type": "string", "description": "force-control strategy"},
        "duration_s": _num("time from the first to the last tick, s"),
        "ts1_s": _num("host period Ts1, s"),
        "ts2_s": _num("target period Ts2, s"),
        "seed": _int("seed of the hand's noise"),
        "ticks": _int("ticks logged"),
        "host_cycles": _int("host cycles logged"),
        "max_penetration_mm": _num("largest distance past the zone II/III boundary, mm"),
        "mean_free_zone_speed_mm_s": _num("mean cutter speed in zone I while driven, mm/s"),
        "overruns": _int("target deadlines skipped"),
        "missed_host_cycles": _int("host periods with no command"),
        "safe_state_entries": {
            "type": "array",
            "description": "each entry into the safe state after start-up",
            "items": {"type": "object", "properties": {"tick": {"type": "integer"}, "time_s": {"type": "number"}, "cause": {"type": "string", "enum": SAFE_CAUSES}}},
        },
        "telemetry_gaps": _int("ticks missing from the log"),
        "layout_version": _int("DPM layout version"),
        "commands_accepted": _int("commands the target accepted"),
        "commands_rejected": _int("commands the target refused"),
        "commands_in_force": _int("distinct commands that were in force"),
        "time_in_zone_s": {"type": "object", "description": "time spent in each zone, s", "additionalProperties": {"type": "number"}},
        "host_compute_us": {**_pct("host compute per cycle, µs (real-time runs; null in lockstep, which has no host clock)"), "type": ["object", "null"]},
        "tick_lateness_us": _pct("tick lateness, µs (real-time runs)"),
        "tick_compute_us": _pct("tick compute, µs (real-time runs)"),
        "command_age_ms": _pct("age of the command in force, ms (real-time runs)"),
    },
    required=["mode", "strategy", "duration_s", "ts1_s", "ts2_s", "ticks", "host_cycles", "max_penetration_mm"],
    extra=True,
)

SCHEMAS = {STATE_TOPIC: STATE_SCHEMA, HOST_TOPIC: HOST_SCHEMA, SUMMARY_TOPIC: SUMMARY_SCHEMA}


def _rows(values: np.ndarray) -> list[list[Any]]:
    """Rows as Python floats, with None where a value is not finite (JSON has no NaN)."""
    finite = np.isfinite(values)
    if finite.all():
        return values.tolist()
    obj = values.astype(object)
    obj[~finite] = None
    return obj.tolist()


def _host_messages(run: RunFolder) -> list[bytes]:
    if len(run.host) == 0:
        return []
    ints = np.column_stack([run.host_col(c) for c in ("state_tick", "seq", "zone", "rearm")]).astype(np.int64).tolist()
    floats = _rows(np.column_stack([run.host_col(c) for c in ("state_time_s", "compute_s", "distance_m")]))
    dumps = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode
    return [dumps({"state_tick": i[0], "state_time_s": f[0], "seq": i[1], "compute_s": f[1], "zone": i[2], "distance_m": f[2], "rearm": i[3] != 0}).encode() for i, f in zip(ints, floats, strict=True)]


def _finite(value: Any) -> Any:
    """`value` with every non-finite float replaced by None (summary.json may hold NaN)."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


def _times_ns(ticks: np.ndarray, ts2_s: float) -> list[int]:
    return np.rint(ticks * (ts2_s * 1e9)).astype(np.int64).tolist()


def write_mcap(run_dir: str | Path, out: str | Path | None = None) -> Path:
    """Writes the run folder's telemetry, host cycles and summary to ``run_dir/export.mcap``
    (or `out`); returns the path. The file appears only once it is complete."""
    from knee_ctl.recording.channels import state_messages  # the recorder's; it reads this module's schema

    run = RunFolder.load(run_dir)
    path = Path(out) if out is not None else run.path / FILE_NAME
    ts2_s = run.ts2_s
    ticks = run.col("tick")
    state_times = _times_ns(ticks, ts2_s)
    host_times = _times_ns(run.host_col("state_tick"), ts2_s) if len(run.host) else []
    host_seqs = run.host_col("seq").astype(np.int64).tolist() if len(run.host) else []
    state_msgs = state_messages(run.cols(*STATE_COLUMNS), run.arm(), nulls=True)
    host_msgs = _host_messages(run)
    summary_msg = json.dumps(_finite(run.summary), allow_nan=False, separators=(",", ":")).encode()
    end_ns = state_times[-1] if state_times else 0

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="", library=f"knee-ctl {knee_ctl.__version__}")
            ids = {}
            for topic, schema in SCHEMAS.items():
                sid = w.register_schema(name=schema["title"], encoding="jsonschema", data=json.dumps(schema, ensure_ascii=False).encode())
                ids[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            # In time order across channels, so that each chunk covers one stretch of the run
            # and a viewer seeking to a time reads only the chunks it needs.
            state_ch, host_ch, add = ids[STATE_TOPIC], ids[HOST_TOPIC], w.add_message
            j, n_host = 0, len(host_msgs)
            for t, tick, data in zip(state_times, ticks.astype(np.int64).tolist(), state_msgs, strict=True):
                while j < n_host and host_times[j] < t:
                    add(host_ch, log_time=host_times[j], data=host_msgs[j], publish_time=host_times[j], sequence=host_seqs[j] & 0xFFFFFFFF)
                    j += 1
                add(state_ch, log_time=t, data=data, publish_time=t, sequence=tick & 0xFFFFFFFF)
            for k in range(j, n_host):
                add(host_ch, log_time=host_times[k], data=host_msgs[k], publish_time=host_times[k], sequence=host_seqs[k] & 0xFFFFFFFF)
            w.add_message(ids[SUMMARY_TOPIC], log_time=end_ns, data=summary_msg, publish_time=end_ns)
            if run.scenario is not None:
                w.add_attachment(create_time=0, log_time=0, name="scenario.json", media_type="application/json", data=(run.path / "scenario.json").read_bytes())
            s = run.summary
            w.add_metadata("knee_ctl", {k: str(s[k]) for k in ("mode", "strategy", "seed", "ts1_s", "ts2_s", "layout_version") if k in s})
            w.finish()

    return write_atomically(path, write)


@dataclass
class McapLog:
    """What ``read_mcap`` found: per topic, the parsed schema, messages and log times (ns)."""

    schemas: dict[str, dict[str, Any]] = field(default_factory=dict)
    messages: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    log_times: dict[str, list[int]] = field(default_factory=dict)
    encodings: dict[str, tuple[str, str]] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)


def read_mcap(path: str | Path) -> McapLog:
    """Reads a run.mcap back (with ``mcap.reader.make_reader``), decoding the JSON."""
    log = McapLog()
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        for schema, channel, message in reader.iter_messages():
            topic = channel.topic
            if topic not in log.messages:
                log.messages[topic], log.log_times[topic] = [], []
                log.schemas[topic] = json.loads(schema.data) if schema is not None else {}
                log.encodings[topic] = (schema.encoding if schema is not None else "", channel.message_encoding)
            log.messages[topic].append(json.loads(message.data))
            log.log_times[topic].append(message.log_time)
        for m in reader.iter_metadata():
            log.metadata[m.name] = dict(m.metadata)
        for a in reader.iter_attachments():
            log.attachments[a.name] = bytes(a.data)
    return log
