"""Batch decode through the C helper's one-pass scan gives the numpy passes' capture.

Where ``_fastdecode.c`` is built, ``decode_log`` hands the whole capture (a raw
stream, or a log's blocks where they lie in the file) to its ``scan``: every
healthy frame goes straight into its message's rows, and every other frame is
judged by the numpy passes on a stream of those frames alone, its offsets and
receive times mapped back. These tests decode the same bytes three ways (scan;
numpy with the helper's ``cobs_rows``; numpy alone) and require the same capture:
arrays (dtype, values, order), errors, counters, pending bytes. The inputs put
every kind of frame at every place the scan treats apart: every golden vector,
a stand run with all of them spliced in, logs whose blocks cut frames (and an
oversized run) anywhere, reads of every size from 1 to 64 bytes, a message filter.
"""

from __future__ import annotations

import random
import tempfile
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from protocol_testutil import load_vectors
from rotorlink.protocol import Capture, LogWriter, StreamDecoder, batch, decode_log
from test_fuzz import mutated
from test_split_reads import _helper, damaged, stand  # noqa: F401 (fixtures)

VECTORS = load_vectors()
PATHS = ("scan", "rows", "numpy")


def _use(monkeypatch: pytest.MonkeyPatch, mod: ModuleType | None, path: str) -> None:
    monkeypatch.setattr(batch, "_scan", mod.scan if mod is not None and path == "scan"
                        else None)
    monkeypatch.setattr(batch, "_cobs_rows", mod.cobs_rows if mod is not None
                        and path != "numpy" else None)


def _all(monkeypatch: pytest.MonkeyPatch, decode: Callable[[], Capture]
         ) -> dict[str, Capture]:
    mod = _helper()
    out = {}
    for path in PATHS:
        _use(monkeypatch, mod, path)
        out[path] = decode()
    return out


def _same(caps: dict[str, Capture]) -> Capture:
    ref = caps["numpy"]
    for path, c in caps.items():
        assert repr(c) == repr(ref), path          # the same arrays, in the same order
        assert c.names() == ref.names()
        for name in ref.names():
            assert c[name].dtype == ref[name].dtype, (path, name)
            assert np.array_equal(c[name], ref[name]), (path, name)
            assert c[name].flags.writeable, (path, name)
        assert c.errors.dtype == ref.errors.dtype, path
        assert np.array_equal(c.errors, ref.errors), path
        assert c.counters == ref.counters, path
        assert c.pending_bytes == ref.pending_bytes, path
        assert c.host_time == ref.host_time, path
    return caps["scan"]


def _log(path: Path, stream: bytes, cuts: list[int], **kw: int) -> Path:
    with LogWriter(path, autoflush=False, **kw) as w:
        for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
            if b > a:
                w.write(stream[a:b], t_ns=10 * a + 7)
    return path


def test_every_vector(monkeypatch: pytest.MonkeyPatch) -> None:
    for name, v in VECTORS:
        stream = bytes.fromhex(v["stream"])
        cap = _same(_all(monkeypatch, lambda s=stream: decode_log(s)))
        assert cap.counters == v["counters"], name


def test_small_and_degenerate_inputs(monkeypatch: pytest.MonkeyPatch) -> None:
    for stream in (b"", b"\0", b"\0\0\0", b"\x05\x01\x02", b"\x01" * 600,
                   b"\x01" * 600 + b"\0" + b"\x02\x03", bytes(range(1, 256)) + b"\0"):
        _same(_all(monkeypatch, lambda s=stream: decode_log(s)))
        _same(_all(monkeypatch, lambda s=stream: decode_log(bytearray(s))))
        _same(_all(monkeypatch, lambda s=stream: decode_log(memoryview(s))))


def test_the_damaged_stand_stream(monkeypatch: pytest.MonkeyPatch,
                                  damaged: bytes) -> None:  # noqa: F811
    cap = _same(_all(monkeypatch, lambda: decode_log(damaged)))
    d = StreamDecoder()
    d.feed(damaged)
    assert cap.counters == d.counters()
    assert all(v > 0 for v in cap.counters.values())
    assert cap.pending_bytes == d.buffered


def test_a_message_filter(monkeypatch: pytest.MonkeyPatch, damaged: bytes  # noqa: F811
                          ) -> None:
    for only in (["IMU", "TEXT"], ["STATUS"], []):
        cap = _same(_all(monkeypatch, lambda o=only: decode_log(damaged, messages=o)))
        assert set(cap.names()) == set(only)
        assert cap.counters["frames_ok"] == StreamDecoder().feed(damaged).__len__() \
            - len(cap.errors)


@pytest.mark.parametrize("size", [1, 2, 3, 7, 8, 13, 26, 64])
def test_logs_of_fixed_size_reads(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                  damaged: bytes, size: int) -> None:  # noqa: F811
    log = _log(tmp_path / "r.rlog", damaged, list(range(size, len(damaged), size)))
    cap = _same(_all(monkeypatch, lambda: decode_log(log)))
    assert cap.host_time and len(cap["IMU"]) > 100


def test_blocks_that_cut_frames_anywhere(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                         damaged: bytes) -> None:  # noqa: F811
    """Reads of random sizes gathered into blocks of 1 to 300 bytes: frames, the
    oversized run and the pending tail cross block ends at every kind of place."""
    rng = random.Random(15)
    for i, max_block in enumerate((1, 5, 30, 247, 248, 300)):
        cuts: list[int] = []
        pos = 0
        while pos < len(damaged):
            pos += rng.randint(1, 64)
            cuts.append(pos)
        stream = damaged[:-rng.randint(1, 40)]        # ends inside a frame
        log = _log(tmp_path / f"b{i}.rlog", stream, [c for c in cuts if c < len(stream)],
                   max_block=max_block)
        cap = _same(_all(monkeypatch, lambda lg=log: decode_log(lg)))
        assert cap.pending_bytes > 0


def test_rows_carry_the_receive_time_of_the_read_holding_the_delimiter(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path, stand: bytes) -> None:  # noqa: F811
    cuts = list(range(8, len(stand), 8))
    log = _log(tmp_path / "t.rlog", stand, cuts, max_block=100)
    cap = _same(_all(monkeypatch, lambda: decode_log(log)))
    imu = cap["IMU"]
    zero = imu["offset"] + np.array([stand.index(0, o) - o for o in imu["offset"].tolist()])
    assert np.array_equal(imu["t_host_ns"], 10 * (zero // 8 * 8) + 7)


def test_scan_refuses_bad_arguments() -> None:
    mod = _helper()
    plan = batch._scan_plan(True, None)
    buf = bytes(100)
    whole = np.array([[0, 100, -1, 0]], np.int64)
    for segs, p, host in ((np.array([[90, 20, 0, 1]], np.int64), plan, True),
                          (np.array([[0, 10, 95, 1]], np.int64), plan, True),
                          (np.array([[0, 10, 0, 0]], np.int64), plan, True),
                          (whole, plan, False),              # a plan with host times
                          (whole, plan[:-4], False),
                          (np.zeros(3, np.int64), plan, False)):
        with pytest.raises(ValueError, match=r"_fastdecode\.scan"):
            mod.scan(buf, segs, p, host)
    # records that do not cover their block
    rec = np.array([(5, 3)], dtype=[("t", "<u8"), ("n", "<u4")]).tobytes()
    data = rec + b"\x01\x01\x01\x01\0"
    with pytest.raises(ValueError, match="records do not cover"):
        mod.scan(data, np.array([[12, 5, 0, 1]], np.int64), plan, True)


@settings(max_examples=200, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(mutated(), st.lists(st.integers(1, 80), min_size=1, max_size=30),
       st.integers(1, 300))
def test_mutated_logs_give_the_same_capture_on_every_path(
        monkeypatch: pytest.MonkeyPatch, stream: bytes, sizes: list[int],
        max_block: int) -> None:
    cuts: list[int] = []
    pos = 0
    while pos < len(stream):
        pos += sizes[len(cuts) % len(sizes)]
        cuts.append(pos)
    with tempfile.TemporaryDirectory() as tmp:
        log = _log(Path(tmp) / "m.rlog", stream, [c for c in cuts if c < len(stream)],
                   max_block=max_block)
        _same(_all(monkeypatch, lambda: decode_log(log)))
    _same(_all(monkeypatch, lambda: decode_log(stream)))
