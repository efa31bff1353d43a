"""The host-link endpoints of the emulator: a pty, a TCP server (one
client at a time, for pyserial's ``socket://``) and a CAN bus through
python-can. All non-blocking; the runner polls them between steps."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import socket
import termios
import time
import tty
from typing import Any

from rotorlink.sim.errors import LinkError

# Unread bytes the pty may hold before the emulator treats its reader as gone.
PTY_HIGH_WATER = 16 * 1024
# Bytes queued for a TCP client beyond which the board waits (speed max) or
# drops (real time).
TCP_HIGH_WATER = 256 * 1024


class PtyLink:
    """A pty whose slave path a client opens. The emulator keeps its own
    slave fd open, so a client closing never gives EIO on the master."""

    def __init__(self) -> None:
        try:
            self.master, self.slave = os.openpty()
        except OSError as e:
            raise LinkError(f"cannot create a pty: {e.strerror}") from e
        tty.setraw(self.slave)  # no echo, no line discipline before a client sets its own
        attrs = termios.tcgetattr(self.slave)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self.slave, termios.TCSANOW, attrs)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.pending = bytearray()
        self._unread_prev = 0
        self.reader_seen = 0.0  # wall time the client last took bytes
        self.flushed = 0

    def fileno(self) -> int:
        return self.master

    def read(self) -> bytes:
        try:
            return os.read(self.master, 65536)
        except BlockingIOError:
            return b""
        except OSError as e:
            if e.errno == errno.EIO:
                return b""
            raise

    def unread(self) -> int:
        """Bytes written to the pty that the client has not read yet."""
        buf = fcntl.ioctl(self.slave, termios.FIONREAD, b"\0\0\0\0")
        return int.from_bytes(buf, "little")

    def write(self, data: bytes) -> None:
        self.pending += data
        self.flush()

    def flush(self) -> None:
        now = time.monotonic()
        unread = self.unread()
        if unread < self._unread_prev:
            self.reader_seen = now
        if self.pending and unread > PTY_HIGH_WATER and now - self.reader_seen > 0.5:
            # nobody is reading: drop what waits, as a serial line with no
            # listener would
            termios.tcflush(self.slave, termios.TCIFLUSH)
            self.flushed += unread
            unread = 0
        while self.pending:
            try:
                n = os.write(self.master, self.pending[:4096])
            except BlockingIOError:
                break
            except OSError as e:
                if e.errno == errno.EIO:
                    break
                raise
            del self.pending[:n]
        self._unread_prev = self.unread()

    def backlogged(self) -> bool:
        """True while an active reader is behind: the board should wait."""
        return (len(self.pending) > 0 or self.unread() > PTY_HIGH_WATER) \
            and time.monotonic() - self.reader_seen < 0.5

    def close(self) -> None:
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


class TcpLink:
    """A TCP server for one link client at a time; a second client is
    closed at once while the first is connected."""

    def __init__(self, host: str, port: int) -> None:
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            self.server.bind((host, port))
        except OSError as e:
            self.server.close()
            if e.errno == errno.EADDRINUSE:
                raise LinkError(f"link port {host}:{port} is already in use: "
                                "choose another --tcp-port or 0 for any free port") from e
            raise LinkError(f"cannot listen on {host}:{port}: {e.strerror}") from e
        self.server.listen(4)
        self.server.setblocking(False)
        self.port = self.server.getsockname()[1]
        self.url = f"socket://{host}:{self.port}"
        self.client: socket.socket | None = None
        self.pending = bytearray()
        self.connects = 0
        self.refused = 0

    def accept(self) -> bool:
        """Accepts a waiting client; True if a new one became the link client."""
        try:
            conn, _ = self.server.accept()
        except BlockingIOError:
            return False
        if self.client is not None and not self._client_gone():
            self.refused += 1
            conn.close()
            return False
        self.drop()
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.client = conn
        self.pending.clear()
        self.connects += 1
        return True

    def _client_gone(self) -> bool:
        """True if the current client has closed (EOF is all that is left)."""
        assert self.client is not None
        try:
            peek = self.client.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT)
        except BlockingIOError:
            return False
        except OSError:
            return True
        return peek == b""

    def read(self) -> bytes:
        if self.client is None:
            return b""
        try:
            data = self.client.recv(65536)
        except BlockingIOError:
            return b""
        except OSError:
            self.drop()
            return b""
        if not data:
            self.drop()
        return data

    def write(self, data: bytes) -> None:
        if self.client is None:
            return
        self.pending += data
        self.flush()

    def flush(self) -> None:
        while self.client is not None and self.pending:
            try:
                n = self.client.send(self.pending[:65536])
            except BlockingIOError:
                return
            except OSError:
                self.drop()
                return
            del self.pending[:n]

    def backlogged(self) -> bool:
        return self.client is not None and len(self.pending) > TCP_HIGH_WATER

    def trim(self) -> None:
        """Drops the oldest queued bytes beyond the high-water mark."""
        if len(self.pending) > TCP_HIGH_WATER:
            del self.pending[: len(self.pending) - TCP_HIGH_WATER]

    def drop(self) -> None:
        if self.client is not None:
            with contextlib.suppress(OSError):
                self.client.close()
        self.client = None
        self.pending.clear()

    def close(self) -> None:
        self.drop()
        self.server.close()


class CanLink:
    """The link on CAN (SPEC.md section 5) through python-can: ``virtual``
    (in one process) or ``udp_multicast`` (across processes)."""

    HOST_TO_BOARD = 0x7A0
    BOARD_TO_HOST = 0x7A1

    def __init__(self, spec: str) -> None:
        import can  # python-can: imported only when CAN is asked for

        iface, _, channel = spec.partition(":")
        if iface not in ("virtual", "udp_multicast"):
            raise LinkError(f"--can {spec!r}: interface must be virtual or udp_multicast")
        if iface == "udp_multicast" and not channel:
            channel = "239.74.163.2"
        if iface == "virtual" and not channel:
            channel = "rotorlink"
        self.kwargs: dict[str, Any] = {"interface": iface, "channel": channel,
                                       "receive_own_messages": False}
        try:
            self.bus = can.Bus(**self.kwargs)
        except Exception as e:  # python-can raises assorted errors at open
            raise LinkError(f"cannot open CAN bus {iface}:{channel}: {e}") from e
        self._can = can
        self.spec = f"{iface}:{channel}"

    def recv_all(self) -> list[bytes]:
        out: list[bytes] = []
        while True:
            msg = self.bus.recv(timeout=0)
            if msg is None:
                return out
            if msg.arbitration_id == self.HOST_TO_BOARD and not msg.is_extended_id:
                out.append(bytes(msg.data))

    def send(self, can_id: int, data: bytes) -> None:
        msg = self._can.Message(arbitration_id=can_id, data=data, is_extended_id=False)
        # a full bus queue loses the frame, as a real bus would
        with contextlib.suppress(self._can.CanError):
            self.bus.send(msg)

    def close(self) -> None:
        self.bus.shutdown()
