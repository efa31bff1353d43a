"""What SPEC.md says the board does in the cases an independent client found
unsaid, checked against the emulated board (the real firmware) over a raw TCP
socket with nothing but frames: no rotorlink.Board, so the test is what a
client written from the spec sees. Times are board times (STATUS.uptime_ms),
never wall deadlines; a wall limit only turns a silent link into a failure."""

from __future__ import annotations

import socket
import time
import zlib
from collections.abc import Iterator
from typing import Any

import cobs.cobs as cobs
import pytest
from rotorlink import sim
from rotorlink.protocol import Encoder, StreamDecoder
from rotorlink.protocol.catalogue import (
    CATALOGUE_HASH,
    ENUMS,
    PROTOCOL_VERSION,
    message_spec,
)
from rotorlink.protocol.codec import DecodeError
from rotorlink.protocol.message import Message

NACK = ENUMS["nack_error"]
REFUSE = ENUMS["refuse_reason"]
ARM_MAGIC = 0x214D5241
SILENT_LINK_S = 60.0  # wall seconds with no reply at all: the link is dead, not slow


class RawClient:
    """A socket, an encoder with its own seq, a decoder; replies matched by seq."""

    def __init__(self, url: str) -> None:
        host, port = url.removeprefix("socket://").rsplit(":", 1)
        self.sock = socket.create_connection((host, int(port)))
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.settimeout(0.2)
        self.seq = 0
        self.dec = StreamDecoder()
        self.status: Message | None = None
        self.seen: list[Message] = []
        self.sock.sendall(b"\x00")

    def close(self) -> None:
        self.sock.close()

    def messages(self) -> Iterator[Message]:
        last_data = time.monotonic()
        while True:
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                data = b""
            if data:
                last_data = time.monotonic()
            elif time.monotonic() - last_data > SILENT_LINK_S:
                raise AssertionError("the board sent nothing for a minute")
            for ev in self.dec.feed(data):
                if isinstance(ev, DecodeError):
                    continue
                if ev.name == "STATUS":
                    self.status = ev
                self.seen.append(ev)
                yield ev

    def next_seq(self) -> int:
        seq, self.seq = self.seq, (self.seq + 1) & 0xFF
        return seq

    def send(self, name: str, seq: int | None = None, **fields: Any) -> int:
        """Send one frame; with `seq`, that sequence number again (a repeat)."""
        if seq is None:
            seq = self.next_seq()
        self.sock.sendall(Encoder.encode_frame(name, seq, **fields))
        return seq

    def reply(self, seq: int, msg_id: int) -> Message:
        for m in self.messages():
            if m.name in ("ACK", "NACK") and m.field("seq") == seq \
                    and m.field("msg_id") == msg_id:
                return m
        raise AssertionError("unreachable")

    def command(self, name: str, **fields: Any) -> Message:
        seq = self.send(name, **fields)
        return self.reply(seq, _id(name))

    def hello(self, catalogue_hash: int = CATALOGUE_HASH) -> Message:
        self.send("HELLO_REQ", proto_version=PROTOCOL_VERSION, catalogue_hash=catalogue_hash)
        for m in self.messages():
            if m.name == "HELLO" and m.field("catalogue_hash") == CATALOGUE_HASH \
                    and len(self.seen) > 1:
                return m
        raise AssertionError("unreachable")

    def next_status(self) -> Message:
        for m in self.messages():
            if m.name == "STATUS":
                return m
        raise AssertionError("unreachable")

    def run_board_ms(self, ms: int, keep_alive: bool = False) -> Message:
        """Read until STATUS shows `ms` more of board time; with keep_alive, stream
        SET_OUTPUTS (mask 0) meanwhile so the link-loss clock never runs."""
        t0 = self.next_status().field("uptime_ms")
        while True:
            if keep_alive:
                self.send("SET_OUTPUTS", mask=0, pulse_us=[0] * 8)
            st = self.next_status()
            if st.field("uptime_ms") - t0 >= ms:
                return st


def _id(name: str) -> int:
    return message_spec(name).msg_id


def _ack(m: Message) -> bool:
    return m.name == "ACK"


def _nack(m: Message, error: str, detail: int) -> bool:
    return m.name == "NACK" and m.field("error") == NACK[error] and m.field("detail") == detail


@pytest.fixture
def board() -> Iterator[RawClient]:
    with sim.launch(rig="still", seed=3, speed="max") as emu:
        c = RawClient(emu.url)
        try:
            assert c.hello().field("session_open") == 1
            while not c.next_status().field("sensors_healthy") & 1:  # the IMU, ARM needs it
                pass
            c.send("TIMESYNC_REQ", host_time_ns=1)  # a frame just before: the link is live
            yield c
        finally:
            c.close()


def _raw_frame(seq: int, msg_id: int, payload: bytes) -> bytes:
    """A frame built from SPEC.md 1 alone: CRC over the implicit version byte, COBS, 0x00."""
    body = bytes([seq, msg_id]) + payload
    crc = zlib.crc32(body, zlib.crc32(bytes([PROTOCOL_VERSION])))
    return cobs.encode(body + crc.to_bytes(4, "little")) + b"\x00"


def test_a_board_to_host_id_from_the_host_is_unsupported(board: RawClient) -> None:
    for name in ("STATUS", "HELLO", "ACK", "IMU"):
        spec = message_spec(name)
        seq = board.next_seq()
        board.sock.sendall(_raw_frame(seq, spec.msg_id, bytes(spec.fixed_size)))
        assert _nack(board.reply(seq, spec.msg_id), "UNSUPPORTED", 0), name


def test_nack_detail_names_the_field_for_out_of_range(board: RawClient) -> None:
    cases = [
        ("CONFIG_FAILSAFE", {"hold_ms": 5, "failsafe_ms": 300}, 0),
        ("CONFIG_FAILSAFE", {"hold_ms": 200, "failsafe_ms": 200}, 1),
        ("CONFIG_STREAMS", {"msg_id": 0x30, "rate_hz": 10}, 0),
        ("CONFIG_STREAMS", {"msg_id": 0x11, "rate_hz": 1001}, 1),
        ("TARE", {"mask": 0, "samples": 8}, 0),
        ("TARE", {"mask": 1, "samples": 0}, 1),
        ("CONFIG_RPM", {"channel": 2, "pulses_per_rev": 2}, 0),
        ("CONFIG_RPM", {"channel": 0, "pulses_per_rev": 0}, 1),
        ("CONFIG_OUTPUT_RATE", {"group": 0, "rate_hz": 491}, 1),
    ]
    for name, fields, detail in cases:
        assert _nack(board.command(name, **fields), "OUT_OF_RANGE", detail), (name, fields)
    # errors that name no field carry detail 0
    assert _nack(board.command("ARM", magic=1), "BAD_MAGIC", 0)
    assert _nack(board.command("REBOOT", mode=0, magic=1), "BAD_MAGIC", 1)


def test_arm_right_after_the_handshake_and_a_repeated_seq_runs_twice(board: RawClient) -> None:
    # no host frame for 200 ms of board time (> hold_ms): the ARM alone is no live link
    board.run_board_ms(200)
    assert _nack(board.command("ARM", magic=ARM_MAGIC), "REFUSED_SAFETY",
                 REFUSE["LINK_UNHEALTHY"])
    # that refused ARM is itself a valid frame: a second ARM right after it is accepted,
    # with no SET_OUTPUTS ever sent (every motor counts as at its disarmed value)
    assert _ack(board.command("ARM", magic=ARM_MAGIC))
    assert board.next_status().field("arm_state") == ENUMS["arm_state"]["ARMED"]
    # the same frame (same seq) twice: both are executed and both answered
    seq = board.send("DISARM")
    board.send("DISARM", seq=seq)
    replies = 0
    for m in board.messages():
        if m.name == "ACK" and m.field("seq") == seq and m.field("msg_id") == _id("DISARM"):
            replies += 1
            if replies == 2:
                break
    st = board.next_status()
    assert st.field("arm_state") == ENUMS["arm_state"]["DISARMED"]
    assert st.field("seq_gaps") >= 255  # the repeat counted as a wrap-around gap (SPEC 2)


def test_arm_needs_the_last_host_value_at_disarmed_even_after_a_disarm(board: RawClient) -> None:
    board.send("SET_OUTPUTS", mask=0, pulse_us=[0] * 8)
    assert _ack(board.command("ARM", magic=ARM_MAGIC))
    board.send("SET_OUTPUTS", mask=0b11, pulse_us=[1300, 1300] + [1500] * 6)
    assert _ack(board.command("DISARM"))
    board.send("SET_OUTPUTS", mask=0, pulse_us=[0] * 8)  # sets nothing: still 1300
    assert _nack(board.command("ARM", magic=ARM_MAGIC), "REFUSED_SAFETY",
                 REFUSE["MOTORS_NOT_DISARMED_VALUE"])
    board.send("SET_OUTPUTS", mask=0b01, pulse_us=[1000] + [1500] * 7)  # one motor only
    assert _nack(board.command("ARM", magic=ARM_MAGIC), "REFUSED_SAFETY",
                 REFUSE["MOTORS_NOT_DISARMED_VALUE"])
    board.send("SET_OUTPUTS", mask=0b11, pulse_us=[1000, 1000] + [1500] * 6)
    assert _ack(board.command("ARM", magic=ARM_MAGIC))


def test_outputs_rejected_counts_channel_values_not_frames(board: RawClient) -> None:
    before = board.next_status().field("outputs_rejected")
    for _ in range(5):  # disarmed: both motor values of each frame are ignored
        board.send("SET_OUTPUTS", mask=0b11, pulse_us=[1200, 1200] + [1500] * 6)
    assert _ack(board.command("CONFIG_STREAMS", msg_id=0x10, rate_hz=10))  # a barrier
    after = board.next_status().field("outputs_rejected")
    assert after - before == 10


def test_a_wrong_hash_closes_an_open_session_and_an_armed_board_fails_safe(
        board: RawClient) -> None:
    board.send("SET_OUTPUTS", mask=0, pulse_us=[0] * 8)
    assert _ack(board.command("ARM", magic=ARM_MAGIC))
    board.send("HELLO_REQ", proto_version=PROTOCOL_VERSION, catalogue_hash=CATALOGUE_HASH ^ 1)
    hello = next(m for m in board.messages() if m.name == "HELLO")
    assert hello.field("session_open") == 0
    assert _nack(board.command("CONFIG_STREAMS", msg_id=0x10, rate_hz=10), "NO_SESSION", 0)
    # SET_OUTPUTS no longer feeds the link-loss clock: hold, then failsafe and disarm,
    # within failsafe_ms (300 ms default) of board time and a STATUS period
    st = board.run_board_ms(450, keep_alive=True)
    assert st.field("arm_state") == ENUMS["arm_state"]["DISARMED"]
    assert st.field("failsafe_events") >= 1
    assert _ack(board.command("DISARM"))  # still accepted without a session
