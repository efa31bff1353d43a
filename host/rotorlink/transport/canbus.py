"""`can://INTERFACE/CHANNEL`: the encoded byte stream over classic CAN.

SPEC.md section 5: the stream, delimiters included, cut into CAN frames of
1-8 data bytes in order, 11-bit id 0x7A0 host to board and 0x7A1 board to
host. A lost CAN frame corrupts only the protocol frame it belonged to; the
0x00 delimiter resynchronises as after serial garbage.

Any python-can interface works: `can://socketcan/can0`, `can://virtual/NAME`
(buses in one process), `can://udp_multicast/239.74.163.2` (across
processes on one host). Query options pass to `can.Bus` (`?bitrate=1000000`,
`?port=43113` for udp_multicast); `role=board` swaps the two ids, for
bridges and emulators that play the board's side."""

from __future__ import annotations

import contextlib
import fcntl
import sys
import termios
from typing import TYPE_CHECKING, Any, ClassVar
from urllib.parse import parse_qsl, urlsplit

from rotorlink.errors import BadUrl, NoSuchPort
from rotorlink.protocol._catalogue import CATALOGUE
from rotorlink.transport.base import DEFAULT_READ_TIMEOUT, Transport, register_transport

if TYPE_CHECKING:
    import can

CAN_ID_HOST_TO_BOARD: int = CATALOGUE["protocol"]["can_id_host_to_board"]
CAN_ID_BOARD_TO_HOST: int = CATALOGUE["protocol"]["can_id_board_to_host"]
CAN_DLC_MAX = 8
_DRAIN_MAX = 256


def _option_value(text: str) -> Any:
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    try:
        return int(text, 0)
    except ValueError:
        return text


def parse_can_url(url: str) -> tuple[str, str, dict[str, Any]]:
    """(interface, channel, options) of `can://INTERFACE/CHANNEL?k=v`."""
    parts = urlsplit(url)
    interface = parts.netloc
    channel = parts.path.lstrip("/")
    if parts.scheme.lower() != "can" or not interface or not channel:
        raise BadUrl(f"{url!r} must look like can://INTERFACE/CHANNEL (e.g. can://virtual/bus0)")
    return interface, channel, {k: _option_value(v) for k, v in parse_qsl(parts.query)}


@register_transport
class CanTransport(Transport):
    """The byte stream segmented into classic CAN frames."""

    schemes: ClassVar[tuple[str, ...]] = ("can",)

    def __init__(self, url: str, read_timeout: float = DEFAULT_READ_TIMEOUT) -> None:
        super().__init__(url, read_timeout)
        import can  # python-can takes 0.2 s to import: only when used

        self._link_errors = (can.CanError, OSError)
        interface, channel, options = parse_can_url(url)
        role = options.pop("role", "host")
        if role not in ("host", "board"):
            raise BadUrl(f"role must be host or board in {url!r}, not {role!r}")
        if role == "host":
            self.tx_id, self.rx_id = CAN_ID_HOST_TO_BOARD, CAN_ID_BOARD_TO_HOST
        else:
            self.tx_id, self.rx_id = CAN_ID_BOARD_TO_HOST, CAN_ID_HOST_TO_BOARD
        if interface == "udp_multicast":
            options.setdefault("fd", False)
        try:
            self._bus: can.BusABC = can.Bus(
                interface=interface,
                channel=channel,
                can_filters=[{"can_id": self.rx_id, "can_mask": 0x7FF, "extended": False}],
                **options,
            )
        except (can.CanInterfaceNotImplementedError, ValueError, ImportError) as exc:
            raise BadUrl(f"python-can cannot use interface {interface!r} ({url}): {exc}") from exc
        except (can.CanError, OSError) as exc:
            raise NoSuchPort(f"cannot open CAN {interface}/{channel}: {exc}") from exc
        except TypeError as exc:
            raise BadUrl(f"bad option for CAN interface {interface!r} in {url!r}: {exc}") from exc
        self._message = can.Message
        if interface == "udp_multicast":
            _grow_receive_buffer(self._bus)

    def _accept(self, msg: can.Message | None) -> bytes:
        if (
            msg is None
            or msg.arbitration_id != self.rx_id
            or msg.is_extended_id
            or msg.is_error_frame
            or msg.is_remote_frame
        ):
            return b""
        return bytes(msg.data)

    def _read_chunk(self) -> bytes:
        first = self._accept(self._bus.recv(self.read_timeout))
        if not first:
            return b""
        chunks = [first]
        for _ in range(_DRAIN_MAX):
            msg = self._bus.recv(0.0)
            if msg is None:
                break
            chunks.append(self._accept(msg))
        return b"".join(chunks)

    def _in_waiting(self) -> int:
        """CAN frames received and unread: python-can's virtual bus keeps them in its
        queue; udp_multicast (and socketcan) in the socket, which FIONREAD counts."""
        bus_queue = getattr(self._bus, "queue", None)
        if bus_queue is not None and hasattr(bus_queue, "qsize"):
            return int(bus_queue.qsize())
        try:
            fd = self._bus.fileno()
        except (NotImplementedError, OSError, AttributeError):
            return 0
        buf = fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0")
        return int.from_bytes(buf, sys.byteorder)

    def _write_chunk(self, data: bytes) -> None:
        for start in range(0, len(data), CAN_DLC_MAX):
            self._bus.send(
                self._message(
                    arbitration_id=self.tx_id,
                    data=data[start : start + CAN_DLC_MAX],
                    is_extended_id=False,
                )
            )

    def _close(self) -> None:
        try:
            self._bus.shutdown()
        except Exception as exc:  # a backend's own error while releasing
            raise OSError(str(exc)) from exc



UDP_RCVBUF = 4 << 20
"""Receive buffer asked for a udp_multicast bus: the default (about 200 KiB
of kernel memory, some 70 ms of this link's CAN frames) overflows whenever
the reading process is descheduled that long, and every overflow loses a
CAN frame, so a protocol frame."""


def _grow_receive_buffer(bus: can.BusABC) -> None:
    """Raise SO_RCVBUF of a udp_multicast bus's socket (through a dup of its
    public fileno(); the kernel caps it at net.core.rmem_max)."""
    import socket

    try:
        fd = bus.fileno()
        dup = socket.fromfd(fd, socket.AF_INET, socket.SOCK_DGRAM)
    except (OSError, NotImplementedError):
        return
    with dup, contextlib.suppress(OSError):
        dup.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF)
