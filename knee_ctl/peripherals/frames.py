"""The handpiece frames, defined once in ``knee_ctl/data/handpiece.dbc`` and coded by cantools.

Nothing here packs bytes by hand: ranges, scales and layout live in the DBC, so the host, the
emulated devices and a real device's firmware all read the same definition.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources

import can
import cantools
from cantools.database.can import Database

#: Frame names, as in the DBC.
ESTOP_STATUS = "EStopStatus"
HOST_HEARTBEAT = "HostHeartbeat"
HANDLE_STATUS = "HandleStatus"
SPINDLE_COMMAND = "SpindleCommand"
SPINDLE_STATUS = "SpindleStatus"

#: The DBC's node that is this host.
HOST_NODE = "HOST"

Value = int | float


class FrameError(ValueError):
    """A frame that carries one of our identifiers but cannot be decoded (e.g. wrong length)."""


@dataclass(frozen=True, slots=True)
class Frame:
    """One decoded frame: its DBC name and its signals in physical units."""

    name: str
    signals: dict[str, Value]


@functools.cache
def database() -> Database:
    """The handpiece DBC, read once from the package (works from a wheel too)."""
    text = resources.files("knee_ctl").joinpath("data/handpiece.dbc").read_text(encoding="utf-8")
    db = cantools.database.load_string(text, database_format="dbc", strict=True)
    assert isinstance(db, Database)
    return db


def encode(name: str, signals: Mapping[str, Value]) -> can.Message:
    """A classic 11-bit CAN frame for ``name``; cantools refuses values outside the DBC's ranges."""
    message = database().get_message_by_name(name)
    return can.Message(
        arbitration_id=message.frame_id,
        is_extended_id=message.is_extended_frame,
        is_fd=False,
        data=_encoded(name, tuple(signals.items())),
    )


# The codings are kept per payload: the handpiece's frames repeat (a heartbeat, a steady
# spindle, the handle's state), cantools takes tens of µs a frame, and a frame's bytes are a
# function of its signals alone (and the signals of its bytes). A refusal is never kept.
_CODED = 4096


@functools.lru_cache(maxsize=_CODED)
def _encoded(name: str, signals: tuple[tuple[str, Value], ...]) -> bytes:
    return bytes(database().get_message_by_name(name).encode(dict(signals), scaling=True, strict=True))


@functools.lru_cache(maxsize=_CODED)
def _decoded(arbitration_id: int, data: bytes) -> tuple[str, tuple[tuple[str, Value], ...]]:
    message = database().get_message_by_frame_id(arbitration_id)
    try:
        signals = message.decode(data, decode_choices=False, scaling=True)
    except cantools.database.DecodeError as e:
        raise FrameError(f"{message.name} (0x{arbitration_id:03X}): {e}") from e
    assert isinstance(signals, dict)  # one frame decoded: a dict of signals
    return message.name, tuple(signals.items())  # type: ignore[arg-type]  # decode_choices=False: numbers only


def decode(msg: can.Message) -> Frame | None:
    """The frame's name and signals, or None for a frame the DBC does not define.

    Raises FrameError for one of our identifiers with a payload that does not fit (a fault
    on the bus, not something to guess around).
    """
    if msg.is_error_frame or msg.is_remote_frame or msg.is_fd:
        return None
    return decode_data(msg.arbitration_id, msg.is_extended_id, bytes(msg.data))


def decode_data(arbitration_id: int, is_extended_id: bool, data: bytes) -> Frame | None:
    """``decode`` of a classic data frame given by its identifier and bytes."""
    try:
        message = database().get_message_by_frame_id(arbitration_id)
    except KeyError:
        return None
    if message.is_extended_frame != is_extended_id:
        return None
    name, signals = _decoded(arbitration_id, data)
    return Frame(name, dict(signals))


def period_s(name: str) -> float:
    """The frame's cycle time from the DBC (``GenMsgCycleTime``), s."""
    cycle_ms = database().get_message_by_name(name).cycle_time
    if not cycle_ms:
        raise ValueError(f"frame {name} is not periodic in the DBC (no GenMsgCycleTime)")
    return cycle_ms / 1000.0


def frame_id(name: str) -> int:
    """The frame's 11-bit identifier."""
    return database().get_message_by_name(name).frame_id


def sent_by(node: str) -> frozenset[int]:
    """Identifiers the DBC says ``node`` transmits (its own echoes are ignored on receive)."""
    return frozenset(m.frame_id for m in database().messages if node in m.senders)


def signal_range(name: str, signal: str) -> tuple[float, float]:
    """The signal's (minimum, maximum) in physical units, from the DBC."""
    s = database().get_message_by_name(name).get_signal_by_name(signal)
    assert s.minimum is not None and s.maximum is not None
    return float(s.minimum), float(s.maximum)
