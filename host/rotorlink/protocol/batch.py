"""Batch decode of a recorded byte stream into numpy, vectorised (SPEC.md section 2).

Where the C helper is built (``_fastdecode.c``), one pass over the capture as
it lies (a log's blocks in the file, not joined) writes every healthy frame
straight into its message's rows, timed by the log's record index as it goes;
the numpy passes below judge only the frames it leaves (errors, unknown ids,
bad lengths), on a stream of those frames alone.

The numpy passes (the whole job where the helper is not built): the stream is
cut at every 0x00; frames are grouped by their encoded length, and each group
is COBS-decoded and CRC-checked column by column across all its frames at
once (the CRC by per-position lookup tables, which CRC-32's linearity allows),
in blocks small enough to stay in cache. No Python code runs per frame. The
outcome of every frame is exactly the streaming decoder's: a test runs every
golden vector through both, and another requires the same capture from each path.
"""

from __future__ import annotations

import os
import zlib
from collections.abc import Callable, Iterable, Mapping
from functools import cache
from typing import Any, Final

import numpy as np
from cobs.cobs import DecodeError as _CobsDecodeError
from cobs.cobs import decode as _cobs_decode
from numpy.lib.stride_tricks import sliding_window_view

from rotorlink.protocol.catalogue import (
    CATALOGUE_HASH,
    MESSAGES,
    MESSAGES_BY_ID,
    PROTOCOL_VERSION,
    MessageSpec,
    message_spec,
)
from rotorlink.protocol.codec import (
    _FAST,
    CRC_INIT,
    CRC_RESIDUE,
    MAX_COLLECTED,
    MIN_FRAME,
    Outcome,
)
from rotorlink.protocol.errors import CatalogueMismatch, UnexpectedFieldError
from rotorlink.protocol.log import LogReader

__all__ = ["ERROR_DTYPE", "Capture", "decode_log", "message_dtype"]

_BLOCK: Final = 16384
# Up to this many frames of one length, decoding each with the C COBS decoder and
# zlib beats the column-wise numpy pass, whose cost is per column, not per frame
# (a board's rarer streams: STATUS, GPS, POWER at 10 Hz).
_SMALL: Final = 256
_KINDS: Final = tuple(Outcome)
_KIND_CODE: Final = {k: i for i, k in enumerate(_KINDS)}
#: dtype of Capture.errors (plus ``t_host_ns`` when decoded from a log file).
ERROR_DTYPE: Final = np.dtype([("offset", "<i8"), ("kind", "U13"), ("seq", "<i2"),
                               ("msg_id", "<i2"), ("version", "<i2")])


def _crc_table() -> np.ndarray:
    t = np.arange(256, dtype=np.uint32)
    for _ in range(8):
        t = np.where(t & 1, (t >> 1) ^ np.uint32(0xEDB88320), t >> 1).astype(np.uint32)
    return t


_T: Final = _crc_table()


@cache
def _position_tables(n: int) -> tuple[np.ndarray, int, tuple[int, ...]]:
    """For n-byte frames: TT with crc32(d) == C ^ XOR_i TT[i][d[i]], C for our version,
    and C for versions 0..15 (the linear part does not depend on the initial value)."""
    tt = np.empty((n, 256), np.uint32)
    row = _T.copy()
    for i in range(n - 1, -1, -1):
        tt[i] = row
        row = _T[row & 0xFF] ^ (row >> 8)
    zeros = bytes(n)
    consts = tuple(zlib.crc32(zeros, zlib.crc32(bytes([v]))) for v in range(16))
    return tt, consts[PROTOCOL_VERSION], consts


def message_dtype(spec: MessageSpec, host_time: bool = False) -> np.dtype[Any]:
    """The structured dtype of a message's rows in a :class:`Capture`.

    ``offset`` (stream offset of the frame's first byte), ``seq`` (the frame's),
    then ``t_host_ns`` when decoded from a log file, then the raw fields under
    their attribute names (the catalogue name, with a trailing underscore where
    it collides: ``ACK`` has ``seq_``), arrays as subarrays; a bytes tail
    ``text`` becomes ``text`` (``S<max>``) and ``text_len``.
    """
    items: list[Any] = [("offset", "<i8"), ("seq", "u1")]
    if host_time:
        items.append(("t_host_ns", "<i8"))
    pay = spec.payload_dtype()
    pay_fields: Mapping[str, Any] = pay.fields or {}
    items += [(spec.by_name[name].attr, pay_fields[name][0]) for name in pay.names or ()]
    tail = spec.tail
    if tail is not None:
        items += [(tail.attr, f"S{tail.count}"), (tail.attr + "_len", "u1")]
    return np.dtype(items)


class Capture:
    """A decoded capture: one structured array per message type, errors, counters."""

    def __init__(self, arrays: dict[str, np.ndarray], errors: np.ndarray,
                 counters: dict[str, int], host_time: bool, pending_bytes: int,
                 protocol_version: int | None, catalogue_hash: int | None) -> None:
        self._arrays = arrays
        self.errors = errors
        self.counters = counters
        self.host_time = host_time
        self.pending_bytes = pending_bytes
        self.protocol_version = protocol_version
        self.catalogue_hash = catalogue_hash

    def __getitem__(self, name: str) -> np.ndarray:
        """The rows of one message type, in stream order (empty if none was received)."""
        arr = self._arrays.get(name)
        if arr is None:
            return np.empty(0, message_dtype(message_spec(name), self.host_time))
        return arr

    def __contains__(self, name: object) -> bool:
        return name in self._arrays

    def names(self) -> list[str]:
        """The message types present, in catalogue order."""
        return [n for n in MESSAGES if n in self._arrays]

    def scaled(self, name: str, field: str) -> np.ndarray:
        """A field's engineering values, ``raw * scale + offset`` (float64)."""
        spec = message_spec(name)
        f = spec.by_name.get(field)
        if f is None or f.is_tail:
            raise UnexpectedFieldError(name, field, "no such numeric field")
        return self[name][f.attr] * f.scale + f.offset

    def tails(self, name: str) -> list[bytes]:
        """The bytes tail of each row of a message with one (``TEXT.text``), exactly."""
        spec = message_spec(name)
        tail = spec.tail
        if tail is None:
            raise UnexpectedFieldError(name, "(tail)", "the message has no bytes tail")
        arr = self[name]
        raw = np.ascontiguousarray(arr[tail.attr]).view(np.uint8).reshape(len(arr), tail.count)
        return [bytes(raw[i, :n]) for i, n in enumerate(arr[tail.attr + "_len"].tolist())]

    def __len__(self) -> int:
        return sum(len(a) for a in self._arrays.values())

    def __repr__(self) -> str:
        body = ", ".join(f"{n}: {len(a)}" for n, a in self._arrays.items())
        return f"Capture({body}; errors: {len(self.errors)})"


def _cobs_crc_block(a: np.ndarray, starts: np.ndarray, L: int, n: int,
                    tt: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """COBS-decode k frames of L encoded bytes starting at ``starts``, column by column.

    ``rem`` counts the bytes to the next code byte of each frame; a code byte
    decodes to 0x00 and reloads ``rem`` with its value. Frames hold no 0x00
    (they were cut at them), so every byte is >= 1 and uint8 never wraps. A
    frame is valid COBS when its last block ends exactly at its end.
    Returns (decoded bytes as an (L-1, k) array, COBS-valid mask, CRC accumulator).
    """
    k = len(starts)
    enc = np.ascontiguousarray(sliding_window_view(a, L)[starts].T)    # (L, k)
    rem = enc[0] - np.uint8(1)
    dec = np.empty((n, k), np.uint8)
    acc = np.zeros(k, np.uint32)
    tmp = np.empty(k, np.uint32)
    isc = np.empty(k, bool)
    hit = np.empty(k, np.uint8)
    for c in range(1, L):
        row = enc[c]
        np.equal(rem, 0, out=isc)
        np.multiply(row, isc, out=hit)          # the code byte's value where one is due
        np.subtract(row, hit, out=dec[c - 1])   # data bytes pass, code bytes become 0x00
        rem += hit
        rem -= 1
        if tt is not None:
            np.take(tt[c - 1], dec[c - 1], out=tmp)
            acc ^= tmp
    return dec, rem == 0, acc


#: The C helper's cobs_rows (see _fastdecode.c), or None: the numpy passes then do
#: its work, with the same outcome (the tests run both).
_cobs_rows: Callable[[Any, np.ndarray, int], tuple[bytes, bytes, bytes]] | None = \
    None if _FAST is None else _FAST.cobs_rows


def _helper_block(rows: Callable[[Any, np.ndarray, int], tuple[bytes, bytes, bytes]],
                  a: np.ndarray, starts: np.ndarray, L: int, n: int, ours: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What :func:`_cobs_crc_block` returns, from the C helper: one call for the
    block, the decoded frames as rows (returned as the transposed view)."""
    dec, ok, crc = rows(a, starts, L)
    k = len(starts)
    acc = np.frombuffer(crc, np.uint32) ^ np.uint32(ours)
    return (np.frombuffer(dec, np.uint8).reshape(k, n).T, np.frombuffer(ok, np.bool_),
            acc)


def _c_block(a: np.ndarray, starts: np.ndarray, L: int, n: int, ours: int
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """What :func:`_cobs_crc_block` returns, for a few frames that all decode and pass
    the CRC, frame by frame in C; None if any does not (the numpy pass judges them)."""
    mv = a.data   # a is the 1-D uint8 view of the capture
    try:
        raws = [_cobs_decode(bytes(mv[s:s + L])) for s in starts.tolist()]
    except _CobsDecodeError:
        return None
    crc = zlib.crc32
    if any(len(r) != n or crc(r, CRC_INIT) != CRC_RESIDUE for r in raws):
        return None
    k = len(raws)
    dec = np.frombuffer(b"".join(raws), np.uint8).reshape(k, n).T
    return dec, np.ones(k, bool), np.full(k, ours ^ CRC_RESIDUE, np.uint32)


#: The C helper's scan (see _fastdecode.c): every healthy frame of a capture
#: straight into its message's rows, the rest left to the numpy passes; None
#: where the helper is not built (the numpy passes then judge every frame, with
#: the same outcome: the tests run both).
_scan: Callable[..., tuple[Any, ...]] | None = None if _FAST is None else _FAST.scan

# scan plan columns (P_KNOWN... in _fastdecode.c)
_PLAN_COLS: Final = 8


@cache
def _scan_plan(host_time: bool, only: frozenset[int] | None) -> bytes:
    """Per message id, where scan puts a frame's values in its row: known, wanted,
    itemsize, payload position, fixed payload bytes, most tail bytes, position of
    the tail length, position of t_host_ns (-1 without), as int32 (256 rows)."""
    plan = np.zeros((256, _PLAN_COLS), np.int32)
    for spec in MESSAGES.values():
        dt = message_dtype(spec, host_time)
        f = dt.fields or {}
        tail = spec.tail
        # the layout _assemble writes: offset, seq, [t_host_ns], payload, [tail, its length]
        if f["offset"][1] != 0 or f["seq"][1] != 8 or spec.max_tail != (tail.count if tail
                                                                       else 0):
            raise AssertionError(f"{spec.name}: row layout not as scan writes it")
        pay = f[spec.fields[0].attr][1] if spec.fields else dt.itemsize
        plan[spec.msg_id] = (1, only is None or spec.msg_id in only, dt.itemsize, pay,
                             spec.fixed_size, spec.max_tail,
                             f[tail.attr + "_len"][1] if tail is not None else 0,
                             f["t_host_ns"][1] if host_time else -1)
    return plan.tobytes()


def _error_dtype(host_time: bool) -> np.dtype[Any]:
    return ERROR_DTYPE if not host_time else np.dtype([*ERROR_DTYPE.descr,
                                                       ("t_host_ns", "<i8")])


def _decode_scan(scan: Callable[..., tuple[Any, ...]], buf: Any, segs: np.ndarray,
                 host_time: bool, only: frozenset[int] | None) -> Capture:
    """:func:`_decode`'s capture from the C helper's one pass: the healthy frames'
    rows as it builds them; every other frame judged by :func:`_decode` on a
    stream of those frames alone (each is judged on its own bytes), its offsets
    and receive times mapped back. Sequence gaps are the helper's, counted over
    every frame with a good CRC in stream order, as :func:`_assemble` counts them."""
    rows, other, o_off, o_t, frames_ok, seq_gaps, pending = scan(
        buf, segs, _scan_plan(host_time, only), host_time)
    arrays = {MESSAGES_BY_ID[mid].name: np.frombuffer(rows[mid], message_dtype(
        MESSAGES_BY_ID[mid], host_time)) for mid in sorted(rows)}
    counters = {"frames_ok": frames_ok, "cobs_errors": 0, "too_short": 0, "oversize": 0,
                "crc_errors": 0, "wrong_version": 0, "unknown_id": 0, "bad_length": 0,
                "seq_gaps": seq_gaps}
    if not other:
        return Capture(arrays, np.empty(0, _error_dtype(host_time)), counters, host_time,
                       pending, None, None)
    offs = np.frombuffer(o_off, np.int64)
    ends = np.flatnonzero(np.frombuffer(other, np.uint8) == 0) + 1
    sub = _decode(other, ends if host_time else None,
                  np.frombuffer(o_t, np.int64) if host_time else None, only)
    starts = np.empty(len(ends), np.int64)
    starts[0] = 0
    starts[1:] = ends[:-1]

    def real(off: np.ndarray) -> np.ndarray:
        return offs[np.searchsorted(starts, off)]

    errors = sub.errors.copy()
    errors["offset"] = real(errors["offset"])
    for name in sub.names():       # none where the two agree on what is healthy
        extra = sub[name].copy()
        extra["offset"] = real(extra["offset"])
        if name in arrays:
            both = np.concatenate([arrays[name], extra])
            extra = both[np.argsort(both["offset"], kind="stable")]
        arrays[name] = extra
    arrays = {n: arrays[n] for n in sorted(arrays, key=lambda n: message_spec(n).msg_id)}
    counters.update({k: v for k, v in sub.counters.items() if k not in ("frames_ok",
                                                                        "seq_gaps")})
    counters["frames_ok"] += sub.counters["frames_ok"]
    return Capture(arrays, errors, counters, host_time, pending, None, None)


class _Collector:
    def __init__(self) -> None:
        self.err_idx: list[np.ndarray] = []
        self.err_kind: list[np.ndarray] = []
        self.err_seq: list[np.ndarray] = []
        self.err_id: list[np.ndarray] = []
        self.err_ver: list[np.ndarray] = []
        self.valid_idx: list[np.ndarray] = []
        self.valid_seq: list[np.ndarray] = []
        # Frames are named by their index into the decoder's ``starts``.
        # per id: (frame indices, decoded seq/id/payload rows as (bytes, k), tail length)
        self.msgs: dict[int, list[tuple[np.ndarray, np.ndarray, int]]] = {}

    def error(self, idx: np.ndarray, kind: Outcome, seq: np.ndarray | None = None,
              msg_id: np.ndarray | None = None, version: np.ndarray | None = None) -> None:
        if len(idx) == 0:
            return
        k = len(idx)
        self.err_idx.append(idx)
        self.err_kind.append(np.full(k, _KIND_CODE[kind], np.uint8))
        neg = np.full(k, -1, np.int16)
        self.err_seq.append(neg if seq is None else seq.astype(np.int16))
        self.err_id.append(neg if msg_id is None else msg_id.astype(np.int16))
        self.err_ver.append(neg if version is None else version.astype(np.int16))


def _judge_group(a: np.ndarray, starts: np.ndarray, frames: np.ndarray, L: int,
                 col: _Collector) -> None:
    """Judge the frames (indices into ``starts``) whose encoded length is L."""
    n = L - 1
    tt: np.ndarray | None = None
    consts: tuple[int, ...] = ()
    ours = 0
    if n >= MIN_FRAME:
        tt, ours, consts = _position_tables(n)
    for b0 in range(0, len(frames), _BLOCK):
        ix = frames[b0:b0 + _BLOCK]
        rows = _cobs_rows
        if rows is not None:
            dec, ok, acc = _helper_block(rows, a, starts[ix], L, n, ours)
        else:
            few = _c_block(a, starts[ix], L, n, ours) \
                if tt is not None and len(ix) <= _SMALL else None
            dec, ok, acc = few if few is not None else _cobs_crc_block(a, starts[ix], L, n,
                                                                       tt)
        if not ok.all():
            col.error(ix[~ok], Outcome.COBS)
            ix, dec, acc = ix[ok], dec[:, ok], acc[ok]
        if n < MIN_FRAME:
            col.error(ix, Outcome.TOO_SHORT)
            continue
        good = acc == np.uint32(ours ^ CRC_RESIDUE)
        if not good.all():
            bad = ~good
            bacc, bix, bdec = acc[bad], ix[bad], dec[:2, bad]
            ver = np.full(len(bacc), -1, np.int16)
            for v, cv in enumerate(consts):
                if v != PROTOCOL_VERSION:
                    ver[bacc == np.uint32(cv ^ CRC_RESIDUE)] = v
            wv = ver >= 0
            col.error(bix[~wv], Outcome.CRC)
            col.error(bix[wv], Outcome.WRONG_VERSION, bdec[0, wv], bdec[1, wv], ver[wv])
            ix, dec = ix[good], dec[:, good]
        if len(ix) == 0:
            continue
        seqs, ids = dec[0], dec[1]
        col.valid_idx.append(ix)
        col.valid_seq.append(seqs)
        present = np.flatnonzero(np.bincount(ids, minlength=256))
        for mid in present.tolist():
            sel = ids == mid if len(present) > 1 else None
            fix = ix if sel is None else ix[sel]
            spec = MESSAGES_BY_ID.get(mid)
            if spec is None:
                col.error(fix, Outcome.UNKNOWN_ID, seqs if sel is None else seqs[sel],
                          np.full(len(fix), mid))
                continue
            lo = spec.fixed_size + MIN_FRAME
            if not (n == lo or (spec.max_tail and lo < n <= lo + spec.max_tail)):
                col.error(fix, Outcome.BAD_LENGTH, seqs if sel is None else seqs[sel],
                          np.full(len(fix), mid))
                continue
            body = dec[:n - 4] if sel is None else dec[:n - 4, sel]
            col.msgs.setdefault(mid, []).append((fix, body, n - lo))


def _decode(data: bytes | bytearray | memoryview, rec_ends: np.ndarray | None,
            rec_times: np.ndarray | None, only: frozenset[int] | None) -> Capture:
    a = np.frombuffer(data, np.uint8)
    z = np.flatnonzero(a == 0)
    col = _Collector()
    pending = len(a) - (int(z[-1]) + 1 if len(z) else 0)
    starts = np.empty(len(z), np.int64)
    if len(z):
        starts[0] = 0
        starts[1:] = z[:-1] + 1
    lens = z - starts
    over = lens > MAX_COLLECTED
    if over.any():
        col.error(np.flatnonzero(over), Outcome.OVERSIZE)
    cand = np.flatnonzero((lens > 0) & ~over)
    clens = lens[cand].astype(np.uint8)
    order = np.argsort(clens, kind="stable")
    slens = clens[order]
    bounds = np.flatnonzero(np.diff(slens)) + 1
    for g0, g1 in zip([0, *bounds.tolist()], [*bounds.tolist(), len(slens)], strict=True):
        if g1 > g0:
            _judge_group(a, starts, cand[order[g0:g1]], int(slens[g0]), col)
    # each frame's receive time is that of the record holding its delimiter
    t_frame = None
    if rec_ends is not None and rec_times is not None:
        t_frame = rec_times[np.searchsorted(rec_ends, z, side="right")]
    return _assemble(col, starts, t_frame, pending, only)


def _ascending(x: np.ndarray) -> bool:
    return bool((x[1:] > x[:-1]).all())


def _cat(parts: list[np.ndarray], dtype: Any) -> np.ndarray:
    return np.concatenate(parts) if parts else np.empty(0, dtype)


def _assemble(col: _Collector, starts: np.ndarray, t_frame: np.ndarray | None,
              pending: int, only: frozenset[int] | None) -> Capture:
    host_time = t_frame is not None
    arrays: dict[str, np.ndarray] = {}
    frames_ok = 0
    for mid in sorted(col.msgs):
        spec = MESSAGES_BY_ID[mid]
        groups = col.msgs[mid]
        frames_ok += sum(len(g[0]) for g in groups)
        if only is not None and mid not in only:
            continue
        dt = message_dtype(spec, host_time)
        total = sum(len(g[0]) for g in groups)
        out = np.zeros(total, dt)
        rows = out.view(np.uint8).reshape(total, dt.itemsize)
        first = spec.fields[0].attr if spec.fields else None
        pay_pos = dt.fields[first][1] if first is not None and dt.fields else dt.itemsize
        fixed = spec.fixed_size
        tail = spec.tail
        i = 0
        for fix, body, tail_len in groups:
            k = len(fix)
            out["offset"][i:i + k] = starts[fix]
            if t_frame is not None:
                out["t_host_ns"][i:i + k] = t_frame[fix]
            out["seq"][i:i + k] = body[0]
            # payload bytes straight into the packed rows, all columns in one copy
            rows[i:i + k, pay_pos:pay_pos + fixed] = body[2:2 + fixed].T
            if tail is not None:
                for j in range(tail_len):
                    rows[i:i + k, pay_pos + fixed + j] = body[2 + fixed + j]
                out[tail.attr + "_len"][i:i + k] = tail_len
            i += k
        if len(groups) > 1 and not _ascending(out["offset"]):
            out = out[np.argsort(out["offset"], kind="stable")]
        arrays[spec.name] = out
    # Sequence gaps over every frame with a valid CRC, in stream order.
    voff = _cat(col.valid_idx, np.int64)
    vseq = _cat(col.valid_seq, np.uint8)
    if len(col.valid_idx) > 1 and not _ascending(voff):
        # frame indices are unique: scattered into stream order, not sorted
        by_frame = np.full(len(starts), -1, np.int16)
        by_frame[voff] = vseq
        s = by_frame[by_frame >= 0]
    else:
        s = vseq.astype(np.int16)
    seq_gaps = int(((s[1:] - s[:-1] - 1) & 0xFF).sum()) if len(s) > 1 else 0
    edt = _error_dtype(host_time)
    eidx = _cat(col.err_idx, np.int64)
    errors = np.empty(len(eidx), edt)
    codes = _cat(col.err_kind, np.uint8)
    if len(eidx):
        order = np.argsort(eidx, kind="stable")
        eidx = eidx[order]
        errors["offset"] = starts[eidx]
        errors["kind"] = np.array([k.value for k in _KINDS])[codes[order]]
        errors["seq"] = _cat(col.err_seq, np.int16)[order]
        errors["msg_id"] = _cat(col.err_id, np.int16)[order]
        errors["version"] = _cat(col.err_ver, np.int16)[order]
        codes = codes[order]
        if t_frame is not None:
            errors["t_host_ns"] = t_frame[eidx]
    per_kind = np.bincount(codes, minlength=len(_KINDS)) if len(codes) else \
        np.zeros(len(_KINDS), np.int64)
    by_kind = {k: int(per_kind[i]) for i, k in enumerate(_KINDS)}
    counters = {
        "frames_ok": frames_ok,
        "cobs_errors": by_kind[Outcome.COBS],
        "too_short": by_kind[Outcome.TOO_SHORT],
        "oversize": by_kind[Outcome.OVERSIZE],
        "crc_errors": by_kind[Outcome.CRC],
        "wrong_version": by_kind[Outcome.WRONG_VERSION],
        "unknown_id": by_kind[Outcome.UNKNOWN_ID],
        "bad_length": by_kind[Outcome.BAD_LENGTH],
        "seq_gaps": seq_gaps,
    }
    return Capture(arrays, errors, counters, host_time, pending, None, None)


def decode_log(source: bytes | bytearray | memoryview | str | os.PathLike[str], *,
               messages: Iterable[str] | None = None, check_catalogue: bool = True) -> Capture:
    """Decode a whole capture into numpy structured arrays, one per message type.

    ``source`` is the raw received byte stream (``bytes``), or the path of a
    rotorlink log (:class:`~rotorlink.protocol.LogWriter`), whose rows then carry
    ``t_host_ns``, the host receive time. ``messages`` limits the arrays built
    (counters always cover every frame). A log recorded with another catalogue
    raises :class:`CatalogueMismatch` unless ``check_catalogue=False``. Bytes
    after the last delimiter are an unfinished frame: ``Capture.pending_bytes``.
    """
    only = None if messages is None else frozenset(message_spec(m).msg_id for m in messages)
    scan = _scan
    if isinstance(source, bytes | bytearray | memoryview):
        if scan is not None:
            whole = np.array([[0, memoryview(source).nbytes, -1, 0]], np.int64)
            return _decode_scan(scan, source, whole, False, only)
        return _decode(source, None, None, only)
    reader = LogReader(source)
    h = reader.header
    if check_catalogue and (h.protocol_version, h.catalogue_hash) != (PROTOCOL_VERSION,
                                                                      CATALOGUE_HASH):
        raise CatalogueMismatch(PROTOCOL_VERSION, CATALOGUE_HASH, h.protocol_version,
                                h.catalogue_hash)
    if scan is not None:
        buf, segs = reader.segments()
        cap = _decode_scan(scan, buf, segs, True, only)
    else:
        data, ends, times = reader.stream()
        cap = _decode(data, ends, times, only)
    cap.protocol_version = h.protocol_version
    cap.catalogue_hash = h.catalogue_hash
    return cap
