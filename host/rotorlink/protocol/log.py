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

    records, each
      0  8  u64  host receive time of the bytes, ns (clock as in the header)
      8  4  u32  n, the number of bytes received (1 .. 16 MiB)
     12  n       the bytes, exactly as read from the transport
   12+n  4  u32  CRC-32 (zlib) of bytes 0 .. 12+n-1 of the record

Records are only ever appended. A reader stops at the first record that is
incomplete or fails its CRC, so after a crash, a kill or a full disk the file
is valid up to its last whole record; :attr:`LogReader.ignored_bytes` says how
much was left over. Opening an existing log for append cuts such a torn tail
off first.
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
MAX_RECORD: Final = 16 << 20
CLOCK_REALTIME: Final = 0
CLOCK_MONOTONIC: Final = 1
_CLOCKS: Final[dict[int, Callable[[], int]]] = {CLOCK_REALTIME: time.time_ns,
                                                CLOCK_MONOTONIC: time.monotonic_ns}
_HDR = struct.Struct("<8sHHBBHIQ")          # bytes 0..27, then the CRC
_REC = struct.Struct("<QI")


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
    if len(buf) < 12 or buf[:8] != MAGIC:
        raise LogFormatError(f"{path}: not a rotorlink log (no {MAGIC!r} magic at the start); "
                             "a raw capture decodes with decode_log(Path(p).read_bytes())")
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


def _scan(buf: bytes | memoryview, pos: int) -> tuple[list[tuple[int, int, int]], int]:
    """Records from ``pos``: (t_ns, data offset, length) each, and the end of the last one."""
    out: list[tuple[int, int, int]] = []
    end = len(buf)
    unpack = _REC.unpack_from
    crc32 = zlib.crc32
    while pos + 16 <= end:
        t_ns, n = unpack(buf, pos)
        stop = pos + 12 + n
        if not 0 < n <= MAX_RECORD or stop + 4 > end:
            break
        if crc32(buf[pos:stop]) != int.from_bytes(buf[stop:stop + 4], "little"):
            break
        out.append((t_ns, pos + 12, n))
        pos = stop + 4
    return out, pos


class LogWriter:
    """Appends records to a rotorlink log.

    ``LogWriter(path)`` creates a new log (refusing to overwrite one);
    ``append=True`` continues an existing one after checking its header and
    cutting off a torn last record. Each :meth:`write` is flushed to the OS at
    once unless ``autoflush=False``; :meth:`sync` also asks the disk.
    """

    def __init__(self, path: str | os.PathLike[str], *, append: bool = False,
                 clock: int = CLOCK_REALTIME, autoflush: bool = True) -> None:
        if clock not in _CLOCKS:
            raise LogFormatError(f"unknown clock {clock!r} (0 realtime, 1 monotonic)")
        self.path = Path(path)
        self._now = _CLOCKS[clock]
        self._autoflush = autoflush
        self._failed: str | None = None
        self.records = 0
        self.bytes_logged = 0
        try:
            if append and self.path.exists() and self.path.stat().st_size > 0:
                self.header = self._open_append()
            else:
                self.header = LogHeader(LOG_FORMAT_VERSION, PROTOCOL_VERSION, clock,
                                        CATALOGUE_HASH, time.time_ns())
                self._f: BinaryIO = open(self.path, "ab" if append else "xb")  # noqa: SIM115
                try:
                    self._raw_write(_pack_header(self.header))
                except OSError:
                    self._f.close()
                    raise
        except FileExistsError:
            raise LogWriteError(f"{self.path}: already exists (use append=True to continue "
                                "it, or choose another name)") from None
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

    def _raw_write(self, b: bytes) -> None:
        self._f.write(b)
        if self._autoflush:
            self._f.flush()

    def write(self, data: bytes | bytearray | memoryview, t_ns: int | None = None) -> None:
        """Append one record: ``data`` as received, at ``t_ns`` (default: now)."""
        if self._failed:
            raise LogWriteError(f"{self.path}: an earlier write failed ({self._failed}); the "
                                "log is valid up to its last whole record")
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
        head = _REC.pack(t_ns, n)
        crc = zlib.crc32(data, zlib.crc32(head))
        try:
            self._raw_write(head + bytes(data) + crc.to_bytes(4, "little"))
        except OSError as e:
            self._failed = e.strerror or str(e)
            raise LogWriteError(f"{self.path}: write failed: {self._failed}; the log is "
                                "valid up to its last whole record") from e
        except ValueError as e:  # write to a closed file
            raise LogWriteError(f"{self.path}: {e}") from e
        self.records += 1
        self.bytes_logged += n

    def flush(self) -> None:
        """Hand buffered records to the OS."""
        try:
            self._f.flush()
        except OSError as e:
            self._failed = e.strerror or str(e)
            raise LogWriteError(f"{self.path}: flush failed: {self._failed}") from e

    def sync(self) -> None:
        """Flush, then wait until the records are on the disk."""
        self.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        if not self._f.closed:
            try:
                self._f.close()
            except OSError as e:
                raise LogWriteError(f"{self.path}: close failed: {e.strerror or e}") from e

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class LogReader:
    """Reads a rotorlink log: header, then records up to the last whole one."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        try:
            self._buf = self.path.read_bytes()
        except OSError as e:
            raise LogFormatError(f"{self.path}: cannot read: {e.strerror or e}") from e
        self.header, self._hlen = _parse_header(self._buf, str(self.path))
        self._index, self._end = _scan(self._buf, self._hlen)

    @property
    def ignored_bytes(self) -> int:
        """Bytes after the last whole record (a torn write, or corruption)."""
        return len(self._buf) - self._end

    def __len__(self) -> int:
        return len(self._index)

    def __iter__(self) -> Iterator[LogRecord]:
        buf = self._buf
        for t, off, n in self._index:
            yield LogRecord(t, buf[off:off + n])

    def stream(self) -> tuple[bytes, np.ndarray, np.ndarray]:
        """All received bytes concatenated, each record's end offset in them, and its time."""
        buf = self._buf
        data = b"".join(buf[off:off + n] for _, off, n in self._index)
        ends = np.fromiter((n for _, _, n in self._index), np.int64, len(self._index)).cumsum()
        times = np.fromiter((t for t, _, _ in self._index), np.int64, len(self._index))
        return data, ends, times
