"""`udp://HOST:PORT`: whole encoded frames in UDP datagrams (SPEC.md section 5).

The host sends from an ephemeral port to HOST:PORT; the board (or a bridge)
answers to wherever the datagrams came from. Each `write()` is one datagram,
so a datagram always holds whole frames with their delimiters."""

from __future__ import annotations

import os
import socket
import sys
from typing import ClassVar
from urllib.parse import urlsplit

from rotorlink.errors import BadUrl, NoSuchPort
from rotorlink.transport.base import DEFAULT_READ_TIMEOUT, Transport, register_transport

MAX_DATAGRAM = 65535


def parse_host_port(url: str, scheme: str) -> tuple[str, int]:
    """HOST and PORT of `scheme://HOST:PORT`, or BadUrl naming what is wrong."""
    parts = urlsplit(url)
    if parts.scheme.lower() != scheme:
        raise BadUrl(f"{url!r} is not a {scheme}:// URL")
    try:
        port = parts.port
    except ValueError as exc:
        raise BadUrl(f"bad port in {url!r}: {exc}") from exc
    if not parts.hostname or port is None:
        raise BadUrl(f"{url!r} needs a host and a port: {scheme}://HOST:PORT")
    return parts.hostname, port


@register_transport
class UdpTransport(Transport):
    """Datagrams to and from one board endpoint."""

    schemes: ClassVar[tuple[str, ...]] = ("udp",)
    aligned: ClassVar[bool] = True

    def __init__(self, url: str, read_timeout: float = DEFAULT_READ_TIMEOUT) -> None:
        super().__init__(url, read_timeout)
        host, port = parse_host_port(url, "udp")
        try:
            infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
        except socket.gaierror as exc:
            raise NoSuchPort(f"cannot resolve {host!r} in {url!r}: {exc.strerror}") from exc
        family, _, _, _, addr = infos[0]
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self._sock.settimeout(read_timeout)
        try:
            self._sock.connect(addr)
        except OSError as exc:
            self._sock.close()
            raise NoSuchPort(f"cannot reach {url}: {exc.strerror}") from exc
        self.local_address: tuple[str, int] = self._sock.getsockname()[:2]

    def _read_chunk(self) -> bytes:
        try:
            data = self._sock.recv(MAX_DATAGRAM)
        except TimeoutError:
            return b""
        chunks = [data]
        self._sock.setblocking(False)
        try:
            while True:
                chunks.append(self._sock.recv(MAX_DATAGRAM))
        except BlockingIOError:
            pass
        finally:
            self._sock.settimeout(self.read_timeout)
        return b"".join(chunks)

    def _in_waiting(self) -> int:
        if os.name != "posix":
            return 0
        import fcntl
        import termios

        # FIONREAD on a datagram socket: the size of the next datagram
        buf = fcntl.ioctl(self._sock.fileno(), termios.FIONREAD, b"\0\0\0\0")
        return int.from_bytes(buf, sys.byteorder)

    def _write_chunk(self, data: bytes) -> None:
        self._sock.send(data)

    def _close(self) -> None:
        self._sock.close()
