"""The log file: round trip, torn tails, full disks, killed writers, bad files."""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import tempfile
import textwrap
import time
import zlib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rotorlink.protocol import (
    CATALOGUE_HASH,
    CatalogueMismatch,
    Encoder,
    LogFormatError,
    LogReader,
    LogWriteError,
    LogWriter,
    StreamDecoder,
    decode_log,
)
from rotorlink.protocol.log import CLOCK_MONOTONIC, HEADER_SIZE, MAGIC


def _records(n: int) -> list[tuple[int, bytes]]:
    enc = Encoder()
    out = []
    for i in range(n):
        data = b"".join(enc.encode("IMU", t_us=i * 10 + k, accel=(k, 0, -k), gyro=(1, 2, 3),
                                   temp=i) for k in range(i % 4 + 1))
        out.append((1_700_000_000_000_000_000 + i * 1_000_000, data))
    return out


def test_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "a.rlog"
    recs = _records(50)
    with LogWriter(path, max_delay_s=0) as w:     # every read its own block
        for t, d in recs:
            w.write(d, t_ns=t)
        w.write(b"")                         # nothing to record
        assert w.records == 50 and w.pending_records == 0
    r = LogReader(path)
    assert [(x.t_ns, x.data) for x in r] == recs
    assert len(r) == 50 and r.blocks == 50 and r.ignored_bytes == 0
    assert r.header.catalogue_hash == CATALOGUE_HASH and r.header.format_version == 1
    assert abs(r.header.created_ns - time.time_ns()) < 60e9
    assert path.read_bytes()[:8] == MAGIC
    assert path.stat().st_size == HEADER_SIZE + sum(8 + 12 + len(d) + 4 for _, d in recs)
    # gathered into blocks: the same records
    path2 = tmp_path / "b.rlog"
    with LogWriter(path2, max_delay_s=3600, max_block=300) as w:
        for t, d in recs:
            w.write(d, t_ns=t)
        assert 0 < w.records < 50 and w.pending_records > 0
    r2 = LogReader(path2)
    assert [(x.t_ns, x.data) for x in r2] == recs and 1 < r2.blocks < 50
    assert path2.stat().st_size == HEADER_SIZE + sum(12 + len(d) for _, d in recs) \
        + 12 * r2.blocks


def test_block_written_when_old_enough_or_flushed(tmp_path: Path) -> None:
    path = tmp_path / "d.rlog"
    w = LogWriter(path, max_delay_s=0.05)
    w.write(b"\x01", t_ns=1)
    assert (w.records, w.pending_records, len(LogReader(path))) == (0, 1, 0)
    time.sleep(0.06)
    w.write(b"\x02", t_ns=2)                  # the block is now 60 ms old: written
    assert (w.records, w.pending_records, len(LogReader(path))) == (2, 0, 2)
    w.write(b"\x03", t_ns=3)
    w.flush()
    assert [x.data for x in LogReader(path)] == [b"\x01", b"\x02", b"\x03"]
    w.close()
    w.close()                                  # idempotent


def test_default_time_is_now_and_clock_recorded(tmp_path: Path) -> None:
    path = tmp_path / "m.rlog"
    before = time.monotonic_ns()
    with LogWriter(path, clock=CLOCK_MONOTONIC) as w:
        w.write(b"\x01\x02")
    after = time.monotonic_ns()
    r = LogReader(path)
    assert r.header.clock == CLOCK_MONOTONIC
    assert before <= next(iter(r)).t_ns <= after


def test_every_truncation_is_valid_up_to_the_last_whole_record(tmp_path: Path) -> None:
    path = tmp_path / "t.rlog"
    recs = _records(6)
    with LogWriter(path, max_delay_s=0) as w:
        for t, d in recs:
            w.write(d, t_ns=t)
    full = path.read_bytes()
    ends = [HEADER_SIZE]
    for _, d in recs:
        ends.append(ends[-1] + 24 + len(d))
    cut = tmp_path / "cut.rlog"
    for n in range(HEADER_SIZE, len(full) + 1):
        cut.write_bytes(full[:n])
        r = LogReader(cut)
        whole = sum(1 for e in ends[1:] if e <= n)
        assert [(x.t_ns, x.data) for x in r] == recs[:whole]
        assert r.ignored_bytes == n - ends[whole]


def test_corrupt_record_and_zero_filled_tail_stop_the_reader(tmp_path: Path) -> None:
    path = tmp_path / "c.rlog"
    recs = _records(4)
    with LogWriter(path, max_delay_s=0) as w:
        for t, d in recs:
            w.write(d, t_ns=t)
    buf = bytearray(path.read_bytes())
    second = HEADER_SIZE + 24 + len(recs[0][1])
    buf[second + 22] ^= 0xFF                 # a byte of the second block's data
    path.write_bytes(bytes(buf) + bytes(64))
    r = LogReader(path)
    assert [x.data for x in r] == [recs[0][1]]
    path.write_bytes(path.read_bytes()[:second] + bytes(4096))   # zero-filled after a crash
    assert len(LogReader(path)) == 1


def test_append_cuts_a_torn_tail(tmp_path: Path) -> None:
    path = tmp_path / "ap.rlog"
    recs = _records(3)
    with LogWriter(path) as w:
        for t, d in recs[:2]:
            w.write(d, t_ns=t)
    with path.open("ab") as f:                # a torn write: half a block
        f.write(struct.pack("<IIQI", 1, 100, 5, 100) + b"\x07" * 20)
    assert LogReader(path).ignored_bytes == 40
    with LogWriter(path, append=True) as w:
        w.write(recs[2][1], t_ns=recs[2][0])
    r = LogReader(path)
    assert [(x.t_ns, x.data) for x in r] == recs and r.ignored_bytes == 0


def test_refuses_to_overwrite_and_bad_files(tmp_path: Path) -> None:
    path = tmp_path / "x.rlog"
    LogWriter(path).close()
    with pytest.raises(LogWriteError, match="already exists"):
        LogWriter(path)
    raw = tmp_path / "raw.bin"
    raw.write_bytes(Encoder().encode("DISARM"))
    with pytest.raises(LogFormatError, match="not a rotorlink log"):
        LogReader(raw)
    with pytest.raises(LogFormatError, match="not a rotorlink log"):
        decode_log(raw)
    good = path.read_bytes()
    bad = tmp_path / "v.rlog"
    bad.write_bytes(good[:8] + struct.pack("<H", 9) + good[10:])
    with pytest.raises(LogFormatError, match="log format version 9"):
        LogReader(bad)
    bad.write_bytes(good[:20] + b"\xff" + good[21:])
    with pytest.raises(LogFormatError, match="header CRC"):
        LogReader(bad)
    bad.write_bytes(good[:20])
    with pytest.raises(LogFormatError, match="truncated log header"):
        LogReader(bad)
    with pytest.raises(LogFormatError, match="cannot read"):
        LogReader(tmp_path / "missing.rlog")


@pytest.mark.parametrize("cut", [8, 9, 11, 12, 31])
def test_a_log_cut_inside_its_header_says_truncated_not_unknown(tmp_path: Path, cut: int) -> None:
    path = tmp_path / "x.rlog"
    LogWriter(path).close()
    cut_log = tmp_path / "cut.rlog"
    cut_log.write_bytes(path.read_bytes()[:cut])
    for read in (LogReader, decode_log):
        with pytest.raises(LogFormatError, match="truncated log header") as info:
            read(cut_log)
        assert "decode_log(" not in str(info.value)


def test_writer_names_the_cli_option_and_a_directory(tmp_path: Path) -> None:
    with pytest.raises(LogWriteError, match="is a directory") as info:
        LogWriter(tmp_path)
    assert "append" not in str(info.value)
    path = tmp_path / "x.rlog"
    LogWriter(path).close()
    with pytest.raises(LogWriteError, match="--append"):
        LogWriter(path)


def test_other_catalogue_is_refused_with_both_hashes(tmp_path: Path) -> None:
    path = tmp_path / "o.rlog"
    with LogWriter(path) as w:
        w.write(Encoder().encode("DISARM"), t_ns=1)
    buf = bytearray(path.read_bytes())
    buf[16:20] = (0x12345678).to_bytes(4, "little")
    buf[28:32] = zlib.crc32(bytes(buf[:28])).to_bytes(4, "little")
    path.write_bytes(bytes(buf))
    with pytest.raises(CatalogueMismatch, match=r"0x12345678") as info:
        decode_log(path)
    assert f"{CATALOGUE_HASH:#010x}" in str(info.value)
    cap = decode_log(path, check_catalogue=False)
    assert len(cap["DISARM"]) == 1 and cap.catalogue_hash == 0x12345678
    with pytest.raises(LogFormatError, match="start a new log"):
        LogWriter(path, append=True)


def test_full_disk_dev_full() -> None:
    with pytest.raises(LogWriteError, match="No space left on device"):
        LogWriter("/dev/full", append=True)


_WRITER = textwrap.dedent("""
    import resource, signal, sys
    from rotorlink.protocol import Encoder, LogWriter, LogWriteError
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    limit = int(sys.argv[2])
    if limit:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    enc = Encoder()
    w = LogWriter(sys.argv[1], max_block=int(sys.argv[3]))
    i = 0
    try:
        while True:
            w.write(b"".join(enc.encode("IMU", t_us=i, accel=(i % 7, 0, 1), gyro=(0, 0, 0),
                                        temp=0) for _ in range(i % 5 + 1)), t_ns=i)
            i += 1
            if i == 200:
                w.flush()
                print("ready", flush=True)
    except LogWriteError as e:
        print(f"stopped after {w.records} records: {e}", flush=True)
        try:
            w.write(b"more")
        except LogWriteError as e2:
            print(f"then: {e2}", flush=True)
""")


def test_file_size_limit_leaves_a_valid_log(tmp_path: Path) -> None:
    """A real write failure (RLIMIT_FSIZE, the kernel's EFBIG) in a real process."""
    path = tmp_path / "full.rlog"
    limit = 20_000
    r = subprocess.run([sys.executable, "-c", _WRITER, str(path), str(limit), "1500"],
                       capture_output=True, text=True, timeout=60)
    assert "stopped after" in r.stdout, r.stderr
    assert "File too large" in r.stdout and "valid up to its last whole record" in r.stdout
    assert "an earlier write failed" in r.stdout
    written = int(r.stdout.split("stopped after ")[1].split()[0])
    reader = LogReader(path)
    assert len(reader) == written and written > 50 and reader.blocks > 5
    assert path.stat().st_size <= limit
    recs = list(reader)
    assert [x.t_ns for x in recs] == list(range(written))
    d = StreamDecoder()
    d.feed(b"".join(x.data for x in recs))
    assert d.frames_ok == sum(i % 5 + 1 for i in range(written)) and d.crc_errors == 0


def test_killed_writer_leaves_a_valid_log(tmp_path: Path) -> None:
    path = tmp_path / "kill.rlog"
    p = subprocess.Popen([sys.executable, "-c", _WRITER, str(path), "0", "65536"],
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None and p.stdout.readline().strip() == "ready"
    time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=10)
    reader = LogReader(path)
    n = len(reader)
    assert n >= 200
    assert [x.t_ns for x in reader] == list(range(n))
    cap = decode_log(path)
    assert cap.counters["frames_ok"] == sum(i % 5 + 1 for i in range(n))
    assert cap.counters["crc_errors"] == cap.counters["cobs_errors"] == 0
    assert cap["IMU"]["t_host_ns"].tolist() == sorted(cap["IMU"]["t_host_ns"].tolist())


def test_bad_times_and_sizes_are_refused(tmp_path: Path) -> None:
    with LogWriter(tmp_path / "b.rlog") as w:
        for bad in (-1, 1 << 63, 1.5):
            with pytest.raises(LogWriteError, match="receive time"):
                w.write(b"x", t_ns=bad)  # type: ignore[arg-type]
        with pytest.raises(LogWriteError, match="at most"):
            w.write(bytes(16 << 20 | 1), t_ns=1)
    with pytest.raises(LogWriteError, match="closed log"):
        w.write(b"x", t_ns=1)
    with pytest.raises(LogFormatError, match="unknown clock"):
        LogWriter(tmp_path / "c.rlog", clock=7)
    with pytest.raises(LogFormatError, match="max_delay_s"):
        LogWriter(tmp_path / "e.rlog", max_delay_s=-1)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2**40), st.binary(min_size=1, max_size=300)),
                min_size=1, max_size=30),
       st.integers(1, 2000), st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)),
                                      max_size=4))
def test_damaged_logs_read_as_a_prefix(recs: list[tuple[int, bytes]], max_block: int,
                                       damage: list[tuple[int, int]]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "f.rlog"
        with LogWriter(path, max_delay_s=3600, max_block=max_block) as w:
            for t, d in recs:
                w.write(d, t_ns=t)
        buf = bytearray(path.read_bytes())
        for pos, val in damage:
            buf[HEADER_SIZE + pos % (len(buf) - HEADER_SIZE)] = val
        path.write_bytes(bytes(buf))
        r = LogReader(path)
        got = [(x.t_ns, x.data) for x in r]
        assert got == recs[:len(got)]
        if bytes(buf) == path.read_bytes() and not damage:
            assert got == recs and r.ignored_bytes == 0
        cap = decode_log(path)
        assert cap.counters["frames_ok"] >= 0
