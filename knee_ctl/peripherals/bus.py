"""Opening the handpiece CAN bus from ``--can INTERFACE:CHANNEL`` (python-can).

Examples: ``virtual:knee`` (in-process, for tests and lockstep), ``udp_multicast:239.74.163.2``
(several processes on this machine only), ``socketcan:can0`` (a real adapter on Linux).
"""

from __future__ import annotations

import ipaddress
import re
from typing import Any

import can
from can.interfaces import VALID_INTERFACES

from knee_ctl.peripherals.loopback_multicast import LoopbackUdpMulticastBus

EXAMPLES = "--can virtual:knee, --can udp_multicast:239.74.163.2 or --can socketcan:can0"

#: A Linux network interface name (IFNAMSIZ - 1 characters, no spaces, slashes or colons).
_LINUX_IFNAME = re.compile(r"[A-Za-z0-9_.-]{1,15}")


class CanSpecError(ValueError):
    """A ``--can`` value that cannot name a bus; the message says what to write instead."""


class CanOpenError(RuntimeError):
    """A well-formed ``--can`` bus that python-can could not open."""


def parse_can_spec(spec: str) -> tuple[str, str]:
    """``"INTERFACE:CHANNEL"`` → ``(interface, channel)`` for ``can.Bus``, checked before anything opens."""
    interface, sep, channel = spec.strip().partition(":")
    if not sep or not interface or not channel:
        raise CanSpecError(f"--can {spec!r}: expected INTERFACE:CHANNEL, e.g. {EXAMPLES}")
    if interface not in VALID_INTERFACES:
        raise CanSpecError(
            f"--can {spec!r}: unknown interface {interface!r}; use virtual, udp_multicast or socketcan (or another python-can interface: {', '.join(sorted(VALID_INTERFACES))}), e.g. {EXAMPLES}"
        )
    if interface == "udp_multicast":
        _check_ipv4_multicast(spec, channel)
    elif interface == "socketcan" and not _LINUX_IFNAME.fullmatch(channel):
        raise CanSpecError(f"--can {spec!r}: {channel!r} is not a network interface name; e.g. --can socketcan:can0")
    elif any(c.isspace() for c in channel):
        raise CanSpecError(f"--can {spec!r}: the channel must not contain spaces, e.g. {EXAMPLES}")
    return interface, channel


def _check_ipv4_multicast(spec: str, channel: str) -> None:
    try:
        address = ipaddress.ip_address(channel)
    except ValueError:
        address = None
    if address is None or address.version != 4 or not address.is_multicast:
        raise CanSpecError(f"--can {spec!r}: udp_multicast needs an IPv4 multicast group (224.0.0.0/4; IPv6 is not supported here), e.g. --can udp_multicast:239.74.163.2")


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
        return can.Bus(interface=interface, channel=channel, receive_own_messages=receive_own_messages, **bus_kwargs)
    except can.CanInterfaceNotImplementedError as e:
        hint = " (install python-can[multicast], which brings msgpack)" if interface == "udp_multicast" else ""
        raise CanOpenError(f"--can {spec}: python-can cannot use {interface} here: {e}{hint}") from e
    except (can.CanError, OSError) as e:
        raise CanOpenError(f"--can {spec}: could not open the bus: {e}") from e


def drain(bus: can.BusABC, max_frames: int) -> list[can.Message]:
    """Every frame already received (at most ``max_frames``), without waiting."""
    out: list[can.Message] = []
    while len(out) < max_frames:
        msg = bus.recv(timeout=0)
        if msg is None:
            break
        out.append(msg)
    return out
