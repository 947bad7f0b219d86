"""The host's view of the DPM: the command it writes and the state it reads.

Both travel as flat float64 vectors whose order is fixed by the Rust layout
(``_native.COMMAND_FIELDS``, ``_native.STATE_COLUMNS``); these classes name their parts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from knee_ctl import _native

if TYPE_CHECKING:
    import can

LAYOUT_VERSION: int = _native.LAYOUT_VERSION
COMMAND_FIELDS: list[str] = list(_native.COMMAND_FIELDS)
STATE_COLUMNS: list[str] = list(_native.STATE_COLUMNS)
CMD = _native.COMMAND_FLAGS
STATE = _native.STATE_FLAGS
SAFE_CAUSES: list[str] = list(_native.SAFE_CAUSES)
REJECTIONS: list[str] = list(_native.REJECTIONS)

#: Column index of each state field.
COL = {name: i for i, name in enumerate(STATE_COLUMNS)}


def _slice3(name: str) -> slice:
    i = COL[f"{name}0"]
    return slice(i, i + 3)


_Q, _DQ, _FORCE = (_slice3(n) for n in ("q", "dq", "force_n"))

#: Where each Command field goes in the vector, from the compiled layout's field names.
_CMD_INDEX = {name: i for i, name in enumerate(COMMAND_FIELDS)}
_CMD_SCALARS = tuple(
    (n, _CMD_INDEX[n]) for n in ("layout_version", "flags", "fault_code", "seq", "state_tick", "host_time_s", "watchdog_s", "wall_stiffness_n_per_m", "wall_damping_n_s_per_m", "wall_curvature_per_m")
)
_CMD_ARRAYS = tuple(
    (n, slice(_CMD_INDEX[first], _CMD_INDEX[first] + size))
    for n, first, size in (
        ("q_d", "q_d0", 3),
        ("dq_d", "dq_d0", 3),
        ("kp", "kp00", 9),
        ("kd", "kd00", 9),
        ("ki", "ki00", 9),
        ("integral_limit", "integral_limit0", 3),
        ("wall_point_m", "wall_point_m0", 3),
        ("wall_normal", "wall_normal0", 3),
        ("wall_tangent", "wall_tangent0", 3),
        ("tau_ff", "tau_ff0", 3),
        ("effort_limit", "effort_limit0", 3),
    )
)
assert sum(sl.stop - sl.start for _, sl in _CMD_ARRAYS) + len(_CMD_SCALARS) == len(COMMAND_FIELDS), "a Command field is not mapped"
#: The Command's fields in the vector's order, each with whether it is an array: the vector is
#: then one list of floats made into an array at once (a slice assignment per field cost more).
_CMD_ORDER = tuple(sorted([(i, n, False) for n, i in _CMD_SCALARS] + [(sl.start, n, True) for n, sl in _CMD_ARRAYS]))


class StateView:
    """Named access to one state row (units: rad, m, N·m, N, s)."""

    __slots__ = ("row",)

    def __init__(self, row: np.ndarray):
        self.row = row

    @property
    def tick(self) -> int:
        return int(self.row[COL["tick"]])

    @property
    def time_s(self) -> float:
        return float(self.row[COL["time_s"]])

    @property
    def flags(self) -> int:
        return int(self.row[COL["flags"]])

    @property
    def safe(self) -> bool:
        return bool(self.flags & STATE["SAFE"])

    @property
    def final(self) -> bool:
        return bool(self.flags & STATE["FINAL"])

    @property
    def safe_cause(self) -> str:
        return SAFE_CAUSES[int(self.row[COL["safe_cause"]])]

    @property
    def q(self) -> np.ndarray:
        return self.row[_Q]

    @property
    def dq(self) -> np.ndarray:
        return self.row[_DQ]

    @property
    def force_n(self) -> np.ndarray:
        return self.row[_FORCE]

    @property
    def wall_force_n(self) -> float:
        """The wall's force along its normal this tick, N (< 0 while it pushes, 0 off it)."""
        return float(self.row[COL["wall_force_n"]])

    @property
    def layout_version(self) -> int:
        return int(self.row[COL["layout_version"]])


@dataclass
class Command:
    """One host → target command (see the Rust ``Command`` for every field's meaning)."""

    seq: int
    state_tick: int
    host_time_s: float
    q_d: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    flags: int = 0
    dq_d: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ki: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    integral_limit: np.ndarray = field(default_factory=lambda: np.zeros(3))
    tau_ff: np.ndarray = field(default_factory=lambda: np.zeros(3))
    effort_limit: np.ndarray = field(default_factory=lambda: np.zeros(3))
    watchdog_s: float = 0.03
    #: With CMD["FAULT"]: the safe-state cause asked for (an index of SAFE_CAUSES).
    fault_code: int = 0
    #: With CMD["WALL"]: the local boundary model (the boundary through the point, m, with its
    #: unit outward normal there, bending along the unit tangent with the curvature, 1/m: > 0
    #: toward the cutter's side, 0 a plane) and the wall's stiffness (N/m) and damping (N·s/m)
    #: along the normal.
    wall_point_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    wall_normal: np.ndarray = field(default_factory=lambda: np.zeros(3))
    wall_stiffness_n_per_m: float = 0.0
    wall_damping_n_s_per_m: float = 0.0
    wall_tangent: np.ndarray = field(default_factory=lambda: np.zeros(3))
    wall_curvature_per_m: float = 0.0
    layout_version: int = LAYOUT_VERSION

    def to_vector(self) -> np.ndarray:
        fields = self.__dict__
        out: list[float] = []
        for _, name, is_array in _CMD_ORDER:
            x = fields[name]
            if is_array:
                out.extend(x.ravel().tolist() if isinstance(x, np.ndarray) else np.ravel(x).tolist())
            else:
                out.append(x)
        v = np.array(out, dtype=float)
        if len(v) != len(COMMAND_FIELDS):
            raise ValueError(f"command: {len(v)} values for the layout's {len(COMMAND_FIELDS)}; give q_d, dq_d, tau_ff, … 3 values and kp, kd, ki 3×3")
        return v


#: Bits of a handpiece sample's flags (the Rust layout's).
HANDPIECE = _native.HANDPIECE_FLAGS


@dataclass(frozen=True, slots=True)
class HandpieceView:
    """One sample of the ``handpiece`` service: what the CAN devices said at the handpiece
    process's poll (its time ``time_s``, s). The host's logic and display read this, not the
    bus; the target reads the same sample and acts on it itself."""

    seq: int
    time_s: float
    flags: int
    spindle_speed_rpm: float
    spindle_current_a: float
    frames_received: int

    @classmethod
    def from_tuple(cls, t: tuple[int, float, int, float, float, int]) -> HandpieceView:
        return cls(int(t[0]), float(t[1]), int(t[2]), float(t[3]), float(t[4]), int(t[5]))

    def _bit(self, name: str) -> bool:
        return bool(self.flags & HANDPIECE[name])

    @property
    def deadman_pressed(self) -> bool:
        return self._bit("DEADMAN_HELD")

    @property
    def estop_pressed(self) -> bool:
        return self._bit("ESTOP_PRESSED")

    @property
    def handle_alive(self) -> bool:
        return self._bit("HANDLE_ALIVE")

    @property
    def estop_alive(self) -> bool:
        return self._bit("ESTOP_ALIVE")

    @property
    def spindle_alive(self) -> bool:
        return self._bit("SPINDLE_ALIVE")

    @property
    def spindle_running(self) -> bool:
        return self._bit("SPINDLE_RUNNING")

    @property
    def spindle_fault(self) -> bool:
        return self._bit("SPINDLE_FAULT")

    @property
    def safe_to_move(self) -> bool:
        """Dead-man held, e-stop released, handle and e-stop alive (the target's own rule)."""
        return self.deadman_pressed and not self.estop_pressed and self.handle_alive and self.estop_alive

    @property
    def safe_to_cut(self) -> bool:
        return self.safe_to_move and self.spindle_alive and not self.spindle_fault


#: Bits of a frame's flags on the ``can`` service (the Rust layout's).
CAN_FRAME = _native.CAN_FRAME_FLAGS


def frame_flags(msg: can.Message) -> int:
    """A python-can frame's ``CAN_FRAME_FLAGS`` bits (the CAN log has set ``is_rx``)."""
    return (CAN_FRAME["EXTENDED"] if msg.is_extended_id else 0) | (CAN_FRAME["RX"] if msg.is_rx else 0)
