"""The host-link endpoints of the emulator: a pty, a TCP server (one
client at a time, for pyserial's ``socket://``) and a CAN bus through
python-can. All non-blocking; the runner polls them between steps.

Each serial endpoint also knows how many of the bytes the board sent its
client has not read yet (`unread()`), so the runner can hold board time for
a slow host (host-paced mode, sim/README.md "Time"). Both counts are exact
on Linux, and err only towards "not read yet":

- pty: the emulator hands the kernel one batch at a time and counts the
  whole batch as unread until a poll() on its own slave fd reports no input.
  n_tty's poll flushes the pty's flip buffer first (tty_buffer_flush_work),
  so "no input" means the client has read every byte of the batch. FIONREAD
  alone is not exact: it stops at n_tty's 4095 bytes and misses bytes still
  in the flip buffer right after a write (measured: 15-37 % of writes).
- TCP: unread = bytes sent on the connection minus the bytes the client's
  application has read, which for a loopback client the kernel reports
  through sock_diag (tcp_info bytes_received less the receive queue) for
  the client's own socket. A remote client falls back to SIOCOUTQ (bytes
  its TCP has not acknowledged): there the client's receive buffer is not
  visible and counts as read.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import select
import socket
import struct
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
# Largest batch handed to the pty's kernel buffers at once (the kernel takes
# about 18 KB before a write would block).
PTY_BATCH = 16 * 1024
# Bytes kept for a pty reader that is gone (the oldest are dropped), as on a
# serial line nobody listens to.
PTY_GONE_KEEP = 16 * 1024
# Most bytes a board reset keeps for the pty's client (the line's last 20 ms
# at 921600 baud are 1.8 kB): the whole tail must fit an empty pty in one
# write. 4 KiB is n_tty's own buffer, which every kernel has; here (Linux
# 6.18) one write into a pty just read dry took at least 9,728 bytes of
# 16 KiB (8 KiB always fit, 200 of 200).
PTY_RESET_KEEP = 4096
# Seconds without progress after which the pty's openers are looked up.
PTY_OPENERS_AFTER_S = 0.5


def _other_openers(path: str) -> bool | None:
    """True if a process other than this one has `path` open, False if none
    does, None if that cannot be told (a /proc we may not read)."""
    me = os.getpid()
    unknown = False
    try:
        pids = [int(p) for p in os.listdir("/proc") if p.isdigit()]
    except OSError:
        return None
    for pid in pids:
        if pid == me:
            continue
        d = f"/proc/{pid}/fd"
        try:
            fds = os.listdir(d)
        except PermissionError:
            unknown = True
            continue
        except OSError:
            continue  # exited meanwhile
        for fd in fds:
            try:
                if os.readlink(f"{d}/{fd}") == path:
                    return True
            except OSError:
                continue
    return None if unknown else False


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
        os.set_blocking(self.slave, False)  # our own fd only: reset_line reads it dry
        self.path = os.ttyname(self.slave)
        self.pending = bytearray()
        self.batch = 0  # bytes in the kernel not yet confirmed read
        self._inq_prev = 0
        self._poll = select.poll()
        self._poll.register(self.slave, select.POLLIN)
        self.reader_seen = -1e9  # wall time the client last took bytes
        self.flushed = 0
        self.host_paced = True  # the runner sets False in strict-wall mode
        self.wait_s = 5.0  # a reader that takes nothing for this long is gone
        self._openers_checked = -1e9
        self._closed_seen = False

    def fileno(self) -> int:
        return self.master

    def read(self, max_bytes: int = 65536) -> bytes:
        try:
            return os.read(self.master, max_bytes)
        except BlockingIOError:
            return b""
        except OSError as e:
            if e.errno == errno.EIO:
                return b""
            raise

    def kernel_unread(self) -> int:
        """Bytes in the slave's n_tty buffer (FIONREAD; not the flip buffer)."""
        buf = fcntl.ioctl(self.slave, termios.FIONREAD, b"\0\0\0\0")
        return int.from_bytes(buf, "little")

    def unread(self) -> int:
        """Bytes the board sent that the client has not read, or more
        (exact once a batch is confirmed)."""
        return len(self.pending) + self.batch

    def refresh(self) -> None:
        """Confirms the kernel's batch once the client has read all of it."""
        if self.batch == 0:
            return
        now = time.monotonic()
        if not self._poll.poll(0):  # flushes the flip buffer, then no input: all read
            self.batch = 0
            self._inq_prev = 0
            self.reader_seen = now
            self._closed_seen = False
            return
        inq = self.kernel_unread()
        if inq < self._inq_prev:  # only a reader makes it shrink
            self.reader_seen = now
            self._closed_seen = False
        self._inq_prev = inq

    def write(self, data: bytes) -> None:
        self.pending += data
        self.flush()

    def flush(self) -> None:
        if not self.host_paced:
            self._flush_free()
            return
        self.refresh()
        if len(self.pending) > PTY_GONE_KEEP and not self.present():
            drop = len(self.pending) - PTY_GONE_KEEP
            del self.pending[:drop]
            self.flushed += drop
        if self.batch == 0 and self.pending:
            try:
                n = os.write(self.master, self.pending[:PTY_BATCH])
            except BlockingIOError:
                return
            except OSError as e:
                if e.errno == errno.EIO:
                    return
                raise
            del self.pending[:n]
            self.batch = n
            self._inq_prev = 0

    def present(self) -> bool:
        """A reader that has taken bytes within `wait_s` (wall) and still has
        the pty open (looked up in /proc once it pauses for 0.5 s)."""
        now = time.monotonic()
        idle = now - self.reader_seen
        if idle >= self.wait_s:
            return False
        if idle < PTY_OPENERS_AFTER_S or self.unread() == 0:
            return True
        if now - self._openers_checked >= PTY_OPENERS_AFTER_S:
            self._openers_checked = now
            self._closed_seen = _other_openers(self.path) is False
        return not self._closed_seen

    def reset_line(self, keep: int = 0) -> int:
        """A board reset: ends what the board sent that still waits for the
        client but its last `keep` bytes (what was still on the wire: the
        answer to a REBOOT), at most PTY_RESET_KEEP. The kernel's unread bytes
        are taken back first, so the tail is cut from exactly what the client
        has not read, and all of it goes back into the emptied kernel at once:
        nothing from before the reset may stay in `pending`, or it reaches the
        kernel after a client that opens the pty and flushes its input
        (stm32flash) has done so, and is read in answer to its 0x7F. The
        host's bytes (the master's input) are not touched: what it writes
        after the reset must reach the ROM. Returns the bytes dropped."""
        unread = self._take_back() + self.pending
        tail = unread[len(unread) - min(keep, PTY_RESET_KEEP, len(unread)):]
        self.pending = bytearray()
        n = 0
        if tail:
            try:
                n = os.write(self.master, tail)
            except OSError:  # EAGAIN cannot happen on an empty pty; EIO: no slave
                n = 0
        # what an empty kernel would not take is lost with the rest (not seen at
        # PTY_RESET_KEEP): queued, it would follow a client's flush
        self.batch = n if self.host_paced else 0  # host-paced: unread until confirmed read
        self._inq_prev = 0
        self._unread_prev = self.kernel_unread()  # strict-wall mode's own measure
        return len(unread) - n

    def _take_back(self) -> bytearray:
        """Reads the bytes the client has not read out of the kernel through
        the emulator's own (non-blocking) slave fd: a byte goes to the client
        or to us, never to both, so nothing is lost or doubled however the
        client's reads interleave. poll() on the slave first pushes the flip
        buffer into n_tty (as in refresh), so "no input" means empty. A
        TCIFLUSH then drops what a reader in canonical mode (an incomplete
        line) may have left."""
        got = bytearray()
        while self._poll.poll(0):
            try:
                chunk = os.read(self.slave, 65536)
            except OSError:  # EAGAIN: a partial canonical line; EIO: no master
                break
            if not chunk:
                break
            got += chunk
        with contextlib.suppress(OSError):
            termios.tcflush(self.slave, termios.TCIFLUSH)
        return got

    # ---- strict-wall mode: the pty as before host pacing ----------------------------
    _unread_prev = 0

    def _flush_free(self) -> None:
        now = time.monotonic()
        unread = self.kernel_unread()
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
        self._unread_prev = self.kernel_unread()

    def backlogged(self) -> bool:
        """Strict-wall mode: True while an active reader is behind (fast modes wait)."""
        return (len(self.pending) > 0 or self.kernel_unread() > PTY_HIGH_WATER) \
            and time.monotonic() - self.reader_seen < 0.5

    def close(self) -> None:
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


# sock_diag (linux/sock_diag.h, linux/inet_diag.h): one socket looked up by its 4-tuple
_NETLINK_SOCK_DIAG = 4
_SOCK_DIAG_BY_FAMILY = 20
_INET_DIAG_INFO = 2
_NLM_F_REQUEST = 1
_TCPI_BYTES_RECEIVED = 128  # offset of tcpi_bytes_received in struct tcp_info


class PeerReadCounter:
    """How many bytes a loopback TCP peer's application has read from its
    socket: tcp_info bytes_received less the receive queue, through
    sock_diag (about 16 us a query here)."""

    def __init__(self, peer: tuple[str, int], local: tuple[str, int]) -> None:
        self.nl = socket.socket(socket.AF_NETLINK, socket.SOCK_RAW, _NETLINK_SOCK_DIAG)
        sockid = (struct.pack("!HH", peer[1], local[1]) + socket.inet_aton(peer[0]) + bytes(12)
                  + socket.inet_aton(local[0]) + bytes(12) + struct.pack("=I", 0) + b"\xff" * 8)
        req = struct.pack("=BBBBI", socket.AF_INET, socket.IPPROTO_TCP,
                          1 << (_INET_DIAG_INFO - 1), 0, 0xFFFFFFFF) + sockid
        self.msg = struct.pack("=IHHII", 16 + len(req), _SOCK_DIAG_BY_FAMILY, _NLM_F_REQUEST,
                               0, 0) + req

    def read_bytes(self) -> int | None:
        """The peer's bytes read, or None if it cannot be looked up."""
        try:
            self.nl.send(self.msg)
            data = self.nl.recv(8192)
        except OSError:
            return None
        if len(data) < 16 + 72:
            return None
        ln, typ = struct.unpack_from("=IH", data, 0)
        if typ != _SOCK_DIAG_BY_FAMILY:
            return None
        rqueue = struct.unpack_from("=I", data, 16 + 4 + 48 + 4)[0]
        off = 16 + 72
        while off + 4 <= min(ln, len(data)):
            alen, atype = struct.unpack_from("=HH", data, off)
            if alen < 4:
                return None
            if atype == _INET_DIAG_INFO and alen - 4 >= _TCPI_BYTES_RECEIVED + 8:
                received = struct.unpack_from("=Q", data, off + 4 + _TCPI_BYTES_RECEIVED)[0]
                return int(received - rqueue)
            off += (alen + 3) & ~3
        return None

    def close(self) -> None:
        self.nl.close()


class TcpLink:
    """A TCP server for one link client at a time; a second client is
    closed at once while the first is connected."""

    # wall seconds between two sock_diag queries while nothing forces one
    QUERY_INTERVAL_S = 0.002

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
        self.trimmed = 0
        self.host_paced = True
        self.wait_s = 5.0  # a client that reads nothing for this long is gone
        self.sent = 0  # bytes the kernel took for this client
        self.peer_read = 0  # bytes the client has read, as last looked up
        self.progress = 0.0  # wall time of the last read seen (or the connect)
        self.exact = False  # peer_read from sock_diag (else from SIOCOUTQ)
        self._counter: PeerReadCounter | None = None
        self._queried = -1e9

    def accept(self) -> bool:
        """Accepts a waiting client; True if a new one became the link client."""
        try:
            conn, peer = self.server.accept()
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
        self.sent = self.peer_read = 0
        self.progress = time.monotonic()
        self._counter = None
        self.exact = False
        if peer[0].startswith("127."):
            try:
                self._counter = PeerReadCounter(peer, conn.getsockname())
                self.exact = self._counter.read_bytes() is not None
            except OSError:
                self._counter = None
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

    def read(self, max_bytes: int = 65536) -> bytes:
        if self.client is None:
            return b""
        try:
            data = self.client.recv(max_bytes)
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
            self.sent += n

    def refresh(self, force: bool = False) -> None:
        """Looks up how far the client has read (at most every 2 ms unless forced)."""
        if self.client is None or self.peer_read >= self.sent:
            return
        now = time.monotonic()
        if not force and now - self._queried < self.QUERY_INTERVAL_S:
            return
        self._queried = now
        got = self._counter.read_bytes() if self._counter is not None else None
        if got is None:
            self.exact = False
            try:
                outq = int.from_bytes(fcntl.ioctl(self.client.fileno(), termios.TIOCOUTQ,
                                                  b"\0\0\0\0"), "little")
            except OSError:
                return
            got = self.sent - outq
        got = min(got, self.sent)
        if got > self.peer_read:
            self.peer_read = got
            self.progress = now

    def unread(self) -> int:
        """Bytes the board sent that the client has not read (or more)."""
        if self.client is None:
            return 0
        return len(self.pending) + self.sent - self.peer_read

    def present(self) -> bool:
        """A connected client that has read within `wait_s` of wall time (or
        had nothing waiting)."""
        if self.client is None:
            return False
        if self.unread() == 0:
            self.progress = time.monotonic()
            return True
        return time.monotonic() - self.progress < self.wait_s

    def backlogged(self) -> bool:
        return self.client is not None and len(self.pending) > TCP_HIGH_WATER

    def trim(self) -> None:
        """Drops the oldest queued bytes beyond the high-water mark."""
        if len(self.pending) > TCP_HIGH_WATER:
            drop = len(self.pending) - TCP_HIGH_WATER
            del self.pending[:drop]
            self.trimmed += drop

    def reset_line(self, keep: int = 0) -> int:
        """A board reset: drops what waits in the emulator for the client but
        its last `keep` bytes (what the kernel already holds cannot be taken
        back). Returns the bytes dropped."""
        n = max(0, len(self.pending) - keep)
        del self.pending[:n]
        return n

    def drop(self) -> None:
        if self.client is not None:
            with contextlib.suppress(OSError):
                self.client.close()
        if self._counter is not None:
            self._counter.close()
            self._counter = None
        self.client = None
        self.pending.clear()
        self.sent = self.peer_read = 0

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
