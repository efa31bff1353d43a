"""The Board's receive path (rotorlink.rx.Receiver): its fast path for
healthy reads and its fallback to the StreamDecoder give, read by read,
exactly what the StreamDecoder gives for the whole stream: the same
messages, the same rejected frames, the same counters; and the batches'
bytes are the stream itself."""

from __future__ import annotations

import random
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rotorlink.protocol import codec
from rotorlink.protocol.catalogue import MESSAGES
from rotorlink.protocol.codec import DecodeError, Encoder, StreamDecoder
from rotorlink.protocol.message import Message
from rotorlink.rx import Receiver, RxBatch

SETTINGS = settings(max_examples=300, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])
SPECIAL = [MESSAGES[n].msg_id for n in ("ACK", "STATUS", "TEXT")]


def _stream(seed: int, n: int, drop_every: int, kinds: tuple[int, ...] = (0, 1, 2, 3, 4)) -> bytes:
    """Mixed telemetry; every drop_every-th frame is lost (a seq gap), and
    the seq wraps."""
    rnd = random.Random(seed)
    enc = Encoder(first_seq=seed % 256)
    out = []
    for i in range(n):
        k = rnd.choice(kinds)
        if k == 0:
            f = enc.encode("IMU", t_us=(i * 1000 + seed) % 2**32, accel=(i % 300, -1, 0),
                           gyro=(0, 1, -1), temp=seed % 100)
        elif k == 1:
            f = enc.encode("TEXT", severity=6, text=bytes(range(rnd.randrange(40))))
        elif k == 2:
            f = enc.encode("ACK", msg_id=0x20, seq=i % 256)
        elif k == 3:
            f = enc.encode("RANGE", t_us=i, distance=i % 60000, quality=50, status=0)
        else:
            f = enc.encode("OUTPUTS", t_us=i, pulse_us=[1500] * 8, source=1, armed=0,
                           clamped_mask=0)
        if drop_every and i % drop_every == drop_every - 1:
            continue
        out.append(f)
    return b"".join(out)


@st.composite
def streams(draw: Any) -> bytes:
    s = bytearray(_stream(draw(st.integers(0, 10_000)), draw(st.integers(1, 300)),
                          draw(st.sampled_from([0, 0, 2, 7]))))
    for _ in range(draw(st.integers(0, 4))):
        op = draw(st.integers(0, 2))
        p = draw(st.integers(0, len(s)))
        if op == 0 and p < len(s):
            s[p] ^= 1 << draw(st.integers(0, 7))
        elif op == 1:
            del s[p:p + draw(st.integers(1, 40))]
        else:
            s[p:p] = draw(st.binary(min_size=1, max_size=300))
    return bytes(s)


def _key(e: Message | DecodeError) -> Any:
    if isinstance(e, DecodeError):
        return ("error", e.kind, e.data)
    return ("msg", tuple(e))


def _run(stream: bytes, cuts: list[int]) -> tuple[Receiver, list[RxBatch], list[Message]]:
    specials: list[Message] = []
    rx = Receiver(True, SPECIAL, lambda m, t: specials.append(m), lambda t: None)
    batches: list[RxBatch] = []
    rx.batch_taps = [batches.append]
    i = 0
    for n in [*cuts, len(stream)]:
        if i < len(stream):
            rx.feed(stream[i:i + n], i)
        i += n
    return rx, batches, specials


@SETTINGS
@given(streams(), st.lists(st.integers(1, 3000), max_size=30))
def test_reads_decode_exactly_as_the_whole_stream(stream: bytes, cuts: list[int]) -> None:
    ref = StreamDecoder()
    events = ref.feed(stream)
    rx, batches, specials = _run(stream, cuts)
    got: list[Message | DecodeError] = []
    for b in batches:
        # a batch holds its messages and its errors separately; their order
        # within one read is the stream order of each kind
        got += b.messages
        got += b.errors
    want_msgs = [e for e in events if not isinstance(e, DecodeError)]
    want_errs = [e for e in events if isinstance(e, DecodeError)]
    assert [tuple(m) for b in batches for m in b.messages] == [tuple(m) for m in want_msgs]
    assert [_key(e) for b in batches for e in b.errors] == [_key(e) for e in want_errs]
    c = rx.counters
    assert c.frames_ok == ref.frames_ok == len(want_msgs)
    assert c.seq_gaps == ref.seq_gaps
    assert sum(c.decode_errors.values()) == len(want_errs)
    assert sum(c.by_message.values()) == len(want_msgs)
    assert [tuple(m) for m in specials] == [tuple(m) for m in want_msgs
                                            if m.msg_id in SPECIAL]
    # the batches' bytes are the stream up to its last delimiter
    assert b"".join(b.data for b in batches) == stream[:stream.rfind(0) + 1] or \
        max(map(len, stream.split(b"\0"))) >= 4096


def test_a_healthy_stream_takes_the_fast_path_and_builds_nothing_unasked(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # the Python path (where the C helper is built it decodes every message on the
    # way in instead; test_rx_paths.py checks both paths give the same)
    monkeypatch.setattr(codec, "_fast_feed", None)
    monkeypatch.setattr(StreamDecoder, "feed", StreamDecoder._feed_py)
    # telemetry without TEXT (a bytes tail, rare on a real link: judged per frame)
    stream = _stream(3, 2000, 0, kinds=(0, 2, 3, 4))
    rx = Receiver(True, (), lambda m, t: None, lambda t: None)
    batches: list[RxBatch] = []
    rx.batch_taps = [batches.append]
    for i in range(0, len(stream), 500):
        rx.feed(stream[i:i + 500], 0)
    assert all(b._messages is None and b._raws is not None for b in batches)
    assert rx.counters.frames_ok == 2000 and rx.counters.seq_gaps == 0
    assert sum(len(b) for b in batches) == 2000
    first = batches[0].messages  # built when asked, and then kept
    assert batches[0].messages is first and len(first) == len(batches[0])


def test_seq_gaps_over_wraps_are_counted_as_the_decoder_counts_them() -> None:
    enc = Encoder(first_seq=250)
    frames = [enc.encode("RANGE", t_us=i, distance=i, quality=1, status=0) for i in range(600)]
    kept = [f for i, f in enumerate(frames) if i % 3 and i not in (10, 11, 12, 13)]
    stream = b"".join(kept)
    ref = StreamDecoder()
    ref.feed(stream)
    for chunk in (7, 64, 1000, len(stream)):
        rx = Receiver(True, (), lambda m, t: None, lambda t: None)
        for i in range(0, len(stream), chunk):
            rx.feed(stream[i:i + chunk], 0)
        # frame 0 was lost before anything arrived: nothing to count it against
        assert rx.counters.seq_gaps == ref.seq_gaps == 600 - len(kept) - 1
