"""Helpers of the forwarder tests: real UDP listeners that record every
datagram in a thread, free ports, and the CLI in a subprocess."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence

CLI = [sys.executable, "-m", "rotorlink.cli"]


class UdpListener:
    """A bound UDP socket; a thread appends (t_monotonic, datagram, peer)."""

    def __init__(self, port: int = 0, host: str = "127.0.0.1") -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind((host, port))
        self.sock.settimeout(0.1)
        self.port: int = self.sock.getsockname()[1]
        self.addr = f"{host}:{self.port}"
        self.received: list[tuple[float, bytes, tuple[str, int]]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                data, peer = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            self.received.append((time.monotonic(), data, peer))

    @property
    def datagrams(self) -> list[bytes]:
        return [d for _, d, _ in self.received]

    def wait_for(self, n: int, timeout: float = 10.0) -> None:
        end = time.monotonic() + timeout
        while len(self.received) < n and time.monotonic() < end:
            time.sleep(0.02)

    def send_to(self, addr: tuple[str, int], data: bytes) -> None:
        self.sock.sendto(data, addr)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.sock.close()


GUARD_S = 60.0
"""How long a test waits for something that must happen before it calls it a
hang. Not a speed requirement: a loaded machine only makes the wait longer,
and no assertion depends on how long it took."""


def wait_until(cond: Callable[[], bool], what: str, guard_s: float = GUARD_S) -> None:
    """Poll `cond` until it holds; fail naming `what` only if it never does."""
    end = time.monotonic() + guard_s
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"{what}: not seen within {guard_s:.0f} s (a hang)")
        time.sleep(0.01)


def free_udp_port() -> int:
    """A UDP port nobody listens on (bound, then closed)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port: int = s.getsockname()[1]
    s.close()
    return port


def run_cli(args: Sequence[str], timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    """`rotorlink ARGS` in a subprocess: exit code, stdout, stderr."""
    return subprocess.run(
        [*CLI, *args], capture_output=True, text=True, timeout=timeout,
        stdin=subprocess.DEVNULL, env={**os.environ, "COLUMNS": "200"},
    )


def start_cli(args: Sequence[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        stdin=subprocess.DEVNULL,
    )
