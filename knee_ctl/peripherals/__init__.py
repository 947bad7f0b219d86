"""The surgeon's handpiece over CAN: dead-man handle, spindle and emergency stop (thesis 2.4).

- ``bus``: ``--can INTERFACE:CHANNEL`` → a python-can bus;
- ``loopback_multicast``: ``udp_multicast`` confined to this machine;
- ``frames``: the DBC (``knee_ctl/data/handpiece.dbc``) and cantools encode/decode;
- ``heartbeat``: rolling alive counters and their supervision;
- ``monitor``: the host's ``Peripherals`` (poll, spindle command, host heartbeat);
- ``devices``: emulated handle, spindle and e-stop, stepped on the caller's time;
- ``recorder``: the run's ``can.asc``.
"""

from knee_ctl.peripherals.bus import CanOpenError, CanSpecError, open_bus, parse_can_spec
from knee_ctl.peripherals.devices import DeviceGroup, EmulatedEStop, EmulatedHandle, EmulatedSpindle
from knee_ctl.peripherals.monitor import CAUSES, Peripherals, PeripheralState
from knee_ctl.peripherals.recorder import CAN_LOG_NAME, CanRecorder, read_can_log

__all__ = [
    "CAN_LOG_NAME",
    "CAUSES",
    "CanOpenError",
    "CanRecorder",
    "CanSpecError",
    "DeviceGroup",
    "EmulatedEStop",
    "EmulatedHandle",
    "EmulatedSpindle",
    "PeripheralState",
    "Peripherals",
    "open_bus",
    "parse_can_spec",
    "read_can_log",
]
