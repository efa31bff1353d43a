"""The viewer's UDP listener: binds [ADDR:]PORT, feeds every datagram into
a ViewState from a background thread. It never sends anything."""

from __future__ import annotations

import socket
import threading
import time

from rotorlink.forward.dest import split_host_port
from rotorlink.forward.errors import BadDestination
from rotorlink.view.state import ViewState

RCVBUF = 4 << 20


def parse_listen(text: str) -> tuple[str, int]:
    """`[ADDR:]PORT`; a bare PORT listens on every interface (0.0.0.0)."""
    return split_host_port(text, "--listen", default_host="0.0.0.0")


class Listener:
    """A bound UDP socket and its receive thread."""

    def __init__(self, address: tuple[str, int], state: ViewState | None = None) -> None:
        self.state = state if state is not None else ViewState()
        host, port = address
        try:
            infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM,
                                       flags=socket.AI_PASSIVE)
        except socket.gaierror as exc:
            raise BadDestination(f"cannot resolve {host!r} for --listen: {exc.strerror}") from None
        family, _, _, _, addr = infos[0]
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
            self.sock.bind(addr)
        except OSError as exc:
            self.sock.close()
            raise BadDestination(f"cannot listen on {host}:{port}: {exc.strerror}") from None
        self.sock.settimeout(0.2)
        self.address: tuple[str, int] = self.sock.getsockname()[:2]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="rotorlink-view", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        feed = self.state.feed
        while not self._stop.is_set():
            try:
                data, peer = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            feed(data, time.monotonic(), f"{peer[0]}:{peer[1]}")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.sock.close()

    def __enter__(self) -> Listener:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
