"""A serial line's timing in front of the emulator's TCP link.

The emulator moves link bytes as fast as the host sends them; a flashing
benchmark needs the timing of the real USART instead. ``PacedLine`` is a TCP
proxy that delivers every chunk, in each direction, no earlier than a UART
at ``baud`` with ``bits_per_byte`` (11 for the ROM bootloader's 8E1) would
have finished sending its last byte::

    from rotorlink.sim.bootloader_line import PacedLine
    with PacedLine("socket://127.0.0.1:40123", baud=115200) as line:
        flash_image("fw.elf", line.url)

Chunks are forwarded whole (store and forward), which is how the receiving
side of AN3155 sees them anyway: the ROM acts on a command once its last
byte is in.

``baud`` may be a callable, asked for every chunk: the board's USART1 runs
the protocol at 921600 and the ROM bootloader at the rate it autobauded to,
so a benchmark can follow the emulator's mode (``truth()["mode"]``).

``LinkProxy`` is what every such line shares (the flasher's tests build
lines that cut or lose bytes on it): a loopback listener whose clients each
get their own connection to the emulator's link.
"""

from __future__ import annotations

import abc
import contextlib
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Self


class LinkProxy(abc.ABC):
    """A TCP proxy in front of the emulator's link (``socket://host:port``).
    ``url`` is the client side, a free loopback port; every client it accepts
    gets its own connection to the link, both sockets blocking and with
    TCP_NODELAY (a line forwards each chunk as it comes, never held back for
    an ACK), and ``_relay(client, board)`` moves the bytes between them.
    ``start()`` or ``with`` starts accepting; ``close()`` stops."""

    thread_name = "link-proxy"

    def __init__(self, upstream: str) -> None:
        host, port = upstream.removeprefix("socket://").rsplit(":", 1)
        self._upstream = (host, int(port))
        self._server = socket.create_server(("127.0.0.1", 0))
        self._server.settimeout(0.1)  # so the accept loop sees close() soon
        self.url = f"socket://127.0.0.1:{self._server.getsockname()[1]}"
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._accept, name=self.thread_name, daemon=True)

    def start(self) -> Self:
        self._thread.start()
        return self

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._stop.set()
        self._server.close()
        if self._thread.is_alive():
            self._thread.join(2)

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self._server.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            try:
                board = socket.create_connection(self._upstream, timeout=5)
            except OSError:  # the link is gone: the client sees its line close
                client.close()
                continue
            board.settimeout(None)  # the timeout was for the connect only
            for s in (client, board):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._relay(client, board)

    @abc.abstractmethod
    def _relay(self, client: socket.socket, board: socket.socket) -> None:
        """Start what moves the bytes of one connection (threads: the accept
        loop must go on); each subclass says how."""


def shut_down(*socks: socket.socket) -> None:
    """Shut both directions of each socket: a relay thread blocked reading
    it wakes up (with an empty read) and ends."""
    for s in socks:
        with contextlib.suppress(OSError):
            s.shutdown(socket.SHUT_RDWR)


class PacedLine(LinkProxy):
    """A TCP proxy pacing both directions at ``baud``; ``url`` is the client side."""

    thread_name = "paced-line"

    def __init__(
        self, upstream: str, baud: int | Callable[[], int], bits_per_byte: int = 11
    ) -> None:
        if isinstance(baud, int) and baud <= 0:
            raise ValueError(f"baud must be > 0, got {baud}")
        super().__init__(upstream)
        self._baud = baud
        self.bits_per_byte = bits_per_byte
        self.bytes = [0, 0]  # host to board, board to host

    def _relay(self, client: socket.socket, board: socket.socket) -> None:
        for src, dst, d in ((client, board, 0), (board, client, 1)):
            threading.Thread(target=self._pump, args=(src, dst, d), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket, direction: int) -> None:
        # The reader stamps each chunk when it arrives and works out, at the
        # baud in force then, when the simulated UART finishes it; a writer
        # delivers at that time. Bytes the board sent at 921600 before a
        # reboot into the ROM therefore stay 921600 bytes, however long they
        # wait behind others (paced at the ROM's rate they trickled in for
        # seconds, as no real line would deliver them).
        queue: deque[tuple[float, bytes] | None] = deque()
        ready = threading.Condition()
        writer = threading.Thread(target=self._deliver, args=(queue, ready, dst, direction),
                                  name="paced-line-out", daemon=True)
        writer.start()
        line_free = 0.0  # when the simulated UART finishes its current byte
        try:
            while True:
                data = src.recv(4096)
                if not data:
                    break
                baud = self._baud() if callable(self._baud) else self._baud
                line_free = max(time.monotonic(), line_free) + len(data) * self.bits_per_byte / baud
                with ready:
                    queue.append((line_free, data))
                    ready.notify()
        except OSError:
            pass
        finally:
            with ready:
                queue.append(None)
                ready.notify()
            writer.join()
            shut_down(src, dst)
            for s in (src, dst):
                with contextlib.suppress(OSError):
                    s.close()

    def _deliver(self, queue: deque[tuple[float, bytes] | None], ready: threading.Condition,
                 dst: socket.socket, direction: int) -> None:
        while True:
            with ready:
                while not queue:
                    ready.wait()
                item = queue.popleft()
            if item is None:
                return
            due, data = item
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            try:
                dst.sendall(data)
            except OSError:
                with ready:  # the other side is gone: drop the rest
                    queue.clear()
                return
            self.bytes[direction] += len(data)
