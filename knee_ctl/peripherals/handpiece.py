"""The run's handpiece over CAN, as the handpiece process and the lockstep step it (thesis 2.4).

One object per run ties together the ``Peripherals`` monitor on the run's bus, the emulated
devices (on the same bus, when the scenario asks for them), and the CAN log in the run folder.
Each ``step`` is one turn on injected time: the emulated devices act, every frame received so
far is taken in, the host heartbeat and the spindle command follow the target's newest state,
and the log is written with the step's time on every frame. What the devices said comes out as
the flags of one ``handpiece`` sample, which the target acts on itself and the host reads.
The real-time handpiece process (``knee_ctl.processes.handpiece``) and the lockstep simulation
(``knee_ctl.processes.lockstep``) both run exactly this step.
"""

from __future__ import annotations

import math
import uuid
from collections.abc import Callable
from pathlib import Path

import can

from knee_ctl.config.resolved import PeripheralsConfig
from knee_ctl.peripherals import (
    CanLogWriter,
    DeviceGroup,
    EmulatedEStop,
    EmulatedHandle,
    EmulatedSpindle,
    Peripherals,
    PeripheralState,
    open_bus,
)
from knee_ctl.wire.messages import HANDPIECE, STATE, StateView

#: Re-send the spindle command this often while it should run but does not (it cancels its
#: enable whenever the host says "safe", so it never restarts by itself).
SPINDLE_RESEND_S = 0.1


def emulated_devices(bus: can.BusABC, cfg: PeripheralsConfig) -> tuple[DeviceGroup, EmulatedSpindle]:
    """The handle, e-stop and spindle of the scenario's [peripherals], on one bus object."""
    spindle = EmulatedSpindle(bus)
    handle = EmulatedHandle(bus, list(cfg.deadman))
    estop = EmulatedEStop(bus, list(cfg.estop))
    return DeviceGroup(bus, [handle, estop, spindle]), spindle


def run_devices(cfg: PeripheralsConfig, spec: str, duration_s: float, period_s: float = 0.005, should_stop: Callable[[], bool] = lambda: False) -> int:
    """``knee-ctl devices``: the emulated devices as their own process on bus `spec`, stepped
    every `period_s` on this process's monotonic clock (their scripts' times count from start).
    Returns the number of steps."""
    import time

    bus = open_bus(spec)
    try:
        group, _ = emulated_devices(bus, cfg)
        t0 = time.monotonic()
        steps = 0
        while not should_stop():
            now = time.monotonic() - t0
            if now >= duration_s:
                break
            group.step(now)
            steps += 1
            time.sleep(max(0.0, t0 + steps * period_s - time.monotonic()))
        return steps
    finally:
        bus.shutdown()


def sample_flags(ps: PeripheralState) -> int:
    """The ``handpiece`` sample's flags for one poll of the devices."""
    bits = (
        ("DEADMAN_HELD", ps.deadman_pressed),
        ("ESTOP_PRESSED", ps.estop_pressed),
        ("HANDLE_ALIVE", ps.handle_alive),
        ("ESTOP_ALIVE", ps.estop_alive),
        ("SPINDLE_ALIVE", ps.spindle_alive),
        ("SPINDLE_RUNNING", ps.spindle_running),
        ("SPINDLE_FAULT", ps.spindle_fault),
    )
    return sum(HANDPIECE[name] for name, on in bits if on)


class Handpiece:
    def __init__(self, cfg: PeripheralsConfig, run_dir: Path | None = None, on_frame: Callable[[can.Message], None] | None = None):
        spec = cfg.can
        if spec == "virtual":
            spec = f"virtual:knee-{uuid.uuid4().hex[:12]}"  # a private bus for this run
        self.spec = spec
        self.cfg = cfg
        self._buses: list[can.BusABC] = []
        self.bus = self._open(spec)
        self.monitor = Peripherals(self.bus, heartbeat_timeout_s=cfg.heartbeat_timeout_s)
        self.group: DeviceGroup | None = None
        self.spindle: EmulatedSpindle | None = None
        if cfg.devices == "emulated":
            self.group, self.spindle = emulated_devices(self._open(spec), cfg)
        # A listener of its own: the CAN log (with a folder) and the frames' tap (the recording).
        self.recorder = CanLogWriter(self._open(spec), run_dir, on_frame=on_frame) if run_dir is not None or on_frame is not None else None
        self._spindle_on: bool | None = None
        self._spindle_sent_s = float("-inf")

    def _open(self, spec: str) -> can.BusABC:
        bus = open_bus(spec)
        self._buses.append(bus)
        return bus

    def step(self, now_s: float, state: StateView | None) -> PeripheralState:
        """One turn at `now_s`: the emulated devices (part of the simulated world), the frames
        received so far, then the host's heartbeat and the spindle command from the target's
        newest `state` (None before the first), then the CAN log. Returns the devices' state."""
        if self.group is not None:
            self.group.step(now_s)
        ps = self.monitor.poll(now_s)
        if state is not None:
            self._follow(now_s, state, ps)
        if self.recorder is not None:
            self.recorder.poll(now_s)
        return ps

    def _follow(self, now_s: float, state: StateView, ps: PeripheralState) -> None:
        """The host's heartbeat (with the target's safe flag) and the spindle: on while the
        target drives the cutter, re-sent while it should turn but does not."""
        safe = state.safe
        self.monitor.send_heartbeat(now_s, safe)
        want = bool(state.flags & STATE["CUTTER_ON"]) and not safe
        resend = want and not ps.spindle_running and now_s - self._spindle_sent_s >= SPINDLE_RESEND_S
        if want != self._spindle_on or resend:
            self.monitor.command_spindle(want, self.cfg.spindle_rpm if want else 0.0)
            self._spindle_on, self._spindle_sent_s = want, now_s
        if self.spindle is not None:
            self.spindle.set_load_n(math.hypot(*state.force_n))  # the emulated spindle's current rises with the load

    def reading(self, ps: PeripheralState) -> tuple[int, float, float, int]:
        """What a ``handpiece`` sample carries of one step's poll `ps`: its flags, the
        spindle's speed (rpm) and current (A), and the frames taken in so far."""
        return sample_flags(ps), ps.spindle_speed_rpm, ps.spindle_current_a, self.monitor.frames_received

    def wait_frame(self, timeout_s: float) -> None:
        """Block until a frame reaches the monitor's bus or `timeout_s` passes (the next
        ``step`` takes it in): the real-time process answers a frame at once."""
        self.monitor.wait(timeout_s)

    def close(self, now_s: float | None = None) -> None:
        if self.recorder is not None:
            self.recorder.close(now_s)
        for bus in self._buses:
            bus.shutdown()
        self._buses.clear()


def open_handpiece(cfg: PeripheralsConfig, run_dir: Path | None, on_frame: Callable[[can.Message], None] | None = None) -> Handpiece | None:
    """The run's handpiece from the resolved scenario's [peripherals], or None without a CAN
    bus; `on_frame` gets every frame the CAN log writes, stamped with the step's time."""
    return None if cfg.can == "none" else Handpiece(cfg, run_dir, on_frame)
