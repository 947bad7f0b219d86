"""The recording's channels: topics, schemas and messages.

Every channel's log time is the epoch time of the target's tick the sample belongs to
(``Recording.log_time_ns``): one clock for the state, the host's cycles, the handpiece's
samples and the CAN frames. The knee_ctl channels are JSON with a JSON Schema; the scene,
the joints' frames and the log use Foxglove's well-known protobuf schemas.
"""

from __future__ import annotations

from typing import Any

import msgspec
import numpy as np

from knee_ctl import _native
from knee_ctl.arm.kinematics import Arm
from knee_ctl.peripherals import frames
from knee_ctl.recording.json_schemas import FLAG_FIELDS, STATE_SCHEMA, boolean, integer, json_rows, num, obj, vec3
from knee_ctl.wire.messages import COL, COMMAND_FIELDS, HANDPIECE, REJECTIONS, SAFE_CAUSES, STATE

_CMD = {name: i for i, name in enumerate(COMMAND_FIELDS)}

STATE_TOPIC = "/knee/state"  # every tick
CYCLE_TOPIC = "/knee/host_cycle"  # every host cycle
COMMAND_TOPIC = "/knee/command"  # every command the host sent
HANDPIECE_TOPIC = "/knee/handpiece"  # every handpiece sample the recorder saw
CAN_TOPIC = "/can/frames"  # every frame on the handpiece's bus, raw and named
CAN_SIGNALS_PREFIX = "/can/"  # /can/<DBC message name>: its decoded signals
SCENE_TOPIC = "/scene"  # foxglove.SceneUpdate
BONE_TOPIC = "/scene/bone"  # foxglove.SceneUpdate: the workpiece's mesh (lockstep, material model)
CUTTING_TOPIC = "/knee/cutting"  # every host period, a lockstep run with the material model
TF_TOPIC = "/tf"  # foxglove.FrameTransforms
LOG_TOPIC = "/log"  # foxglove.Log
ROBOT_DESCRIPTION_TOPIC = "/robot_description"  # the arm's URDF (knee_ctl.recording.urdf), with the static scene
#: The URDF's message, as ROS's std_msgs/String: the name a viewer's URDF layer looks for.
ROBOT_DESCRIPTION_SCHEMA = {
    "title": "std_msgs/String",
    "description": "the arm's URDF (knee_ctl/data/foxglove/thesis_arm.urdf for the built-in rig)",
    "type": "object",
    "properties": {"data": {"type": "string", "description": "URDF XML"}},
    "required": ["data"],
}
BASE_FRAME = "base"

__all__ = ["STATE_SCHEMA"]  # the per-tick schema is the export's own, shared

# Kept apart from the after-the-fact export's schema names, which describe a different message.
CYCLE_SCHEMA = obj(
    "knee_ctl.HostCycleRecord",
    "One host cycle as the host published it on the DPM's cycle service: what it decided.",
    {
        "state_tick": integer("tick of the state the cycle read"),
        "time_s": num("target time of that state, s"),
        "cmd_seq": integer("sequence number of the command written"),
        "zone": {"type": "integer", "enum": [0, 1, 2, 3], "description": "zone of the cutter: 1 free, 2 resistive, 3 forbidden (0 before the first cycle)"},
        "distance_m": num("signed distance to the zone II/III boundary, m (as the host's look-up returned it)"),
        "distance_mm": num("the same in mm, for plots"),
        "compute_s": num("the host's compute time for the cycle, s (0 on simulated time)"),
        "compute_us": num("the same in µs, for plots"),
        "constraint_swaps": integer("constraints drawn in the live view and swapped in so far"),
        "rearm": boolean("the cycle asked the target to re-arm"),
    },
)


def _mat(desc: str) -> dict[str, Any]:
    return {"type": "array", "items": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}, "minItems": 3, "maxItems": 3, "description": desc}


COMMAND_SCHEMA = obj(
    "knee_ctl.Command",
    "One host → target command as sent on the DPM (the target validates it before it applies it): the set-point and the strategy's gains. Joints [θ1, θ2, z].",
    {
        "seq": integer("sequence number"),
        "state_tick": integer("tick of the state it was computed from"),
        "host_time_s": num("host time when written, s (host clock; simulated time in lockstep)"),
        "flags": integer("command bits"),
        "fault_code": integer("with the FAULT bit: the safe-state cause asked for"),
        "q_d": vec3("desired position: rad, rad, m"),
        "dq_d": vec3("desired velocity: rad/s, rad/s, m/s"),
        "kp": _mat("K_p, row-major: N·m/rad (N/m for z)"),
        "kd": _mat("K_d, row-major: N·m·s/rad (N·s/m for z)"),
        "ki": _mat("K_i, row-major: N·m/(rad·s) (N/(m·s) for z)"),
        "kp_diag": vec3("K_p's diagonal, for plots: N·m/rad, N·m/rad, N/m"),
        "kd_diag": vec3("K_d's diagonal, for plots: N·m·s/rad, N·m·s/rad, N·s/m"),
        "integral_limit": vec3("clamp of the integral term: N·m, N·m, N"),
        "tau_ff": vec3("feed-forward effort: N·m, N·m, N"),
        "effort_limit": vec3("saturation of the total effort: N·m, N·m, N"),
        "watchdog_s": num("safe state if no fresh command within this time, s"),
    },
)

CUTTING_SCHEMA = obj(
    "knee_ctl.Cutting",
    "The material's force on the cutter and the removal rate, the simulation's truth at a host period's state (the lockstep's; the real-time run's stays in the target process).",
    {
        "time_s": num("target time, s"),
        "cutting_force_n": vec3("the material's force on the cutter, base frame, N (its tooth-passing ripple sampled at this instant)"),
        "cutting_force_magnitude_n": num("its magnitude, N"),
        "removal_rate_m3_per_s": num("the volume removed per second, m³/s"),
        "removal_rate_mm3_per_s": num("the same in mm³/s, for plots"),
        "removed_m3": num("the volume removed so far, m³"),
        "removed_mm3": num("the same in mm³, for plots"),
    },
)


def cutting_message(row: tuple[float, ...]) -> bytes:
    """A ``knee_ctl.Cutting`` from one row of the cutting table (run_folder.workpiece.CUTTING_COLUMNS)."""
    t, f0, f1, f2, f, rate, removed = (float(x) for x in row)
    return _DUMPS(
        {
            "time_s": t,
            "cutting_force_n": [f0, f1, f2],
            "cutting_force_magnitude_n": f,
            "removal_rate_m3_per_s": rate,
            "removal_rate_mm3_per_s": rate * 1e9,
            "removed_m3": removed,
            "removed_mm3": removed * 1e9,
        }
    )


_HP_BITS = {name.lower(): bit for name, bit in sorted(HANDPIECE.items(), key=lambda kv: kv[1])}
HANDPIECE_SCHEMA = obj(
    "knee_ctl.Handpiece",
    "One sample of the handpiece service: what the CAN devices said (thesis 2.4).",
    {
        "seq": integer("sample number"),
        "time_s": num("the handpiece's clock (the target's time), s"),
        "flags": integer("bits: " + ", ".join(f"{k.upper()} {b}" for k, b in _HP_BITS.items())),
        **{k: boolean(f"{k.upper()} bit of flags") for k in _HP_BITS},
        "spindle_speed_rpm": num("spindle speed, rpm"),
        "spindle_current_a": num("spindle current, A"),
        "frames_received": integer("frames the handpiece process has taken in"),
    },
)

CAN_SCHEMA = obj(
    "knee_ctl.CanFrame",
    "One frame on the handpiece's CAN bus (either direction), named by the shipped DBC.",
    {
        "seq": integer("frame number as published by the handpiece process (a gap: a frame lost)"),
        "time_s": num("time of the handpiece step that took the frame in, target time, s"),
        "arbitration_id": integer("CAN identifier"),
        "extended": boolean("29-bit identifier"),
        "direction": {"type": "string", "enum": ["rx", "tx"], "description": "rx: from a device; tx: sent by the host's node"},
        "name": {"type": "string", "description": "the DBC's message name ('' when the DBC does not know the identifier)"},
        "data_hex": {"type": "string", "description": "the data bytes, hex"},
        "dlc": integer("data length, bytes"),
    },
)


def signal_schema(message_name: str) -> dict[str, Any]:
    """The JSON Schema of one DBC message's decoded signals, units from the DBC."""
    m = frames.database().get_message_by_name(message_name)
    props: dict[str, Any] = {"time_s": num("target time of the frame, s")}
    for s in m.signals:
        unit = f", {s.unit}" if s.unit else ""
        props[s.name] = {"type": "number", "description": f"{s.comment or s.name}{unit} (DBC {message_name})"}
    return obj(f"knee_ctl.can.{message_name}", f"Signals of the DBC message {message_name} (0x{m.frame_id:X}), decoded by cantools.", props)


#: msgspec's encoder: compact, floats in their shortest form that reads back exactly, ~10× the
#: standard library's speed (the recorder encodes every tick). Non-finite values are refused
#: before, or made null (``state_messages``), as JSON has none.
_DUMPS = msgspec.json.Encoder().encode
_BITS = [(k, STATE[b]) for k, b in FLAG_FIELDS.items()]


def _name(names: list[str], i: int) -> str:
    return names[i] if 0 <= i < len(names) else f"unknown({i})"


#: The ``knee_ctl.State`` message's fields in the schema's order (flags by name, then the rest);
#: without an arm (a run folder with no scenario.json), no cutter position.
_StateMsg = msgspec.defstruct("StateMsg", [(k, Any) for k in STATE_SCHEMA["properties"]], array_like=False)
_StateMsgNoArm = msgspec.defstruct("StateMsgNoArm", [(k, Any) for k in STATE_SCHEMA["properties"] if k != "cutter_xyz_m"], array_like=False)
assert list(STATE_SCHEMA["properties"])[3 : 3 + len(_BITS)] == [k for k, _ in _BITS], "the flag fields follow flags"


#: A field of a message encoded in bulk (``_native.json_rows``): key, kind, the table's
#: columns, bit mask, scale, names.
FieldSpec = tuple[str, str, list[int], int, float, list[str]]


def field(key: str, kind: str, cols: list[int], mask: int = 0, scale: float = 1.0, names: list[str] | None = None) -> FieldSpec:
    return (key, kind, cols, mask, scale, names or [])


def _state_fields(cutter: int | None) -> list[FieldSpec]:
    """The ``knee_ctl.State`` message's fields in the schema's order, as columns of a telemetry
    block (STATE_COLUMNS, then with an arm the cutter's x, y, z from column `cutter` on)."""

    def three(stem: str) -> list[int]:
        return [COL[f"{stem}0"] + i for i in range(3)]

    f = [
        field("tick", "int", [COL["tick"]]),
        field("time_s", "float", [COL["time_s"]]),
        field("flags", "int", [COL["flags"]]),
        *[field(k, "bit", [COL["flags"]], mask=b) for k, b in _BITS],
        field("safe_cause", "name", [COL["safe_cause"]], names=SAFE_CAUSES),
        field("last_rejection", "name", [COL["last_rejection"]], names=REJECTIONS),
        field("q", "floats", three("q")),
        field("dq", "floats", three("dq")),
        field("q_d", "floats", three("q_d")),
        field("effort", "floats", three("effort")),
        field("force_n", "floats", three("force_n")),
        *([field("cutter_xyz_m", "floats", [cutter, cutter + 1, cutter + 2])] if cutter is not None else []),
        field("encoder_counts", "ints", three("counts")),
        field("adc_codes", "ints", three("adc")),
        field("dac_codes", "ints", three("dac")),
        *[field(c, "int", [COL[c]]) for c in ("cmd_seq", "cmd_state_tick", "cmd_accepted_tick", "commands_accepted", "commands_rejected", "safe_entries", "overruns")],
        *[field(c, "float", [COL[c]]) for c in ("period_s", "lateness_s", "compute_s", "wall_force_n", "wall_energy_j")],
        field("layout_version", "int", [COL["layout_version"]]),
    ]
    keys = [k for k in STATE_SCHEMA["properties"] if cutter is not None or k != "cutter_xyz_m"]
    assert [x[0] for x in f] == keys, "the bulk fields follow the schema's"
    return f


_STATE_FIELDS = {True: _state_fields(len(COL)), False: _state_fields(None)}


def state_messages(rows: np.ndarray, arm: Arm | None, nulls: bool = False, cutter_xyz: np.ndarray | None = None) -> list[bytes]:
    """One ``knee_ctl.State`` message (JSON bytes) per telemetry row (STATE_COLUMNS), with the
    cutter's position when there is an `arm`. A non-finite value is refused (the DPM sample is
    damaged), or with `nulls` (the export of a run folder, which writes what the folder holds)
    written as null, which the schema then refuses. Finite rows are encoded in bulk in Rust
    (the recorder's every tick: a fraction of a µs a row); the export's nulls field by field.
    `cutter_xyz`: the arm's forward kinematics of the rows, when the caller has it already."""
    if len(rows) == 0:
        return []
    finite = bool(np.all(np.isfinite(rows)))
    if not finite and not nulls:
        raise ValueError("a telemetry row holds a non-finite value: the DPM sample is damaged")
    if finite:
        if arm is not None:
            xyz = arm.forward_many(rows[:, COL["q0"] : COL["q0"] + 3]) if cutter_xyz is None else cutter_xyz
        table = rows if arm is None else np.hstack([rows, xyz])
        return _native.json_rows(np.ascontiguousarray(table, dtype=np.float64), _STATE_FIELDS[arm is not None])
    return _state_messages_python(rows, arm)


def _state_messages_python(rows: np.ndarray, arm: Arm | None) -> list[bytes]:
    """``state_messages`` field by field (msgspec): non-finite values written as null."""
    finite = bool(np.all(np.isfinite(rows)))
    q = rows[:, COL["q0"] : COL["q0"] + 3]
    flags = rows[:, COL["flags"]].astype(np.int64)

    def floats(v: np.ndarray) -> list[Any]:
        return v.tolist() if finite else json_rows(v)

    def col(name: str) -> list[Any]:
        return floats(rows[:, COL[name]])

    def ints(name: str) -> list[int]:
        out: list[int] = rows[:, COL[name]].astype(np.int64).tolist()
        return out

    def vec(stem: str, kind: type = float) -> list[list[Any]]:
        v = rows[:, COL[f"{stem}0"] : COL[f"{stem}0"] + 3]
        return v.astype(np.int64).tolist() if kind is int else floats(v)

    # Field by field over the block (numpy), then one struct a tick: the recorder does this
    # every tick, so no per-tick dict.
    columns = [
        ints("tick"),
        col("time_s"),
        flags.tolist(),
        *[((flags & b) != 0).tolist() for _, b in _BITS],
        [_name(SAFE_CAUSES, i) for i in ints("safe_cause")],
        [_name(REJECTIONS, i) for i in ints("last_rejection")],
        floats(q),
        vec("dq"),
        vec("q_d"),
        vec("effort"),
        vec("force_n"),
        *([floats(arm.forward_many(q))] if arm is not None else []),
        vec("counts", int),
        vec("adc", int),
        vec("dac", int),
        *[ints(c) for c in ("cmd_seq", "cmd_state_tick", "cmd_accepted_tick", "commands_accepted", "commands_rejected", "safe_entries", "overruns")],
        col("period_s"),
        col("lateness_s"),
        col("compute_s"),
        col("wall_force_n"),
        col("wall_energy_j"),
        ints("layout_version"),
    ]
    msg = _StateMsg if arm is not None else _StateMsgNoArm
    return [_DUMPS(msg(*t)) for t in zip(*columns, strict=True)]


def cycle_message(zone: int, cmd_seq: int, state_tick: int, time_s: float, distance_m: float, compute_s: float, constraint_swaps: int, rearm: bool) -> bytes:
    return _DUMPS(
        {
            "state_tick": int(state_tick),
            "time_s": float(time_s),
            "cmd_seq": int(cmd_seq),
            "zone": int(zone),
            "distance_m": float(distance_m),
            "distance_mm": float(distance_m) * 1e3,
            "compute_s": float(compute_s),
            "compute_us": float(compute_s) * 1e6,
            "constraint_swaps": int(constraint_swaps),
            "rearm": bool(rearm),
        }
    )


def _command_fields() -> list[FieldSpec]:
    """The ``knee_ctl.Command`` message's fields (``command_message``'s) as COMMAND_FIELDS columns."""

    def three(stem: str, step: int = 1) -> list[int]:
        return [_CMD[f"{stem}0"] + i * step for i in range(3)]

    def mat(stem: str) -> list[int]:
        return [_CMD[f"{stem}00"] + i for i in range(9)]

    return [
        *[field(k, "int", [_CMD[k]]) for k in ("seq", "state_tick")],
        field("host_time_s", "float", [_CMD["host_time_s"]]),
        *[field(k, "int", [_CMD[k]]) for k in ("flags", "fault_code")],
        field("q_d", "floats", three("q_d")),
        field("dq_d", "floats", three("dq_d")),
        field("kp", "mat3", mat("kp")),
        field("kd", "mat3", mat("kd")),
        field("ki", "mat3", mat("ki")),
        field("kp_diag", "floats", [_CMD["kp00"] + 4 * i for i in range(3)]),
        field("kd_diag", "floats", [_CMD["kd00"] + 4 * i for i in range(3)]),
        field("integral_limit", "floats", three("integral_limit")),
        field("tau_ff", "floats", three("tau_ff")),
        field("effort_limit", "floats", three("effort_limit")),
        field("watchdog_s", "float", [_CMD["watchdog_s"]]),
    ]


_COMMAND_FIELDS = _command_fields()


def command_messages(vectors: np.ndarray) -> list[bytes]:
    """``command_message`` of every COMMAND_FIELDS row of `vectors`, encoded in bulk in Rust."""
    return _bulk(vectors, _COMMAND_FIELDS, "a command vector")


#: A host cycle as a row of a block (``cycle_messages``): ``Recording.cycle``'s arguments in order.
CYCLE_COLUMNS = ("zone", "cmd_seq", "state_tick", "time_s", "distance_m", "compute_s", "constraint_swaps", "rearm")
_CY = {name: i for i, name in enumerate(CYCLE_COLUMNS)}
_CYCLE_FIELDS = [
    field("state_tick", "int", [_CY["state_tick"]]),
    field("time_s", "float", [_CY["time_s"]]),
    field("cmd_seq", "int", [_CY["cmd_seq"]]),
    field("zone", "int", [_CY["zone"]]),
    field("distance_m", "float", [_CY["distance_m"]]),
    field("distance_mm", "float", [_CY["distance_m"]], scale=1e3),
    field("compute_s", "float", [_CY["compute_s"]]),
    field("compute_us", "float", [_CY["compute_s"]], scale=1e6),
    field("constraint_swaps", "int", [_CY["constraint_swaps"]]),
    field("rearm", "bit", [_CY["rearm"]], mask=1),
]


def cycle_messages(rows: np.ndarray) -> list[bytes]:
    """``cycle_message`` of every CYCLE_COLUMNS row, encoded in bulk in Rust."""
    return _bulk(rows, _CYCLE_FIELDS, "a host cycle")


def _bulk(rows: np.ndarray, fields: list[FieldSpec], what: str) -> list[bytes]:
    if len(rows) == 0:
        return []
    if not np.all(np.isfinite(rows)):
        raise ValueError(f"{what} holds a non-finite value: the DPM sample is damaged")
    return _native.json_rows(np.ascontiguousarray(rows, dtype=np.float64), fields)


#: ``cutting_message``'s fields as columns of the cutting table, for the bulk encoding.
_CUTTING_FIELDS = [
    field("time_s", "float", [0]),
    field("cutting_force_n", "floats", [1, 2, 3]),
    field("cutting_force_magnitude_n", "float", [4]),
    field("removal_rate_m3_per_s", "float", [5]),
    field("removal_rate_mm3_per_s", "float", [5], scale=1e9),
    field("removed_m3", "float", [6]),
    field("removed_mm3", "float", [6], scale=1e9),
]


def cutting_messages(rows: np.ndarray) -> list[bytes]:
    """``cutting_message`` of every row of the cutting table, encoded in bulk in Rust."""
    return _bulk(rows, _CUTTING_FIELDS, "a cutting row")


def command_message(v: np.ndarray) -> bytes:
    """A ``knee_ctl.Command`` from one COMMAND_FIELDS vector."""
    f = v.tolist()

    def m(i: int) -> list[list[float]]:
        return [f[i : i + 3], f[i + 3 : i + 6], f[i + 6 : i + 9]]

    kp, kd = m(_CMD["kp00"]), m(_CMD["kd00"])
    msg = {
        "seq": int(f[_CMD["seq"]]),
        "state_tick": int(f[_CMD["state_tick"]]),
        "host_time_s": f[_CMD["host_time_s"]],
        "flags": int(f[_CMD["flags"]]),
        "fault_code": int(f[_CMD["fault_code"]]),
        "q_d": f[_CMD["q_d0"] : _CMD["q_d0"] + 3],
        "dq_d": f[_CMD["dq_d0"] : _CMD["dq_d0"] + 3],
        "kp": kp,
        "kd": kd,
        "ki": m(_CMD["ki00"]),
        "kp_diag": [kp[i][i] for i in range(3)],
        "kd_diag": [kd[i][i] for i in range(3)],
        "integral_limit": f[_CMD["integral_limit0"] : _CMD["integral_limit0"] + 3],
        "tau_ff": f[_CMD["tau_ff0"] : _CMD["tau_ff0"] + 3],
        "effort_limit": f[_CMD["effort_limit0"] : _CMD["effort_limit0"] + 3],
        "watchdog_s": f[_CMD["watchdog_s"]],
    }
    return _DUMPS(msg)


def handpiece_message(seq: int, time_s: float, flags: int, spindle_speed_rpm: float, spindle_current_a: float, frames_received: int) -> bytes:
    msg: dict[str, Any] = {"seq": int(seq), "time_s": float(time_s), "flags": int(flags)}
    for k, b in _HP_BITS.items():
        msg[k] = (int(flags) & b) != 0
    msg.update(spindle_speed_rpm=float(spindle_speed_rpm), spindle_current_a=float(spindle_current_a), frames_received=int(frames_received))
    return _DUMPS(msg)


#: A handpiece sample as a row of a block (``handpiece_messages``): ``Recording.handpiece``'s arguments in order.
HANDPIECE_COLUMNS = ("seq", "time_s", "flags", "spindle_speed_rpm", "spindle_current_a", "frames_received")
_HPC = {name: i for i, name in enumerate(HANDPIECE_COLUMNS)}
_HANDPIECE_FIELDS = [
    field("seq", "int", [_HPC["seq"]]),
    field("time_s", "float", [_HPC["time_s"]]),
    field("flags", "int", [_HPC["flags"]]),
    *[field(k, "bit", [_HPC["flags"]], mask=b) for k, b in _HP_BITS.items()],
    field("spindle_speed_rpm", "float", [_HPC["spindle_speed_rpm"]]),
    field("spindle_current_a", "float", [_HPC["spindle_current_a"]]),
    field("frames_received", "int", [_HPC["frames_received"]]),
]


def handpiece_messages(rows: np.ndarray) -> list[bytes]:
    """``handpiece_message`` of every HANDPIECE_COLUMNS row, encoded in bulk in Rust."""
    return _bulk(rows, _HANDPIECE_FIELDS, "a handpiece sample")


def can_messages(seq: int, time_s: float, arbitration_id: int, extended: bool, rx: bool, data: bytes) -> tuple[bytes, str | None, bytes | None]:
    """The raw frame's message, and its DBC name with its signals decoded by cantools (None
    for an identifier the DBC does not define or a payload that does not fit: the raw frame
    still says what came)."""
    try:
        decoded = frames.decode_data(arbitration_id, extended, bytes(data))
    except frames.FrameError:
        decoded = None
    raw = {
        "seq": int(seq),
        "time_s": float(time_s),
        "arbitration_id": int(arbitration_id),
        "extended": bool(extended),
        "direction": "rx" if rx else "tx",
        "name": decoded.name if decoded is not None else "",
        "data_hex": bytes(data).hex(),
        "dlc": len(data),
    }
    if decoded is None:
        return _DUMPS(raw), None, None
    return _DUMPS(raw), decoded.name, _DUMPS({"time_s": float(time_s), **decoded.signals})
