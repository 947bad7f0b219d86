"""The surgeon's handpiece over CAN: dead-man handle, spindle and emergency stop (thesis 2.4).

- ``bus``: ``--can INTERFACE:CHANNEL`` → a python-can bus;
- ``loopback_multicast``: ``udp_multicast`` confined to this machine;
- ``frames``: the DBC (``knee_ctl/data/handpiece.dbc``) and cantools encode/decode;
- ``heartbeat``: rolling alive counters and their supervision;
- ``handpiece_watch``: the host's ``Peripherals`` (poll, spindle command, host heartbeat);
- ``devices``: emulated handle, spindle and e-stop, stepped on the caller's time;
- ``can_log``: the run's ``can.asc``.
"""

from knee_ctl.peripherals.bus import CanOpenError, CanSpecError, open_bus, parse_can_spec
from knee_ctl.peripherals.can_log import CAN_LOG_NAME, CanLogWriter, read_can_log
from knee_ctl.peripherals.devices import DeviceGroup, EmulatedEStop, EmulatedHandle, EmulatedSpindle
from knee_ctl.peripherals.handpiece_watch import CAUSES, Peripherals, PeripheralState

__all__ = [
    "CAN_LOG_NAME",
    "CAUSES",
    "CanLogWriter",
    "CanOpenError",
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
