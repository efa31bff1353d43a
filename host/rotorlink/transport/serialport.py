"""Serial devices and every pyserial URL (`socket://`, `loop://`, `rfc2217://`,
`spy://`, ...) through `serial.serial_for_url()`.

Open errors become specific, actionable exceptions: a missing device names
the serial ports that do exist, a refused open says to join the `dialout`
group, a path that is not a terminal says so."""

from __future__ import annotations

import contextlib
import errno
import importlib.util
import os
import select
import socket
import sys
from typing import ClassVar

if os.name == "posix":
    import fcntl
    import termios

import serial
from serial.tools import list_ports

from rotorlink.errors import (
    BadUrl,
    NoSuchPort,
    NotASerialPort,
    PortBusy,
    PortPermissionDenied,
    TransportError,
)
from rotorlink.transport.base import (
    DEFAULT_READ_TIMEOUT,
    Transport,
    register_fallback,
    register_transport,
)

DEFAULT_BAUD = 921600
"""USART1 on the board runs 921600 8N1 (protocol/SPEC.md section 5)."""

READ_SIZE = 65536

WRITE_TIMEOUT = 2.0
"""Seconds a write may block before the link counts as dead."""

BUSY_PROBE_S = 0.05
"""Seconds a new socket:// connection is watched for an immediate close: a
server that serves one client at a time (the emulator's link, ser2net)
accepts a second one and closes it at once."""

DRAIN_LIMIT = 4 << 20
"""Bytes `reset_input()` reads away from a socket at most (a peer that
streams faster than we drain must not hold the handshake forever)."""


def _pyserial_has_scheme(scheme: str) -> bool:
    if not scheme:
        return False
    return importlib.util.find_spec(f"serial.urlhandler.protocol_{scheme}") is not None


def existing_ports() -> list[str]:
    """Device names of the serial ports the OS lists."""
    return sorted(p.device for p in list_ports.comports())


def _permission_advice(port: str) -> str:
    if sys.platform.startswith("linux"):
        return (
            f"permission denied opening {port}: add your user to the dialout group "
            "(sudo usermod -aG dialout $USER), then log out and in again"
        )
    return f"permission denied opening {port}: another program may hold it, or you lack access"


@register_transport
class SerialTransport(Transport):
    """A serial port or any pyserial URL."""

    schemes: ClassVar[tuple[str, ...]] = ("", "socket", "loop", "rfc2217", "spy", "serial")

    def __init__(
        self,
        url: str,
        read_timeout: float = DEFAULT_READ_TIMEOUT,
        baudrate: int = DEFAULT_BAUD,
    ) -> None:
        super().__init__(url, read_timeout)
        self._link_errors = (serial.SerialException, OSError)
        port = url[len("serial://"):] if url.lower().startswith("serial://") else url
        is_device = "://" not in port
        try:
            if is_device:
                self._ser = serial.Serial(
                    port,
                    baudrate=baudrate,
                    timeout=read_timeout,
                    write_timeout=WRITE_TIMEOUT,
                    exclusive=True,
                )
            else:
                self._ser = serial.serial_for_url(
                    port, baudrate=baudrate, timeout=read_timeout, write_timeout=WRITE_TIMEOUT
                )
        except ValueError as exc:
            raise BadUrl(f"cannot open {url!r}: {exc}") from exc
        except (serial.SerialException, OSError) as exc:
            raise _open_error(port, is_device, exc) from exc
        if is_device:
            # bytes a device buffered before we opened it belong to nobody
            self._ser.reset_input_buffer()
        fd = getattr(self._ser, "fd", None)
        self._fd: int | None = fd if is_device and isinstance(fd, int) and os.name == "posix" \
            else None
        # pyserial opens a POSIX device O_NONBLOCK: a read can be tried before
        # any select (the Board's reader pauses between reads, so bytes mostly
        # wait by then)
        self._read_first = self._fd is not None and \
            bool(fcntl.fcntl(self._fd, fcntl.F_GETFL) & os.O_NONBLOCK)
        sock = getattr(self._ser, "_socket", None)
        self._sock: socket.socket | None = sock if isinstance(sock, socket.socket) else None
        if self._sock is not None:
            # pyserial's socket handler leaves Nagle on: a small write after
            # another waits ~40 ms for the peer's delayed ACK (FACTS.md)
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._probe_busy(port)

    def _probe_busy(self, port: str) -> None:
        assert self._sock is not None
        ready, _, _ = select.select([self._sock], [], [], BUSY_PROBE_S)
        if not ready:
            return
        try:
            peek = self._sock.recv(1, socket.MSG_PEEK)
        except BlockingIOError:
            return
        except OSError as exc:
            self._ser.close()
            raise _busy(port, f"connection reset at once ({exc.strerror})") from exc
        if not peek:
            self._ser.close()
            raise _busy(port, "it accepted the connection and closed it at once")

    def _read_chunk(self) -> bytes:
        if self._sock is not None:
            # a TCP socket: one select and one recv per chunk
            ready, _, _ = select.select([self._sock], [], [], self.read_timeout)
            if not ready:
                return b""
            try:
                chunk = self._sock.recv(READ_SIZE)
            except BlockingIOError:
                return b""
            if not chunk:
                if self.bytes_in == 0:
                    raise _busy(self.url, "it closed the connection before sending anything")
                raise serial.SerialException("socket disconnected (the peer closed it)")
            return chunk
        return self._read_serial()

    def _in_waiting(self) -> int:
        if self._fd is not None:
            return _fionread(self._fd)
        if self._sock is not None:
            return _fionread(self._sock.fileno())
        return int(self._ser.in_waiting)

    def _reset_input(self) -> None:
        if self._fd is not None:
            termios.tcflush(self._fd, termios.TCIFLUSH)
        elif self._sock is not None:
            dropped = 0
            while dropped < DRAIN_LIMIT:
                try:
                    chunk = self._sock.recv(READ_SIZE)
                except BlockingIOError:
                    return
                if not chunk:
                    return  # EOF: the next read reports it
                dropped += len(chunk)
        else:
            self._ser.reset_input_buffer()

    def _read_serial(self) -> bytes:
        if self._fd is not None:
            # a POSIX device: one read when bytes wait, else one select and one
            # read, where pyserial's read(1) + in_waiting + read(n) costs five calls
            if self._read_first:
                # nothing waiting gives EAGAIN, or b"" (a raw tty with VMIN 0):
                # then the select below waits, and judges an empty read after it
                with contextlib.suppress(BlockingIOError):
                    chunk = os.read(self._fd, READ_SIZE)
                    if chunk:
                        return chunk
            ready, _, _ = select.select([self._fd], [], [], self.read_timeout)
            if not ready:
                return b""
            chunk = os.read(self._fd, READ_SIZE)
            if not chunk:
                raise serial.SerialException("device reports readiness to read but returned "
                                             "no data (device disconnected?)")
            return chunk
        data: bytes = self._ser.read(1)
        if data:
            waiting = self._ser.in_waiting
            if waiting:
                data += self._ser.read(waiting)
        return data

    def _write_chunk(self, data: bytes) -> None:
        self._ser.write(data)

    def _close(self) -> None:
        self._ser.close()


def _fionread(fd: int) -> int:
    buf = fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0")
    return int.from_bytes(buf, sys.byteorder)


def _busy(port: str, what: str) -> PortBusy:
    return PortBusy(f"{port} is in use: {what}, as a server that serves one client at a "
                    "time does while another client is connected (close the other "
                    "program, or connect to a free port)")


def _open_error(port: str, is_device: bool, exc: BaseException) -> TransportError:
    code = getattr(exc, "errno", None)
    text = str(exc)
    if code is None and isinstance(exc.__context__, OSError):
        code = exc.__context__.errno
    # POSIX sets errno; pyserial on Windows only names the WinError in the text
    if code in (errno.EACCES, errno.EPERM) or "Permission denied" in text \
            or "PermissionError" in text:
        return PortPermissionDenied(_permission_advice(port))
    if code == errno.ENOENT or "FileNotFoundError" in text \
            or (is_device and not os.path.exists(port) and os.name == "posix"):
        present = existing_ports()
        listing = ", ".join(present) if present else "none"
        return NoSuchPort(f"no such port: {port} (serial ports present: {listing})")
    if code == errno.EBUSY or "Resource temporarily unavailable" in text or "exclusively" in text:
        return PortBusy(f"{port} is in use by another program: {text}")
    if "Inappropriate ioctl" in text or code == errno.ENOTTY:
        return NotASerialPort(f"{port} exists but is not a serial port (a terminal device)")
    if "Connection refused" in text:
        return NoSuchPort(f"nothing listens at {port} (connection refused)")
    return TransportError(f"cannot open {port}: {text}")


register_fallback(lambda scheme: SerialTransport if _pyserial_has_scheme(scheme) else None)
