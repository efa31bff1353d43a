"""A scripted board peer on a real pty, for the failure modes the emulator
cannot show on purpose: a board of another catalogue, a port nobody answers,
a port that answers garbage, a board that NACKs or never ACKs.

It speaks the real protocol through rotorlink.protocol's codec; it is not an
emulator (no telemetry, no safety logic): only what each test scripts."""

from __future__ import annotations

import contextlib
import os
import threading
import time
import tty
from collections.abc import Callable

from rotorlink.protocol.catalogue import CATALOGUE_HASH, PROTOCOL_VERSION, message_spec
from rotorlink.protocol.codec import DecodeError, Encoder, StreamDecoder
from rotorlink.protocol.message import Message

Responder = Callable[["PtyPeer", Message], None]


def hello_fields(catalogue_hash: int, version: int, session_open: int) -> dict[str, int]:
    return {
        "proto_version": version,
        "catalogue_hash": catalogue_hash,
        "session_open": session_open,
        "fw_major": 1,
        "fw_minor": 2,
        "fw_patch": 3,
        "build_id": 0xDEADBEEF,
        "board_id": 0x0405,
        "board_serial": 42,
        "platform": 1,
        "capabilities": 0b1,
        "image_state": 1,
        "reset_cause": 0,
    }


class PtyPeer:
    """The master side of a pty; `path` is what the host opens."""

    def __init__(
        self,
        *,
        answer: bool = True,
        catalogue_hash: int = CATALOGUE_HASH,
        version: int = PROTOCOL_VERSION,
        garbage: bytes = b"",
        nack: dict[str, tuple[int, int]] | None = None,
        ignore: frozenset[str] = frozenset(),
        clock_rate: float = 1.0,
        drop_timesync: int = 0,
        fd: int | None = None,
    ) -> None:
        if fd is None:
            self.master, self.slave = os.openpty()
            tty.setraw(self.master)
            tty.setraw(self.slave)
            self.path = os.ttyname(self.slave)
        else:  # any byte stream: a connected socket's fd (the host side opened it)
            self.master = fd
            self.slave = os.dup(fd)
            self.path = ""
        self.answer = answer
        self.catalogue_hash = catalogue_hash
        self.version = version
        self.garbage = garbage
        self.nack = nack or {}
        self.ignore = ignore
        self.clock_rate = clock_rate
        self.drop_timesync = drop_timesync  # leave this many TIMESYNC_REQ unanswered
        self.write_lock = threading.Lock()
        self.received: list[Message] = []
        self.errors: list[DecodeError] = []
        self.encoder = Encoder(first_seq=200)
        self.decoder = StreamDecoder()
        self._t0 = time.monotonic_ns()
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def board_us(self) -> int:
        elapsed_us = (time.monotonic_ns() - self._t0) / 1000 * self.clock_rate
        return round(elapsed_us) + 5_000_000_000

    def send(self, name: str, **fields: object) -> None:
        with self.write_lock:  # a flood thread may write too: whole frames only
            data = self.encoder.encode(name, **fields)
            while data:
                data = data[os.write(self.master, data):]

    def write_raw(self, data: bytes) -> None:
        """Whole encoded frames, written between the peer's own replies."""
        with self.write_lock:
            while data:
                data = data[os.write(self.master, data):]

    def _run(self) -> None:
        import select

        while not self._stop:
            r, _, _ = select.select([self.master], [], [], 0.05)
            if not r:
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            for ev in self.decoder.feed(data):
                if isinstance(ev, DecodeError):
                    self.errors.append(ev)
                    continue
                self.received.append(ev)
                if self.garbage:
                    self.write_raw(self.garbage)
                if self.answer and ev.name not in self.ignore:
                    self._respond(ev)

    def _respond(self, msg: Message) -> None:
        name = msg.name
        if name == "HELLO_REQ":
            d = msg.to_dict()
            match = (d["proto_version"], d["catalogue_hash"]) == (self.version, self.catalogue_hash)
            self.send("HELLO", **hello_fields(self.catalogue_hash, self.version, int(match)))
        elif name == "TIMESYNC_REQ":
            if self.drop_timesync > 0:
                self.drop_timesync -= 1
                return
            self.send(
                "TIMESYNC", host_time_ns=msg.field("host_time_ns"), board_time_us=self.board_us()
            )
        elif message_spec(name).reply == "ACK":
            if name in self.nack:
                error, detail = self.nack[name]
                self.send("NACK", msg_id=msg.msg_id, seq=msg.seq, error=error, detail=detail)
            else:
                self.send("ACK", msg_id=msg.msg_id, seq=msg.seq)

    def close(self) -> None:
        """Close both ends: the host sees the device vanish."""
        self._stop = True
        self._thread.join(timeout=1.0)
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self) -> PtyPeer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
