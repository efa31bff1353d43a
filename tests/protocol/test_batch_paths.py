"""Batch decode gives the same capture with and without the C helper.

``decode_log`` COBS-decodes and CRC-checks each group of frames of one encoded
length either through the C helper's ``cobs_rows`` (``_fastdecode.c``) or through
numpy column passes. Both must give the same arrays, errors and counters, and
the same as the streaming decoder: checked on every golden vector, on a recorded
stand run with every vector spliced in, and on that stream logged in 8-byte
reads (CAN), whose rows carry the receive time of the read holding each frame's
delimiter.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from protocol_testutil import capture_events, event_json, load_vectors
from rotorlink.protocol import Capture, DecodeError, LogWriter, StreamDecoder, batch, decode_log
from test_split_reads import _helper, damaged, stand  # noqa: F401 (fixtures)

VECTORS = load_vectors()


def _use(monkeypatch: pytest.MonkeyPatch, mod: ModuleType | None) -> None:
    monkeypatch.setattr(batch, "_cobs_rows", None if mod is None else mod.cobs_rows)


def _both(monkeypatch: pytest.MonkeyPatch, decode: object) -> tuple[Capture, Capture]:
    assert callable(decode)
    _use(monkeypatch, None)
    py = decode()
    _use(monkeypatch, _helper())
    c = decode()
    return py, c


def _same(a: Capture, b: Capture) -> None:
    assert a.names() == b.names()
    for name in a.names():
        assert a[name].dtype == b[name].dtype
        assert np.array_equal(a[name], b[name]), name
    assert a.errors.dtype == b.errors.dtype
    assert np.array_equal(a.errors, b.errors)
    assert a.counters == b.counters
    assert a.pending_bytes == b.pending_bytes


def test_every_vector_on_both_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    for name, v in VECTORS:
        stream = bytes.fromhex(v["stream"])
        py, c = _both(monkeypatch, lambda s=stream: decode_log(s))
        _same(py, c)
        assert c.counters == v["counters"], name


def test_the_damaged_stand_stream_matches_the_streaming_decoder(
        monkeypatch: pytest.MonkeyPatch, damaged: bytes) -> None:  # noqa: F811
    py, c = _both(monkeypatch, lambda: decode_log(damaged))
    _same(py, c)
    d = StreamDecoder()
    events = d.feed(damaged)
    assert c.counters == d.counters()
    assert capture_events(c) == [event_json(e) for e in events]
    assert len(c.errors) == sum(1 for e in events if isinstance(e, DecodeError)) > 50


def test_a_log_of_8_byte_reads_on_both_paths(monkeypatch: pytest.MonkeyPatch,
                                             damaged: bytes, tmp_path: Path  # noqa: F811
                                             ) -> None:
    log = tmp_path / "can.rlog"
    with LogWriter(log, autoflush=False) as w:
        for i in range(0, len(damaged), 8):
            w.write(damaged[i:i + 8], t_ns=1000 + i)
    py, c = _both(monkeypatch, lambda: decode_log(log))
    _same(py, c)
    imu = c["IMU"]
    # each frame is timed by the read holding its delimiter: the 8-byte record
    # that contains offset + encoded length
    assert len(imu) > 100
    ends = imu["offset"] + np.array([len(damaged[o:].split(b"\0", 1)[0])
                                     for o in imu["offset"].tolist()])
    assert np.array_equal(imu["t_host_ns"], 1000 + (ends // 8) * 8)
