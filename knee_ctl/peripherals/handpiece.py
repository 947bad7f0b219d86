"""The run's handpiece peripherals over CAN, as the host cycle uses them (thesis 2.4).

One object per run ties together the host's ``Peripherals`` monitor on the run's bus, the
emulated devices (in this process, on the same bus, when the scenario asks for them), and the
CAN log in the run folder. Time is injected (the state's target time), so the real-time host
and the lockstep simulation step it the same way.
"""

from __future__ import annotations

import math
import uuid
from pathlib import Path

from knee_ctl.config.resolved import PeripheralsConfig
from knee_ctl.wire.messages import CMD, Command, StateView

from knee_ctl.peripherals import (
    CanRecorder,
    DeviceGroup,
    EmulatedEStop,
    EmulatedHandle,
    EmulatedSpindle,
    PeripheralState,
    Peripherals,
    open_bus,
)

#: Re-send the spindle command this often while it should run but does not (it cancels its
#: enable whenever the host says "safe", so it never restarts by itself).
SPINDLE_RESEND_S = 0.1


def emulated_devices(bus, cfg: PeripheralsConfig) -> tuple[DeviceGroup, EmulatedSpindle]:
    """The handle, e-stop and spindle of the scenario's [peripherals], on one bus object."""
    spindle = EmulatedSpindle(bus)
    handle = EmulatedHandle(bus, [tuple(p) for p in cfg.deadman])
    estop = EmulatedEStop(bus, [tuple(p) for p in cfg.estop])
    return DeviceGroup(bus, [handle, estop, spindle]), spindle


def run_devices(cfg: PeripheralsConfig, spec: str, duration_s: float, period_s: float = 0.005, should_stop=lambda: False) -> int:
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


class Handpiece:
    def __init__(self, cfg: PeripheralsConfig, run_dir: Path | None = None):
        spec = cfg.can
        if spec == "virtual":
            spec = f"virtual:knee-{uuid.uuid4().hex[:12]}"  # a private bus for this run
        self.spec = spec
        self.cfg = cfg
        self._buses = []
        self.bus = self._open(spec)
        self.monitor = Peripherals(self.bus, heartbeat_timeout_s=cfg.heartbeat_timeout_s)
        self.group: DeviceGroup | None = None
        self.spindle: EmulatedSpindle | None = None
        if cfg.devices == "emulated":
            self.group, self.spindle = emulated_devices(self._open(spec), cfg)
        self.recorder = CanRecorder(self._open(spec), run_dir) if run_dir is not None else None
        self._spindle_on: bool | None = None
        self._spindle_sent_s = float("-inf")

    def _open(self, spec: str):
        bus = open_bus(spec)
        self._buses.append(bus)
        return bus

    def step_devices(self, now_s: float) -> None:
        """The emulated devices' turn (part of the simulated world, not of the host's work)."""
        if self.group is not None:
            self.group.step(now_s)

    def poll(self, now_s: float) -> PeripheralState:
        """Before the interpreter: read what the devices said."""
        return self.monitor.poll(now_s)

    def after_command(self, state: StateView, cmd: Command) -> None:
        """After the command computed from `state`: the host's heartbeat, the spindle command,
        the CAN log."""
        now_s, safe = state.time_s, state.safe
        self.monitor.send_heartbeat(now_s, safe)
        want = bool(cmd.flags & CMD["CUTTER"]) and not safe
        resend = want and not self.monitor.state.spindle_running and now_s - self._spindle_sent_s >= SPINDLE_RESEND_S
        if want != self._spindle_on or resend:
            self.monitor.command_spindle(want, self.cfg.spindle_rpm if want else 0.0)
            self._spindle_on, self._spindle_sent_s = want, now_s
        if self.spindle is not None:
            self.spindle.set_load_n(math.hypot(*state.force_n))  # the emulated spindle's current rises with the load
        if self.recorder is not None:
            self.recorder.poll()

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.poll()
            self.recorder.close()
        for bus in self._buses:
            bus.shutdown()
        self._buses.clear()


def open_handpiece(cfg: PeripheralsConfig, run_dir: Path | None) -> Handpiece | None:
    """The run's handpiece from the resolved scenario's [peripherals], or None when it has no CAN bus."""
    return None if cfg.can == "none" else Handpiece(cfg, run_dir)
