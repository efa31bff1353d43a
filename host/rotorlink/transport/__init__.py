"""Transports chosen by URL.

    open_transport("/dev/ttyUSB0")              serial device (921600 8N1)
    open_transport("COM3")                      serial device on Windows
    open_transport("socket://127.0.0.1:5760")   any pyserial URL: socket, loop,
    open_transport("loop://")                   rfc2217, spy, ...
    open_transport("udp://127.0.0.1:14650")     whole frames per datagram
    open_transport("can://virtual/bus0")        python-can, ids 0x7A0/0x7A1
    open_transport("can://udp_multicast/239.74.163.2")

Every transport is a `Transport` (see `rotorlink.transport.base`): `read()`
returns what arrived within `read_timeout` (b"" if nothing), `write()` sends
whole encoded frames, `close()` releases the port. A new scheme is a subclass
decorated with `register_transport`.
"""

from __future__ import annotations

from rotorlink.transport.base import (
    DEFAULT_READ_TIMEOUT,
    Transport,
    known_schemes,
    register_transport,
    scheme_of,
    transport_class,
)
from rotorlink.transport.canbus import CanTransport
from rotorlink.transport.serialport import DEFAULT_BAUD, SerialTransport, existing_ports
from rotorlink.transport.udp import UdpTransport

__all__ = [
    "DEFAULT_BAUD",
    "DEFAULT_READ_TIMEOUT",
    "CanTransport",
    "SerialTransport",
    "Transport",
    "UdpTransport",
    "existing_ports",
    "known_schemes",
    "open_transport",
    "register_transport",
    "scheme_of",
    "transport_class",
]


def open_transport(
    url: str, *, read_timeout: float = DEFAULT_READ_TIMEOUT, baudrate: int = DEFAULT_BAUD
) -> Transport:
    """Open the transport `url` names. `baudrate` applies to serial devices."""
    cls = transport_class(url)
    if issubclass(cls, SerialTransport):
        return cls(url, read_timeout=read_timeout, baudrate=baudrate)
    return cls(url, read_timeout=read_timeout)
