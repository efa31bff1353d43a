"""Every golden vector through the streaming decoder and the batch decoder."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from protocol_testutil import (
    ROOT,
    VECTOR_DIR,
    capture_events,
    event_json,
    load_vectors,
)
from rotorlink.protocol import (
    CATALOGUE_HASH,
    COUNTERS,
    MESSAGES,
    PROTOCOL_VERSION,
    LogWriter,
    StreamDecoder,
    decode_log,
)

VECTORS = load_vectors()
IDS = [name for name, _ in VECTORS]


def test_vector_files_are_current() -> None:
    r = subprocess.run([sys.executable, str(ROOT / "protocol" / "make_vectors.py"), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_vector_files_format() -> None:
    files = sorted(VECTOR_DIR.glob("*.json"))
    assert {p.stem for p in files} >= {"messages", "hostile", "sequence"}
    seen: set[str] = set()
    for path in files:
        doc = json.loads(path.read_text())
        assert set(doc) == {"protocol_version", "catalogue_hash", "vectors"}
        assert doc["protocol_version"] == PROTOCOL_VERSION
        assert doc["catalogue_hash"] == CATALOGUE_HASH
        for v in doc["vectors"]:
            assert set(v) == {"name", "stream", "events", "counters"}
            assert tuple(v["counters"]) == COUNTERS
            seen |= {e["message"] for e in v["events"] if "message" in e}
    assert seen == set(MESSAGES), f"messages without a vector: {set(MESSAGES) - seen}"


def test_vectors_cover_every_outcome() -> None:
    kinds = {e["error"] for _, v in VECTORS for e in v["events"] if "error" in e}
    assert kinds == {"OVERSIZE", "COBS", "TOO_SHORT", "CRC", "WRONG_VERSION", "UNKNOWN_ID",
                     "BAD_LENGTH"}


def _stream(v: dict[str, Any]) -> bytes:
    return bytes.fromhex(v["stream"])


@pytest.mark.parametrize(("name", "v"), VECTORS, ids=IDS)
def test_stream_decoder_whole(name: str, v: dict[str, Any]) -> None:
    d = StreamDecoder()
    assert [event_json(e) for e in d.feed(_stream(v))] == v["events"]
    assert d.counters() == v["counters"]
    assert d.buffered <= 247


@pytest.mark.parametrize(("name", "v"), VECTORS, ids=IDS)
def test_stream_decoder_byte_by_byte_and_random_chunks(name: str, v: dict[str, Any]) -> None:
    s = _stream(v)
    d = StreamDecoder()
    got = []
    for i in range(len(s)):
        got += d.feed(s[i:i + 1])
    assert [event_json(e) for e in got] == v["events"]
    assert d.counters() == v["counters"]
    rnd = random.Random(name)
    d = StreamDecoder()
    got, i = [], 0
    while i < len(s):
        n = rnd.randint(0, 300)
        got += d.feed(bytearray(s[i:i + n]) if n % 2 else memoryview(s[i:i + n]))
        i += n
    assert [event_json(e) for e in got] == v["events"]
    assert d.counters() == v["counters"]


@pytest.mark.parametrize(("name", "v"), VECTORS, ids=IDS)
def test_batch_decoder(name: str, v: dict[str, Any]) -> None:
    cap = decode_log(_stream(v))
    assert capture_events(cap) == v["events"]
    assert cap.counters == v["counters"]


def test_batch_decoder_on_all_vectors_concatenated_through_a_log(tmp_path: Path) -> None:
    """One log holding every vector, each preceded by a delimiter so they stay independent
    except for sequence numbers, cut into random records."""
    rnd = random.Random(7)
    stream = b"".join(b"\0" + _stream(v) + b"\0" for _, v in VECTORS)
    path = tmp_path / "all.rlog"
    bounds = []
    with LogWriter(path, autoflush=False) as w:
        i = 0
        t = 1_000_000
        while i < len(stream):
            n = rnd.randint(1, 700)
            w.write(stream[i:i + n], t_ns=t)
            bounds.append((i + len(stream[i:i + n]), t))
            i += n
            t += rnd.randint(1, 5000)
    cap = decode_log(path)
    d = StreamDecoder()
    events = d.feed(stream)
    assert capture_events(cap) == [event_json(e) for e in events]
    assert cap.counters == d.counters()
    assert cap.catalogue_hash == CATALOGUE_HASH
    # each frame's host time is that of the record holding its delimiter
    imu = cap["IMU"]
    ends = [b for b, _ in bounds]
    times = [t for _, t in bounds]
    for row in imu[:: max(1, len(imu) // 50)]:
        delim = stream.index(b"\0", int(row["offset"]))
        rec = next(k for k, e in enumerate(ends) if delim < e)
        assert row["t_host_ns"] == times[rec]
