"""The host's view of the handpiece: dead-man, e-stop and spindle, read from the CAN bus.

Thesis 2.4, "let go and the system goes safe": motion is allowed only while the dead-man
switch is held, the e-stop is released, and both devices are heard, with advancing alive
counters, within the heartbeat timeout. Until a device's first frame arrives it is not
alive, so a missing cable is safe. ``poll`` never blocks; time is the caller's.
"""

from __future__ import annotations

from dataclasses import dataclass

import can

from knee_ctl.peripherals import frames
from knee_ctl.peripherals.bus import drain
from knee_ctl.peripherals.heartbeat import Cycle, HeartbeatWatch, RollingCounter

#: Every value of ``PeripheralState.cause``, most serious first.
CAUSES = (
    "none",
    "estop",
    "estop_not_seen",
    "estop_heartbeat_lost",
    "handle_not_seen",
    "handle_heartbeat_lost",
    "deadman_released",
)


@dataclass(frozen=True, slots=True)
class PeripheralState:
    """The handpiece at one poll. Signal values are the last received; trust them with ``*_alive``."""

    time_s: float
    deadman_pressed: bool
    estop_pressed: bool
    spindle_running: bool
    spindle_speed_rpm: float
    spindle_current_a: float
    spindle_fault: bool
    handle_alive: bool
    spindle_alive: bool
    estop_alive: bool
    #: Dead-man held, e-stop released, handle and e-stop alive.
    safe_to_move: bool
    #: ``safe_to_move`` and the spindle alive without a fault.
    safe_to_cut: bool
    #: Why not ``safe_to_move`` (the most serious reason; one of CAUSES), "none" when it is.
    cause: str


class Peripherals:
    """Drains the bus each host cycle, supervises the devices' heartbeats, sends the host's frames."""

    def __init__(
        self,
        bus: can.BusABC,
        heartbeat_timeout_s: float = 0.1,
        *,
        max_frames_per_poll: int = 1000,
    ) -> None:
        self.bus = bus
        self.max_frames_per_poll = max_frames_per_poll
        self.handle = HeartbeatWatch(heartbeat_timeout_s)
        self.spindle = HeartbeatWatch(heartbeat_timeout_s)
        self.estop = HeartbeatWatch(heartbeat_timeout_s)
        self._own_ids = frames.sent_by(frames.HOST_NODE)
        self._heartbeat_counter = RollingCounter()
        self._heartbeat_cycle = Cycle(frames.period_s(frames.HOST_HEARTBEAT))
        self._last_safe_state: bool | None = None
        self._values = {"deadman_pressed": False, "estop_pressed": False, "running": False, "speed_rpm": 0.0, "current_a": 0.0, "fault": False}
        self.frames_received = 0
        self.frames_unknown = 0
        self.frames_bad = 0
        self._waited: can.Message | None = None
        self.state = self._derive(float("-inf"))

    def wait(self, timeout_s: float) -> bool:
        """Block until a frame arrives or `timeout_s` passes; True if one came (the next
        ``poll`` takes it in first)."""
        if self._waited is None:
            self._waited = self.bus.recv(timeout=max(0.0, timeout_s))
        return self._waited is not None

    def poll(self, now_s: float) -> PeripheralState:
        """Take in every frame received so far (stamped ``now_s``) and return the resulting state."""
        batch = drain(self.bus, self.max_frames_per_poll)
        if self._waited is not None:
            batch.insert(0, self._waited)
            self._waited = None
        for msg in batch:
            if msg.arbitration_id in self._own_ids and not msg.is_extended_id:
                continue  # our own frame echoed back (udp_multicast always echoes)
            self._take(msg, now_s)
        self.state = self._derive(now_s)
        return self.state

    def _take(self, msg: can.Message, now_s: float) -> None:
        try:
            frame = frames.decode(msg)
        except frames.FrameError:
            self.frames_bad += 1
            return
        if frame is None:
            self.frames_unknown += 1
            return
        self.frames_received += 1
        s = frame.signals
        if frame.name == frames.HANDLE_STATUS:
            self.handle.frame(int(s["counter"]), now_s)
            self._values["deadman_pressed"] = bool(s["deadman_pressed"])
        elif frame.name == frames.ESTOP_STATUS:
            self.estop.frame(int(s["counter"]), now_s)
            self._values["estop_pressed"] = bool(s["estop_pressed"])
        elif frame.name == frames.SPINDLE_STATUS:
            self.spindle.frame(int(s["counter"]), now_s)
            self._values.update(running=bool(s["running"]), fault=bool(s["fault"]), speed_rpm=float(s["speed_rpm"]), current_a=float(s["current_a"]))

    def _derive(self, now_s: float) -> PeripheralState:
        v = self._values
        handle_alive, estop_alive = self.handle.alive(now_s), self.estop.alive(now_s)
        spindle_alive = self.spindle.alive(now_s)
        if v["estop_pressed"]:
            cause = "estop"
        elif not estop_alive:
            cause = "estop_heartbeat_lost" if self.estop.seen else "estop_not_seen"
        elif not handle_alive:
            cause = "handle_heartbeat_lost" if self.handle.seen else "handle_not_seen"
        elif not v["deadman_pressed"]:
            cause = "deadman_released"
        else:
            cause = "none"
        safe_to_move = cause == "none"
        return PeripheralState(
            time_s=now_s,
            deadman_pressed=bool(v["deadman_pressed"]),
            estop_pressed=bool(v["estop_pressed"]),
            spindle_running=bool(v["running"]),
            spindle_speed_rpm=float(v["speed_rpm"]),
            spindle_current_a=float(v["current_a"]),
            spindle_fault=bool(v["fault"]),
            handle_alive=handle_alive,
            spindle_alive=spindle_alive,
            estop_alive=estop_alive,
            safe_to_move=safe_to_move,
            safe_to_cut=safe_to_move and spindle_alive and not v["fault"],
            cause=cause,
        )

    def command_spindle(self, on: bool, speed_rpm: float) -> None:
        """Send one SpindleCommand now. The host decides; it should command off unless ``safe_to_cut``."""
        lo, hi = frames.signal_range(frames.SPINDLE_COMMAND, "speed_rpm")
        if not lo <= speed_rpm <= hi:
            raise ValueError(f"spindle speed_rpm must be in [{lo:g}, {hi:g}] rpm, got {speed_rpm!r}")
        self._send(frames.encode(frames.SPINDLE_COMMAND, {"enable": int(bool(on)), "speed_rpm": round(speed_rpm)}))

    def send_heartbeat(self, now_s: float, safe_state: bool) -> bool:
        """Send HostHeartbeat if its DBC period has come or ``safe_state`` changed; True if sent.

        Call it every host cycle; the devices (the spindle) stop when it stops or says safe.
        """
        due = self._heartbeat_cycle.due(now_s)
        if not (due or safe_state != self._last_safe_state):
            return False
        counter = self._heartbeat_counter.take()
        self._send(frames.encode(frames.HOST_HEARTBEAT, {"safe_state": int(safe_state), "counter": counter}))
        self._last_safe_state = safe_state
        if due:
            self._heartbeat_cycle.sent(now_s)
        return True

    def _send(self, msg: can.Message) -> None:
        self.bus.send(msg)
