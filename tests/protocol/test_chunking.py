"""The streaming decoder reports the same events and counters at every read size.

Small reads take their own paths (a read without a delimiter only extends the
frame in progress; a read completing a few healthy frames is judged without the
general path's set-up), so every golden vector is fed at the read sizes real
transports hand over (1 byte, CAN's 8, a low-latency serial port's 64, a busy
port's 4096, odd sizes and random cuts) and compared with the whole-buffer result
and with the vector itself. The same runs over all vectors in one stream, so the
fast paths meet the corrupt frames with a sequence number already established.
"""

from __future__ import annotations

import random
from typing import Any

import pytest
from protocol_testutil import event_json, load_vectors
from rotorlink.protocol import Encoder, StreamDecoder
from rotorlink.protocol.messages import IMU

VECTORS = load_vectors()
IDS = [name for name, _ in VECTORS]
SIZES = (1, 2, 3, 7, 8, 64, 4096)


def _whole(stream: bytes) -> tuple[list[dict[str, Any]], dict[str, int]]:
    d = StreamDecoder()
    return [event_json(e) for e in d.feed(stream)], d.counters()


def _cuts(stream: bytes, size: int) -> list[bytes]:
    return [stream[i:i + size] for i in range(0, len(stream), size)]


def _random_cuts(stream: bytes, seed: str) -> list[bytes]:
    rnd = random.Random(seed)
    out, i = [], 0
    while i < len(stream):
        n = rnd.choice((0, 1, 2, 5, 8, 13, 64, rnd.randint(1, 600)))
        out.append(stream[i:i + n])
        i += n
    return out


def _fed(chunks: list[bytes]) -> tuple[list[dict[str, Any]], dict[str, int], int]:
    d = StreamDecoder()
    got = []
    most = 0
    for c in chunks:
        got += d.feed(c)
        most = max(most, d.buffered)
    return [event_json(e) for e in got], d.counters(), most


@pytest.mark.parametrize(("name", "v"), VECTORS, ids=IDS)
@pytest.mark.parametrize("size", [*SIZES, "random"])
def test_every_vector_at_every_read_size(name: str, v: dict[str, Any], size: int | str) -> None:
    stream = bytes.fromhex(v["stream"])
    events, counters = _whole(stream)
    assert events == v["events"] and counters == v["counters"]
    chunks = _random_cuts(stream, name) if size == "random" else _cuts(stream, int(size))
    got, got_counters, most = _fed(chunks)
    assert got == events
    assert got_counters == counters
    assert most <= 247


def _all_vectors_after_a_healthy_run() -> bytes:
    """Healthy frames first (the decoder then knows the sequence), then every vector,
    each between delimiters, with healthy frames between them."""
    enc = Encoder(first_seq=200)
    healthy = [enc.encode("IMU", t_us=1000 * i, accel=[i, -i, 2048], gyro=[0, 1, -1],
                          temp=i) for i in range(40)]
    out = healthy[:]
    for k, (_, v) in enumerate(VECTORS):
        out += [b"\0", bytes.fromhex(v["stream"]), b"\0", healthy[k % 40]]
    return b"".join(out)


@pytest.mark.parametrize("size", [*SIZES, 5, 21, 22, 23, 300, "random"])
def test_all_vectors_in_one_stream_at_every_read_size(size: int | str) -> None:
    stream = _all_vectors_after_a_healthy_run()
    events, counters = _whole(stream)
    assert counters["frames_ok"] > 40 and counters["seq_gaps"] > 0
    assert sum(counters.values()) - counters["frames_ok"] - counters["seq_gaps"] > 20
    chunks = _random_cuts(stream, "all") if size == "random" else _cuts(stream, int(size))
    got, got_counters, most = _fed(chunks)
    assert got == events
    assert got_counters == counters
    assert most <= 247


def test_small_reads_of_a_healthy_stream_deliver_each_frame_when_its_delimiter_arrives() -> None:
    enc = Encoder()
    frames = [enc.encode("IMU", t_us=i, accel=[0, 0, 2048], gyro=[0, 0, 0], temp=0)
              for i in range(10)]
    d = StreamDecoder()
    for i, f in enumerate(frames):
        for b in range(len(f) - 1):
            assert d.feed(f[b:b + 1]) == []
        assert d.buffered == len(f) - 1
        (m,) = d.feed(f[-1:])
        assert isinstance(m, IMU) and m.t_us == i and m.seq == i
        assert d.buffered == 0
    assert d.frames_ok == 10 and d.seq_gaps == 0


def _healthy_mix(fixed_only: bool) -> bytes:
    """Every single-frame message vector (each a good frame), twice over, so reads of
    many frames mix message types and lengths; optionally without tail messages."""
    from rotorlink.protocol import MESSAGES
    out = []
    for name, v in VECTORS:
        c = v["counters"]
        if not name.startswith("messages:") or c["frames_ok"] != 1 \
                or sum(c.values()) != 1 + c["seq_gaps"]:
            continue
        (ev,) = v["events"]
        if fixed_only and MESSAGES[ev["message"]].max_tail:
            continue
        out.append(bytes.fromhex(v["stream"]))
    assert len(out) > 20
    return b"".join(out * 2)


@pytest.mark.parametrize("fixed_only", [True, False])
def test_a_healthy_mix_of_every_message_type_decodes_alike_in_bulk_and_frame_by_frame(
        fixed_only: bool) -> None:
    stream = _healthy_mix(fixed_only)
    events, counters = _whole(stream)
    assert counters["frames_ok"] == len(events) and len({e["message"] for e in events}) > 10
    for size in (1, 8, 64, 4096):
        got, got_counters, _ = _fed(_cuts(stream, size))
        assert got == events and got_counters == counters
