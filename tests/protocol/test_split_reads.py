"""A recorded stream decodes the same whichever way the reads cut it, on both paths.

The streaming decoder has a C helper (``_fastdecode.c``, built by ``make
proto-ext``) for healthy fixed-size frames and pure-Python paths that do the same
work where it is not built. Every test here runs on both, and compares each
against one-shot decode of the whole stream (which the golden vectors pin down):
the events (messages with their type and raw values, errors with their kind,
bytes, seq, id and version), all nine counters, and the bytes held between reads.

The stream is an emulated thrust-stand run (the benchmark's recording, shortened)
with damage spliced in: every golden vector between delimiters (corrupt frames,
oversized runs, wrong versions, unknown ids, tail messages), a frame in progress
longer than any frame, and healthy frames between them, so the fast paths meet
each kind of frame at every position within a read.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from protocol_testutil import BLOCK_HELPER, fast_helper, load_vectors, record_stand
from rotorlink.protocol import (
    DecodeError,
    Message,
    StreamDecoder,
    codec,
)
from rotorlink.protocol.messages import IMU

ROOT = Path(__file__).resolve().parents[2]
ARM_MAGIC = 0x214D5241

@pytest.fixture(scope="module")
def stand() -> bytes:
    return record_stand(400)


@pytest.fixture(scope="module")
def damaged(stand: bytes) -> bytes:
    """The stand recording with every vector and an overlong run spliced in."""
    frames = stand.split(b"\0")
    out: list[bytes] = []
    vectors = [bytes.fromhex(v["stream"]) for _, v in load_vectors()]
    vectors.append(bytes(range(1, 256)) * 2)       # 510 bytes without a delimiter
    for i, f in enumerate(frames[:-1]):
        out.append(f + b"\0")
        if i % 2 == 1 and vectors:
            out += [b"\0", vectors.pop(0), b"\0"]
    assert not vectors, "the recording is too short to hold every vector"
    return b"".join(out) + frames[-1]


def _helper() -> ModuleType:
    """The C helper, built first if this checkout has not built it yet."""
    return fast_helper("not a checkout and the C helper is not installed: the Python path "
                       "is tested alone")


def _use(monkeypatch: pytest.MonkeyPatch, mod: ModuleType | None) -> None:
    """Decode through the C helper, or (None) through the Python paths alone."""
    monkeypatch.setattr(codec, "_fast_feed", None if mod is None else mod.feed)
    monkeypatch.setattr(StreamDecoder, "feed",
                        StreamDecoder._feed_py if mod is None else mod.method)


@pytest.fixture(params=["c", "python"])
def path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    _use(monkeypatch, _helper() if request.param == "c" else None)
    yield request.param


def _canon(events: list[Message | DecodeError]) -> list[tuple[Any, ...]]:
    out: list[tuple[Any, ...]] = []
    for e in events:
        if isinstance(e, Message):
            out.append((type(e).__name__, tuple(e)))
        else:
            out.append(("error", e.kind.value, e.data, e.seq, e.msg_id, e.version))
    return out


def _one_shot(stream: bytes) -> tuple[list[tuple[Any, ...]], dict[str, int], int]:
    d = StreamDecoder()
    return _canon(d.feed(stream)), d.counters(), d.buffered


def _in_reads(stream: bytes, cuts: list[int]) -> tuple[list[tuple[Any, ...]], dict[str, int],
                                                        int, int]:
    d = StreamDecoder()
    got: list[Message | DecodeError] = []
    most = 0
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        got += d.feed(stream[a:b])
        most = max(most, d.buffered)
    return _canon(got), d.counters(), d.buffered, most


def test_the_recording_is_what_the_tests_need(stand: bytes, damaged: bytes) -> None:
    d = StreamDecoder()
    events = d.feed(stand)
    kinds = {type(e).__name__ for e in events}
    # a healthy run of every stream a stand board sends, a TEXT (tail) among them
    assert {"IMU", "LOADCELL", "RPM", "OUTPUTS", "STATUS", "TEXT"} <= kinds
    assert d.frames_ok == len(events) > 300 and d.seq_gaps == 0
    d = StreamDecoder()
    d.feed(damaged)
    c = d.counters()
    assert all(c[k] > 0 for k in ("cobs_errors", "too_short", "oversize", "crc_errors",
                                  "wrong_version", "unknown_id", "bad_length", "seq_gaps"))


def test_one_shot_is_the_same_on_both_paths(damaged: bytes, monkeypatch: pytest.MonkeyPatch
                                            ) -> None:
    fast = _helper()
    _use(monkeypatch, None)
    python = _one_shot(damaged)
    _use(monkeypatch, fast)
    assert StreamDecoder.__dict__["feed"] is fast.method
    assert _one_shot(damaged) == python


@pytest.mark.parametrize("size", range(1, 65))
def test_reads_of_every_size_from_1_to_64(path: str, stand: bytes, damaged: bytes,
                                          size: int) -> None:
    for stream in (stand, damaged):
        events, counters, pending = _one_shot(stream)
        got, got_counters, got_pending, most = _in_reads(stream,
                                                         list(range(size, len(stream), size)))
        assert got == events
        assert got_counters == counters
        assert got_pending == pending
        assert most <= 247


def test_two_reads_split_at_every_byte(path: str, stand: bytes) -> None:
    """The first 2 KiB cut in two at every offset (priming, then the fast paths)."""
    stream = stand[:2048]
    events, counters, pending = _one_shot(stream)
    for k in range(len(stream) + 1):
        got, got_counters, got_pending, _ = _in_reads(stream, [k])
        assert (got, got_counters, got_pending) == (events, counters, pending), k


def test_every_frame_boundary_of_the_damaged_stream(path: str, damaged: bytes) -> None:
    """A read ending at each delimiter, one byte before it and one after it."""
    events, counters, pending = _one_shot(damaged)
    zeros = [i for i, b in enumerate(damaged) if b == 0]
    for shift in (0, -1, 1):
        cuts = sorted({z + 1 + shift for z in zeros} & set(range(1, len(damaged))))
        got, got_counters, got_pending, most = _in_reads(damaged, cuts)
        assert (got, got_counters, got_pending) == (events, counters, pending), shift
        assert most <= 247


def test_the_c_helper_takes_healthy_reads(stand: bytes, monkeypatch: pytest.MonkeyPatch
                                          ) -> None:
    """With the helper, healthy 64-byte reads never reach the Python paths."""
    _use(monkeypatch, _helper())
    d = StreamDecoder()
    d.feed(stand[:4096])              # primes the sequence (the Python path's job)
    calls = 0
    general = d._general

    def counted(data: bytes) -> list[Message | DecodeError]:
        nonlocal calls
        calls += 1
        return general(data)

    monkeypatch.setattr(d, "_general", counted)
    rest = stand[4096:]
    text_frames = sum(1 for e in StreamDecoder().feed(rest) if type(e).__name__ == "TEXT")
    events = []
    for i in range(0, len(rest), 64):
        events += d.feed(rest[i:i + 64])
    assert len(events) > 300
    assert calls <= text_frames + 1   # a tail message (TEXT) is the Python path's, and
    # the frame cut by the 4096-byte priming read may be judged there too


def test_fields_read_the_same_through_the_c_descriptors(damaged: bytes) -> None:
    """Where the helper is built every field is its C descriptor: each reads what
    the generated property(itemgetter(...)) reads, for every message type seen."""
    mod = _helper()
    d = StreamDecoder()
    msgs = [e for e in d.feed(damaged) if isinstance(e, Message)]
    seen: set[str] = set()
    for m in msgs:
        cls = type(m)
        for f in cls.spec.fields:
            desc = cls.__dict__[f.attr]
            assert isinstance(desc, mod.field)
            want = m[f.index:f.index + f.count] if f.is_array else m[f.index]
            assert getattr(m, f.attr) == want
            assert type(getattr(m, f.attr)) is type(want)
            assert desc.__doc__ and desc.__doc__.startswith(f.type)
        seen.add(cls.name)
    assert {"IMU", "GPS", "TEXT", "STATUS"} <= seen
    with pytest.raises(AttributeError):
        msgs[0].seq_ = 1    # type: ignore[attr-defined]
    imu = next(m for m in msgs if isinstance(m, IMU))
    with pytest.raises(AttributeError, match="read-only"):
        imu.t_us = 5    # type: ignore[misc]
    with pytest.raises(IndexError):
        IMU((1, 2)).t_us    # noqa: B018 (a bare tuple of the wrong length)


_WITHOUT_HELPER = BLOCK_HELPER + """
from rotorlink.protocol import Encoder, StreamDecoder, batch, codec, decode_log
from rotorlink.protocol.messages import IMU
assert codec._FAST is None and codec._fast_feed is None and batch._cobs_rows is None
assert StreamDecoder.__dict__["feed"] is StreamDecoder.__dict__["_feed_py"]
assert type(IMU.__dict__["t_us"]) is property
enc = Encoder()
data = b"".join(enc.encode("IMU", t_us=i, accel=[1, 2, 3], gyro=[4, 5, 6], temp=7)
                for i in range(50))
d = StreamDecoder()
out = [m for i in range(0, len(data), 8) for m in d.feed(data[i:i + 8])]
assert len(out) == 50 and out[-1].t_us == 49 and out[-1].gyro == (4, 5, 6)
assert d.frames_ok == 50 and d.seq_gaps == 0
assert len(decode_log(data)["IMU"]) == 50
print("ok")
"""


def test_the_codec_falls_back_cleanly_without_the_helper() -> None:
    """An interpreter that cannot import the helper decodes through the Python paths."""
    res = subprocess.run([sys.executable, "-c", _WITHOUT_HELPER], capture_output=True,
                         text=True, check=False, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"
