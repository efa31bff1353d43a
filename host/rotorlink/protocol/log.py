"""The rotorlink log file: what a link received, byte for byte, with host receive times.

Layout (all integers little-endian)::

    header, 32 bytes
      0  8  magic  b"\\x89RLOG\\r\\n\\x1a"  (high bit, CR LF, ^Z: catches text-mode copies)
      8  2  u16  log format version (1)
     10  2  u16  header length in bytes (32 for version 1; readers skip any extra)
     12  1  u8   wire protocol version of the link
     13  1  u8   clock of the receive times: 0 = CLOCK_REALTIME (time.time_ns),
                 1 = CLOCK_MONOTONIC (time.monotonic_ns)
     14  2  reserved, 0
     16  4  u32  catalogue hash of the link
     20  8  u64  wall-clock time the log was created, ns since the Unix epoch
     28  4  u32  CRC-32 (zlib) of bytes 0..27

    blocks, each holding k >= 1 records (one record = one read from the transport)
      0      4   u32  k
      4      4   u32  d, the data bytes of the block (k <= d <= 16 MiB)
      8      12k      k x (u64 host receive time in ns, clock as in the header;
                           u32 n >= 1, the bytes of that read)
      8+12k  d        the k reads' bytes, concatenated, exactly as received
      8+12k+d 4  u32  CRC-32 (zlib) of the block's bytes before it

Blocks are only ever appended. A reader stops at the first block that is
incomplete or fails its CRC, so after a crash, a kill or a full disk the file
is valid up to its last whole block (:attr:`LogReader.ignored_bytes` says how
much was left over); opening a log for append cuts such a torn tail off first.

Why blocks: a reader walks blocks in Python but reads a block's records with
numpy, so a log of small reads (CAN: 8 bytes each) still decodes at numpy
speed. The writer gathers reads into a block for at most ``max_delay_s``
(default 50 ms) or ``max_block`` bytes, so a crash loses at most that much;
:meth:`LogWriter.flush` and :meth:`LogWriter.close` write the pending block at
once, and ``max_delay_s=0`` writes every read as its own block.
"""

from __future__ import annotations

import os
import struct
import time
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import BinaryIO, Final

import numpy as np

from rotorlink.protocol.catalogue import CATALOGUE_HASH, PROTOCOL_VERSION
from rotorlink.protocol.errors import LogFormatError, LogWriteError

__all__ = ["CLOCK_MONOTONIC", "CLOCK_REALTIME", "LOG_FORMAT_VERSION", "MAGIC", "LogHeader",
           "LogReader", "LogRecord", "LogWriter"]

MAGIC: Final = b"\x89RLOG\r\n\x1a"
LOG_FORMAT_VERSION: Final = 1
HEADER_SIZE: Final = 32
MAX_BLOCK_DATA: Final = 16 << 20
MAX_RECORD: Final = MAX_BLOCK_DATA
CLOCK_REALTIME: Final = 0
CLOCK_MONOTONIC: Final = 1
_CLOCKS: Final[dict[int, Callable[[], int]]] = {CLOCK_REALTIME: time.time_ns,
                                                CLOCK_MONOTONIC: time.monotonic_ns}
_HDR = struct.Struct("<8sHHBBHIQ")          # bytes 0..27, then the CRC
_BLK = struct.Struct("<II")
_IDX = struct.Struct("<QI")
_IDX_DTYPE: Final = np.dtype([("t_ns", "<u8"), ("n", "<u4")])


@dataclass(frozen=True)
class LogHeader:
    """What a log's header says."""

    format_version: int
    protocol_version: int
    clock: int
    catalogue_hash: int
    created_ns: int


@dataclass(frozen=True)
class LogRecord:
    """One read from the transport: host receive time (ns) and the bytes."""

    t_ns: int
    data: bytes


def _pack_header(h: LogHeader) -> bytes:
    body = _HDR.pack(MAGIC, h.format_version, HEADER_SIZE, h.protocol_version, h.clock, 0,
                     h.catalogue_hash, h.created_ns)
    return body + zlib.crc32(body).to_bytes(4, "little")


def _parse_header(buf: bytes, path: str) -> tuple[LogHeader, int]:
    if buf[:8] != MAGIC:
        raise LogFormatError(f"{path}: not a rotorlink log (no {MAGIC!r} magic at the start); "
                             "a bare byte capture is decoded as raw bytes (`rotorlink decode "
                             "--raw`)")
    if len(buf) < 12:
        raise LogFormatError(f"{path}: truncated log header ({len(buf)} of {HEADER_SIZE} bytes: "
                             "the file ends inside its header, so it holds no data)")
    version, hlen = struct.unpack_from("<HH", buf, 8)
    if version != LOG_FORMAT_VERSION:
        raise LogFormatError(f"{path}: log format version {version}, this rotorlink reads "
                             f"version {LOG_FORMAT_VERSION}")
    if hlen < HEADER_SIZE or len(buf) < hlen:
        raise LogFormatError(f"{path}: truncated log header ({len(buf)} of {max(hlen, 32)} "
                             "bytes)")
    if zlib.crc32(buf[:28]) != int.from_bytes(buf[28:32], "little"):
        raise LogFormatError(f"{path}: log header CRC mismatch (corrupt file)")
    _, _, _, proto, clock, _, chash, created = _HDR.unpack_from(buf, 0)
    return LogHeader(version, proto, clock, chash, created), hlen


@dataclass(frozen=True)
class _Block:
    index: np.ndarray     # _IDX_DTYPE, one row per record
    data_off: int         # where the block's data starts in the file
    data_len: int


def _scan(buf: bytes, pos: int) -> tuple[list[_Block], int]:
    """Blocks from ``pos`` up to the first bad one, and where the last good one ends."""
    out: list[_Block] = []
    end = len(buf)
    while pos + 8 <= end:
        k, d = _BLK.unpack_from(buf, pos)
        data_off = pos + 8 + 12 * k
        stop = data_off + d
        if not (1 <= k <= d <= MAX_BLOCK_DATA) or stop + 4 > end:
            break
        if zlib.crc32(memoryview(buf)[pos:stop]) != int.from_bytes(buf[stop:stop + 4],
                                                                   "little"):
            break
        index = np.frombuffer(buf, _IDX_DTYPE, k, pos + 8)
        if int(index["n"].sum()) != d or int(index["n"].min()) < 1:
            break
        out.append(_Block(index, data_off, d))
        pos = stop + 4
    return out, pos


class LogWriter:
    """Appends reads to a rotorlink log.

    ``LogWriter(path)`` creates a new log (refusing to overwrite one);
    ``append=True`` continues an existing one after checking its header and
    cutting off a torn last block. :meth:`write` gathers reads into a block,
    written when it is ``max_delay_s`` old or ``max_block`` bytes long (and by
    :meth:`flush`, :meth:`close`); each block is handed to the OS at once
    unless ``autoflush=False``; :meth:`sync` also asks the disk.
    """

    def __init__(self, path: str | os.PathLike[str], *, append: bool = False,
                 clock: int = CLOCK_REALTIME, autoflush: bool = True,
                 max_delay_s: float = 0.05, max_block: int = 64 * 1024) -> None:
        if clock not in _CLOCKS:
            raise LogFormatError(f"unknown clock {clock!r} (0 realtime, 1 monotonic)")
        if max_delay_s < 0 or not 1 <= max_block <= MAX_BLOCK_DATA:
            raise LogFormatError(f"max_delay_s {max_delay_s!r} must be >= 0 and max_block "
                                 f"{max_block!r} within 1..{MAX_BLOCK_DATA}")
        self.path = Path(path)
        self._now = _CLOCKS[clock]
        self._autoflush = autoflush
        self._max_delay_ns = int(max_delay_s * 1e9)
        self._max_block = max_block
        self._failed: str | None = None
        self._index: list[bytes] = []
        self._data: list[bytes] = []
        self._pending = 0
        self._block_start = 0
        self.records = 0
        """Reads written to the file so far (a pending block's are not counted yet)."""
        self.bytes_logged = 0
        """Data bytes of those reads."""
        if self.path.is_dir():
            raise LogWriteError(f"{self.path}: is a directory; give the log a file name "
                                f"(such as {self.path / 'run.rlog'})")
        try:
            if append and self.path.exists() and self.path.stat().st_size > 0:
                self.header = self._open_append()
            else:
                self.header = LogHeader(LOG_FORMAT_VERSION, PROTOCOL_VERSION, clock,
                                        CATALOGUE_HASH, time.time_ns())
                self._f: BinaryIO = open(self.path, "ab" if append else "xb")  # noqa: SIM115
                try:
                    self._f.write(_pack_header(self.header))
                    self._f.flush()
                except OSError:
                    self._f.close()
                    raise
        except FileExistsError:
            raise LogWriteError(f"{self.path}: already exists (continue it with "
                                "`rotorlink log --append`, append=True from Python, or choose "
                                "another name)") from None
        except OSError as e:
            raise LogWriteError(f"{self.path}: cannot write the log: {e.strerror or e}") from e

    def _open_append(self) -> LogHeader:
        buf = self.path.read_bytes()
        header, hlen = _parse_header(buf, str(self.path))
        if (header.protocol_version, header.catalogue_hash) != (PROTOCOL_VERSION,
                                                                CATALOGUE_HASH):
            raise LogFormatError(
                f"{self.path}: recorded with protocol {header.protocol_version} catalogue "
                f"{header.catalogue_hash:#010x}, this host speaks protocol "
                f"{PROTOCOL_VERSION} catalogue {CATALOGUE_HASH:#010x}: start a new log")
        _, end = _scan(buf, hlen)
        self._f = open(self.path, "r+b")  # noqa: SIM115
        self._f.truncate(end)
        self._f.seek(end)
        self._now = _CLOCKS.get(header.clock, self._now)
        return header

    @property
    def pending_records(self) -> int:
        """Reads gathered for the next block, not written yet."""
        return len(self._index)

    def write(self, data: bytes | bytearray | memoryview, t_ns: int | None = None) -> None:
        """Record one read: ``data`` as received, at ``t_ns`` (default: now)."""
        if self._failed:
            raise LogWriteError(f"{self.path}: an earlier write failed ({self._failed}); the "
                                "log is valid up to its last whole record")
        if self._f.closed:
            raise LogWriteError(f"{self.path}: write to a closed log")
        n = len(data)
        if n == 0:
            return
        if n > MAX_RECORD:
            raise LogWriteError(f"{self.path}: record of {n} bytes, at most {MAX_RECORD}")
        if t_ns is None:
            t_ns = self._now()
        elif isinstance(t_ns, bool) or not isinstance(t_ns, int) or not 0 <= t_ns < 1 << 63:
            raise LogWriteError(f"{self.path}: receive time {t_ns!r} is not an integer "
                                "number of ns in 0..2**63-1")
        if self._pending + n > MAX_BLOCK_DATA:
            self._write_block()
        mono = time.monotonic_ns()
        if not self._index:
            self._block_start = mono
        self._index.append(_IDX.pack(t_ns, n))
        self._data.append(bytes(data))
        self._pending += n
        if self._pending >= self._max_block or mono - self._block_start >= self._max_delay_ns:
            self._write_block()

    def _write_block(self) -> None:
        if not self._index:
            return
        k = len(self._index)
        body = _BLK.pack(k, self._pending) + b"".join(self._index) + b"".join(self._data)
        pending = self._pending
        self._index.clear()
        self._data.clear()
        self._pending = 0
        try:
            self._f.write(body + zlib.crc32(body).to_bytes(4, "little"))
            if self._autoflush:
                self._f.flush()
        except OSError as e:
            self._failed = e.strerror or str(e)
            raise LogWriteError(f"{self.path}: write failed: {self._failed}; the log is "
                                "valid up to its last whole record") from e
        self.records += k
        self.bytes_logged += pending

    def flush(self) -> None:
        """Write the pending block and hand everything to the OS."""
        if self._failed or self._f.closed:
            return
        self._write_block()
        try:
            self._f.flush()
        except OSError as e:
            self._failed = e.strerror or str(e)
            raise LogWriteError(f"{self.path}: write failed: {self._failed}; the log is "
                                "valid up to its last whole record") from e

    def sync(self) -> None:
        """Flush, then wait until the records are on the disk."""
        self.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        """Write the pending block and close (a failure is raised, the file still closes)."""
        if self._f.closed:
            return
        try:
            self.flush()
        finally:
            try:
                self._f.close()
            except OSError as e:
                if self._failed is None:
                    self._failed = e.strerror or str(e)
                    raise LogWriteError(f"{self.path}: write failed: {self._failed}; the "
                                        "log is valid up to its last whole record") from e

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class LogReader:
    """Reads a rotorlink log: header, then records up to the last whole block."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        try:
            self._buf = self.path.read_bytes()
        except OSError as e:
            raise LogFormatError(f"{self.path}: cannot read: {e.strerror or e}") from e
        self.header, self._hlen = _parse_header(self._buf, str(self.path))
        self._blocks, self._end = _scan(self._buf, self._hlen)

    @property
    def ignored_bytes(self) -> int:
        """Bytes after the last whole block (a torn write, or corruption)."""
        return len(self._buf) - self._end

    @property
    def blocks(self) -> int:
        return len(self._blocks)

    def __len__(self) -> int:
        return sum(len(b.index) for b in self._blocks)

    def __iter__(self) -> Iterator[LogRecord]:
        buf = self._buf
        for b in self._blocks:
            pos = b.data_off
            for t, n in b.index.tolist():
                yield LogRecord(t, buf[pos:pos + n])
                pos += n

    def segments(self) -> tuple[bytes, np.ndarray]:
        """The file's bytes and where its records are, without copying them: one row
        per block, (data offset, data length, index offset, records), int64. The
        received stream is the blocks' data in order; a block's index holds its
        records' (u64 receive time, u32 length), 12 bytes each."""
        rows = [(b.data_off, b.data_len, b.data_off - _IDX.size * len(b.index), len(b.index))
                for b in self._blocks]
        return self._buf, np.array(rows, np.int64).reshape(len(rows), 4)

    def stream(self) -> tuple[bytes, np.ndarray, np.ndarray]:
        """All received bytes concatenated, each record's end offset in them, and its time."""
        buf = memoryview(self._buf)
        data = b"".join(buf[b.data_off:b.data_off + b.data_len] for b in self._blocks)
        if not self._blocks:
            return data, np.empty(0, np.int64), np.empty(0, np.int64)
        index = np.concatenate([b.index for b in self._blocks])
        ends = index["n"].astype(np.int64).cumsum()
        return data, ends, index["t_ns"].astype(np.int64)
