"""Relays a board's byte stream between the emulator's TCP link and a UDP or
CAN endpoint, for the transports the emulator does not expose itself.

UDP: the bridge listens on a UDP port; the host's first datagram tells it
where to answer; board bytes go out as datagrams of whole frames (split at
the 0x00 delimiters), host datagrams go to the emulator unchanged. CAN: the
bridge is the board's side of the bus (`role=board`, id 0x7A1 out, 0x7A0 in)."""

from __future__ import annotations

import socket
import threading
import time
from urllib.parse import urlsplit

from rotorlink.errors import TransportError
from rotorlink.transport import open_transport

MAX_DATAGRAM_PAYLOAD = 1400


class Bridge:
    def __init__(self, emu_url: str, far: str) -> None:
        self.tcp, self._first = self._connect(emu_url)
        self._stop = threading.Event()
        self.udp: socket.socket | None = None
        self._peer: tuple[str, int] | None = None
        if far == "udp":
            self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.udp.bind(("127.0.0.1", 0))
            self.udp.settimeout(0.05)
            self.url = f"udp://127.0.0.1:{self.udp.getsockname()[1]}"
            self.can = None
        else:
            sep = "&" if "?" in far else "?"
            self.can = open_transport(far + sep + "role=board")
            self.url = far
        self._threads = [
            threading.Thread(target=self._board_to_host, daemon=True),
            threading.Thread(target=self._host_to_board, daemon=True),
        ]
        for t in self._threads:
            t.start()

    @staticmethod
    def _connect(emu_url: str, timeout: float = 10.0) -> tuple[socket.socket, bytes]:
        """Connect to the emulator's link; it refuses (closes) a second client
        while the previous one is still being released, so retry until the
        telemetry it streams arrives."""
        parts = urlsplit(emu_url)
        deadline = time.monotonic() + timeout
        while True:
            tcp = socket.create_connection((parts.hostname, parts.port))
            tcp.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            tcp.settimeout(1.0)
            try:
                first = tcp.recv(65536)
            except TimeoutError:
                first = b""
            if first:
                tcp.settimeout(0.05)
                return tcp, first
            tcp.close()
            if time.monotonic() > deadline:
                raise TimeoutError(f"the emulator at {emu_url} kept refusing the bridge")
            time.sleep(0.1)

    def _board_to_host(self) -> None:
        pending = b""
        first, self._first = self._first, b""
        if self.can is not None and first:
            self.can.write(first)
        while not self._stop.is_set():
            try:
                data = self.tcp.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            if not data:
                return
            if self.can is not None:
                try:
                    self.can.write(data)
                except TransportError:
                    return
                continue
            pending += data
            cut = pending.rfind(b"\x00") + 1
            if cut == 0 or self._peer is None or self.udp is None:
                pending = pending[cut:] if self._peer is None else pending
                continue
            frames, pending = pending[:cut], pending[cut:]
            while frames:
                end = frames.rfind(b"\x00", 0, MAX_DATAGRAM_PAYLOAD) + 1
                if end == 0:
                    end = frames.find(b"\x00") + 1
                self.udp.sendto(frames[:end], self._peer)
                frames = frames[end:]

    def _host_to_board(self) -> None:
        while not self._stop.is_set():
            try:
                if self.can is not None:
                    data = self.can.read()
                else:
                    assert self.udp is not None
                    try:
                        data, addr = self.udp.recvfrom(65536)
                    except TimeoutError:
                        continue
                    self._peer = addr
                if data:
                    self.tcp.sendall(data)
            except (OSError, TransportError):
                return

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=1.0)
        self.tcp.close()
        if self.udp is not None:
            self.udp.close()
        if self.can is not None:
            self.can.close()

    def __enter__(self) -> Bridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

