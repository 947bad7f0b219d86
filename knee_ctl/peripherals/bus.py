"""Opening the handpiece CAN bus from ``--can INTERFACE:CHANNEL`` (python-can).

Examples: ``virtual:knee`` (in-process, for tests and lockstep), ``udp_multicast:239.74.163.2``
(several processes on this machine only), ``socketcan:can0`` (a real adapter on Linux).
"""

from __future__ import annotations

import queue
import time
from typing import Any

import can
from can.interfaces.virtual import VirtualBus

from knee_ctl.config.can_spec import EXAMPLES, CanSpecError, parse_can_spec
from knee_ctl.peripherals.loopback_multicast import LoopbackUdpMulticastBus

__all__ = ["EXAMPLES", "CanOpenError", "CanSpecError", "drain", "open_bus", "parse_can_spec"]


class CanOpenError(RuntimeError):
    """A well-formed ``--can`` bus that python-can could not open."""


def open_bus(spec: str, *, receive_own_messages: bool = False, **bus_kwargs: Any) -> can.BusABC:
    """Open the bus named by ``spec``; the caller shuts it down (``with open_bus(...) as bus:``).

    ``udp_multicast`` here is host-only: the group is joined and sent on the loopback device
    with TTL 0 (``LoopbackUdpMulticastBus``), so no datagram or IGMP report leaves this machine
    and none from another host is taken in; ``port=`` picks the UDP port (parallel runs: one
    each). That interface always echoes a bus's own frames back to it (``receive_own_messages``
    does not apply); our receivers drop frames of the identifiers they send themselves.
    """
    interface, channel = parse_can_spec(spec)
    try:
        if interface == "udp_multicast":
            return LoopbackUdpMulticastBus(channel, **bus_kwargs)
        if interface == "virtual":
            return CopyingVirtualBus(channel=channel, receive_own_messages=receive_own_messages, **bus_kwargs)
        return can.Bus(interface=interface, channel=channel, receive_own_messages=receive_own_messages, **bus_kwargs)
    except can.CanInterfaceNotImplementedError as e:
        hint = " (install python-can[multicast], which brings msgpack)" if interface == "udp_multicast" else ""
        raise CanOpenError(f"--can {spec}: python-can cannot use {interface} here: {e}{hint}") from e
    except (can.CanError, OSError) as e:
        raise CanOpenError(f"--can {spec}: could not open the bus: {e}") from e


class CopyingVirtualBus(VirtualBus):
    """python-can's virtual bus, each receiver's copy of a frame made field by field instead of
    by ``copy.deepcopy`` (a sixth of its cost; a lockstep's handpiece sends a few frames a host
    period to two or three receivers): the same fields, the same queues, the same order."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            copy = can.Message(
                timestamp=timestamp,
                arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame,
                channel=self.channel_id,
                dlc=msg.dlc,
                data=bytes(msg.data),  # a bytearray of its own
                is_fd=msg.is_fd,
                is_rx=bus_queue is not self.queue,
                bitrate_switch=msg.bitrate_switch,
                error_state_indicator=msg.error_state_indicator,
            )
            try:
                bus_queue.put(copy, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")


def drain(bus: can.BusABC, max_frames: int) -> list[can.Message]:
    """Every frame already received (at most ``max_frames``), without waiting."""
    out: list[can.Message] = []
    while len(out) < max_frames:
        msg = bus.recv(timeout=0)
        if msg is None:
            break
        out.append(msg)
    return out
