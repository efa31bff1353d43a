"""`--forward HOST:PORT` on the long-running commands: the same forwarder
code runs inside `monitor`, `log` and `bench`, so one process owns the
serial port and still feeds a second PC."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest
from rotorlink.protocol import StreamDecoder
from rotorlink.protocol.message import Message

CLI = [sys.executable, "-m", "rotorlink.cli"]


def _listener() -> tuple[socket.socket, int]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.2)
    return s, s.getsockname()[1]


def _collect(sock: socket.socket, proc: subprocess.Popen[str]) -> list[Message]:
    dec = StreamDecoder()
    msgs: list[Message] = []
    while True:
        try:
            data = sock.recv(65536)
        except TimeoutError:
            if proc.poll() is not None:
                return msgs
            continue
        msgs += [m for m in dec.feed(data) if isinstance(m, Message)]


@pytest.mark.parametrize("command", ["monitor", "log"])
def test_long_running_commands_forward_their_own_link(command: str, tmp_path: Path) -> None:
    sock, port = _listener()
    extra = ["-o", str(tmp_path / "run.rlog")] if command == "log" else []
    proc = subprocess.Popen(
        [*CLI, command, "--sim", "still", "--duration", "3", *extra,
         "--forward", f"127.0.0.1:{port}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        msgs = _collect(sock, proc)
        _out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        sock.close()
    assert proc.returncode == 0, err
    names = {m.name for m in msgs}
    assert {"IMU", "STATUS"} <= names, names
    assert sum(m.name == "IMU" for m in msgs) > 500  # about 1 kHz for the run
