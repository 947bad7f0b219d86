"""The handpiece bus named by ``--can INTERFACE:CHANNEL`` (or ``[peripherals] can``), checked
before anything opens: the scenario checks it as the CLI does, and the peripherals open it."""

from __future__ import annotations

import ipaddress
import re

from can.interfaces import VALID_INTERFACES

EXAMPLES = "--can virtual:knee, --can udp_multicast:239.74.163.2 or --can socketcan:can0"

#: A Linux network interface name (IFNAMSIZ - 1 characters, no spaces, slashes or colons).
_LINUX_IFNAME = re.compile(r"[A-Za-z0-9_.-]{1,15}")


class CanSpecError(ValueError):
    """A ``--can`` value that cannot name a bus; the message says what to write instead."""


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
