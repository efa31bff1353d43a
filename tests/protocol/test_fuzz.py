"""Hypothesis: hostile input never raises, memory stays bounded, counters add up,
the batch decoder agrees with the streaming one, and a valid frame after garbage
is always delivered."""

from __future__ import annotations

from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from protocol_testutil import capture_events, event_json, load_make_vectors
from rotorlink.protocol import (
    COUNTERS,
    DecodeError,
    Encoder,
    Message,
    StreamDecoder,
    decode_log,
    messages,
)

MV = load_make_vectors()
SETTINGS = settings(max_examples=300, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])
ERROR_COUNTERS = ("cobs_errors", "too_short", "oversize", "crc_errors", "wrong_version",
                  "unknown_id", "bad_length")


def _valid_stream(seed: int, n: int) -> bytes:
    enc = Encoder(first_seq=seed % 256)
    out = b""
    for i in range(n):
        k = (seed + i) % 3
        if k == 0:
            out += enc.encode("IMU", t_us=i * seed % 2**32, accel=(i, -i, 0), gyro=(0, 1, -1),
                              temp=seed % 100)
        elif k == 1:
            out += enc.encode("TEXT", severity=6, text=bytes(range(seed % 50)))
        else:
            out += enc.encode("OUTPUTS", t_us=i, pulse_us=[1500] * 8, source=1, armed=0,
                              clamped_mask=0)
    return out


def _nonempty_frames(stream: bytes) -> int:
    """Frames a receiver must judge: non-empty runs ended by a delimiter."""
    return sum(1 for part in stream.split(b"\0")[:-1] if part)


def _check_consistent(stream: bytes, events: list[Message | DecodeError],
                      d: StreamDecoder) -> None:
    c = d.counters()
    assert tuple(c) == COUNTERS
    n_err = sum(1 for e in events if isinstance(e, DecodeError))
    assert c["frames_ok"] == len(events) - n_err
    assert sum(c[k] for k in ERROR_COUNTERS) == n_err
    assert len(events) == _nonempty_frames(stream)
    assert d.buffered <= 247


@SETTINGS
@given(st.binary(max_size=3000), st.lists(st.integers(1, 400), max_size=20))
def test_random_bytes_never_raise_and_counters_add_up(data: bytes, cuts: list[int]) -> None:
    d = StreamDecoder()
    events: list[Message | DecodeError] = []
    i = 0
    for n in cuts:
        events += d.feed(data[i:i + n])
        i += n
    events += d.feed(data[i:])
    _check_consistent(data, events, d)
    cap = decode_log(data)
    assert cap.counters == d.counters()
    assert capture_events(cap) == [event_json(e) for e in events]


@st.composite
def mutated(draw: Any) -> bytes:
    seed = draw(st.integers(0, 10_000))
    s = bytearray(_valid_stream(seed, draw(st.integers(1, 25))))
    for _ in range(draw(st.integers(0, 8))):
        op = draw(st.integers(0, 3))
        p = draw(st.integers(0, len(s)))
        if op == 0 and p < len(s):
            s[p] = draw(st.integers(0, 255))
        elif op == 1:
            del s[p:p + draw(st.integers(1, 40))]
        elif op == 2:
            s[p:p] = draw(st.binary(min_size=1, max_size=60))
        elif p < len(s):
            s[p] ^= 1 << draw(st.integers(0, 7))
    return bytes(s)


@SETTINGS
@given(mutated(), st.integers(1, 64))
def test_mutated_streams_agree_everywhere(stream: bytes, chunk: int) -> None:
    whole = StreamDecoder()
    ev = whole.feed(stream)
    _check_consistent(stream, ev, whole)
    parts = StreamDecoder()
    ev2: list[Message | DecodeError] = []
    for i in range(0, len(stream), chunk):
        ev2 += parts.feed(stream[i:i + chunk])
    assert [event_json(e) for e in ev2] == [event_json(e) for e in ev]
    assert parts.counters() == whole.counters()
    ref_events, ref_counters = MV.judge(stream)
    assert [event_json(e) for e in ev] == ref_events
    assert whole.counters() == ref_counters
    cap = decode_log(stream)
    assert cap.counters == ref_counters
    assert capture_events(cap) == ref_events


@SETTINGS
@given(st.binary(max_size=2000), st.integers(0, 255), st.booleans())
def test_valid_frame_after_garbage_is_delivered(garbage: bytes, seq: int,
                                                delimited: bool) -> None:
    enc = Encoder(first_seq=seq)
    f1 = enc.encode("IMU", t_us=1, accel=(0, 0, 1), gyro=(0, 0, 0), temp=0)
    f2 = enc.encode("IMU", t_us=2, accel=(0, 0, 2), gyro=(0, 0, 0), temp=0)
    d = StreamDecoder()
    if delimited:      # a sender's lone 0x00 ends the garbage: the very next frame arrives
        events = d.feed(garbage + b"\0" + f1)
        assert isinstance(events[-1], messages.IMU) and events[-1].t_us == 1
    else:              # garbage may swallow the frame it lands in, never the next one
        events = d.feed(garbage + f1 + f2)
        assert isinstance(events[-1], messages.IMU) and events[-1].t_us == 2
        assert events[-1].seq == (seq + 1) % 256


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 255), st.integers(5_000, 200_000))
def test_memory_bounded_without_delimiters(byte: int, n: int) -> None:
    d = StreamDecoder()
    for _ in range(4):
        assert d.feed(bytes([byte]) * n) == []
        assert d.buffered <= 247
    ev = d.feed(b"\0" + _valid_stream(3, 1))
    assert [e.kind for e in ev if isinstance(e, DecodeError)] == ["OVERSIZE"]
    assert isinstance(ev[-1], Message)
    assert d.oversize == 1 and d.frames_ok == 1


@st.composite
def crc_valid_stream(draw: Any) -> bytes:
    """Frames that all pass COBS and CRC: known and unknown ids, right and wrong lengths,
    tails, any seq numbers (gaps, repeats, wraps): the decoder's bulk path."""
    out = b""
    seq = draw(st.integers(0, 255))
    for _ in range(draw(st.integers(1, 60))):
        seq = (seq + draw(st.sampled_from([1, 1, 1, 1, 2, 0, 200]))) % 256
        kind = draw(st.integers(0, 9))
        if kind < 6:
            payload = draw(st.binary(min_size=18, max_size=18))
            out += MV.wire(MV.frame(seq, 0x11, payload))
        elif kind == 6:
            out += MV.wire(MV.frame(seq, 0x05, draw(st.binary(min_size=1, max_size=201))))
        elif kind == 7:
            out += MV.wire(MV.frame(seq, draw(st.integers(0, 255)),
                                    draw(st.binary(max_size=40))))
        elif kind == 8:
            out += MV.wire(MV.frame(seq, 0x22, b""))
        else:
            out += MV.wire(MV.frame(seq, 0x14, draw(st.binary(min_size=8, max_size=8))))
    return out


@SETTINGS
@given(crc_valid_stream(), st.integers(1, 5000))
def test_healthy_link_bulk_path_matches_the_reference(stream: bytes, chunk: int) -> None:
    ref_events, ref_counters = MV.judge(stream)
    for size in (len(stream), chunk):
        d = StreamDecoder()
        ev: list[Message | DecodeError] = []
        for i in range(0, len(stream), size):
            ev += d.feed(stream[i:i + size])
        assert [event_json(e) for e in ev] == ref_events
        assert d.counters() == ref_counters
