"""A real link client for the emulator's end-to-end tests: the protocol
through rotorlink.protocol on the emulator's pty or TCP socket (no
emulator internals). A uniquely named module, so suites that each have a
conftest.py do not shadow each other."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import serial
from rotorlink.protocol import (
    CATALOGUE_HASH,
    PROTOCOL_VERSION,
    DecodeError,
    Encoder,
    Message,
    StreamDecoder,
)

ARM_MAGIC = 0x214D5241
REBOOT_MAGIC = 0x544F4F42


class Link:
    """A protocol client on a pyserial URL or device path."""

    def __init__(self, url: str) -> None:
        self.port = serial.serial_for_url(url, timeout=0, baudrate=921600)  # non-blocking
        self.enc = Encoder()
        self.dec = StreamDecoder()
        self.errors: list[DecodeError] = []
        self.backlog: list[Message] = []

    def close(self) -> None:
        self.port.close()

    def send(self, name: str, **fields: Any) -> int:
        seq = self.enc.seq if hasattr(self.enc, "seq") else None
        data = self.enc.encode(name, **fields)
        self.port.write(data)
        self.port.flush()
        return int(seq) if seq is not None else -1

    def poll(self) -> list[Message]:
        out: list[Message] = []
        data = self.port.read(65536)
        if not data:
            time.sleep(0.001)
        for m in self.dec.feed(data):
            if isinstance(m, DecodeError):
                self.errors.append(m)
            else:
                out.append(m)
        return out

    def messages(self, duration_s: float) -> list[Message]:
        end = time.monotonic() + duration_s
        out = list(self.backlog)
        self.backlog.clear()
        while time.monotonic() < end:
            out += self.poll()
        return out

    def wait_for(self, name: str, pred: Callable[[Message], bool] = lambda m: True,
                 timeout: float = 10.0) -> Message:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msgs = self.backlog + self.poll()
            self.backlog = []
            for i, m in enumerate(msgs):
                if m.name == name and pred(m):
                    self.backlog = msgs[i + 1:]
                    return m
        raise AssertionError(f"no {name} within {timeout} s")

    def command(self, name: str, timeout: float = 10.0, **fields: Any) -> Message:
        """Sends a command; returns its ACK or NACK."""
        from rotorlink.protocol import message_spec

        msg_id = message_spec(name).msg_id
        self.send(name, **fields)
        return self.wait_for_any(("ACK", "NACK"), lambda m: m.msg_id_ == msg_id, timeout)

    def wait_for_any(self, names: tuple[str, ...], pred: Callable[[Message], bool],
                     timeout: float) -> Message:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msgs = self.backlog + self.poll()
            self.backlog = []
            for i, m in enumerate(msgs):
                if m.name in names and pred(m):
                    self.backlog = msgs[i + 1:]
                    return m
        raise AssertionError(f"none of {names} within {timeout} s")

    def hello(self) -> Message:
        self.port.write(b"\0")
        self.send("HELLO_REQ", proto_version=PROTOCOL_VERSION, catalogue_hash=CATALOGUE_HASH)
        return self.wait_for("HELLO", lambda m: m.session_open == 1)

    def outputs(self, pulses: list[int], mask: int = 0xFF) -> None:
        self.send("SET_OUTPUTS", mask=mask, pulse_us=tuple(pulses))
