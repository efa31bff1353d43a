"""Framing (SPEC.md sections 1 and 2): the encoder and the streaming decoder."""

from __future__ import annotations

import importlib
import zlib
from collections.abc import Callable, Iterable
from enum import StrEnum
from itertools import pairwise, repeat
from operator import call, itemgetter
from types import ModuleType
from typing import TYPE_CHECKING, Any, Final

from cobs.cobs import DecodeError as _CobsDecodeError
from cobs.cobs import decode as _cobs_decode
from cobs.cobs import encode as _cobs_encode

from rotorlink.protocol.catalogue import (
    MESSAGES,
    PROTOCOL_VERSION,
    MessageSpec,
    message_spec,
)
from rotorlink.protocol.errors import ProtocolError, SequenceError, UnknownMessageError
from rotorlink.protocol.message import Message, check_fields
from rotorlink.protocol.messages import BY_ID

__all__ = [
    "COUNTERS",
    "CRC_INIT",
    "CRC_RESIDUE",
    "MAX_COLLECTED",
    "MIN_FRAME",
    "DecodeError",
    "Encoder",
    "Outcome",
    "StreamDecoder",
    "decode_frame",
    "encode_frame",
    "encode_message",
    "frame_crc",
]

#: Most bytes a receiver collects for one frame (COBS of the 246-byte maximum).
MAX_COLLECTED: Final = 247
#: Fewest bytes of a decoded frame: seq, id, CRC.
MIN_FRAME: Final = 6
#: zlib.crc32 state after the implicit protocol version byte.
CRC_INIT: Final = zlib.crc32(bytes([PROTOCOL_VERSION]))
#: zlib.crc32 of any frame followed by its own little-endian CRC-32.
CRC_RESIDUE: Final = 0x2144DF1C
_OTHER_VERSIONS: Final = tuple((v, zlib.crc32(bytes([v]))) for v in range(16)
                               if v != PROTOCOL_VERSION)

#: The decoder's counters, in the order the vectors list them.
COUNTERS: Final = ("frames_ok", "cobs_errors", "too_short", "oversize", "crc_errors",
                   "wrong_version", "unknown_id", "bad_length", "seq_gaps")


class Outcome(StrEnum):
    """Why a frame was not delivered (SPEC.md section 2); compares equal to its name."""

    OVERSIZE = "OVERSIZE"
    COBS = "COBS"
    TOO_SHORT = "TOO_SHORT"
    CRC = "CRC"
    WRONG_VERSION = "WRONG_VERSION"
    UNKNOWN_ID = "UNKNOWN_ID"
    BAD_LENGTH = "BAD_LENGTH"


class DecodeError:
    """A frame the receiver rejected: an event in the decoder's output, not an exception.

    ``kind`` is the :class:`Outcome`; ``data`` the bytes collected for the frame
    (at most 247, without the delimiter); ``seq`` and ``msg_id`` are set when the
    CRC checked out (UNKNOWN_ID, BAD_LENGTH, WRONG_VERSION), so a board can NACK
    the frame; ``version`` is the protocol version a WRONG_VERSION frame checks under.
    """

    __slots__ = ("data", "kind", "msg_id", "seq", "version")

    def __init__(self, kind: Outcome, data: bytes = b"", seq: int | None = None,
                 msg_id: int | None = None, version: int | None = None) -> None:
        self.kind = kind
        self.data = data
        self.seq = seq
        self.msg_id = msg_id
        self.version = version

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DecodeError):
            return NotImplemented
        return (self.kind, self.data, self.seq, self.msg_id, self.version) == (
            other.kind, other.data, other.seq, other.msg_id, other.version)

    def __hash__(self) -> int:
        return hash((self.kind, self.data, self.seq, self.msg_id, self.version))

    def __repr__(self) -> str:
        extra = "".join(f", {k}={getattr(self, k)!r}" for k in ("seq", "msg_id", "version")
                        if getattr(self, k) is not None)
        return f"DecodeError({self.kind.value}, {len(self.data)} bytes{extra})"


def frame_crc(seq: int, msg_id: int, payload: bytes) -> int:
    """The CRC of a frame (SPEC.md section 1)."""
    return zlib.crc32(bytes((seq, msg_id)) + payload, CRC_INIT)


def _pack(spec: MessageSpec, seq: int, values: list[Any]) -> bytes:
    """The unencoded frame: seq, id, payload, CRC."""
    if spec.max_tail:
        body = (bytes((seq, spec.msg_id)) + spec.payload_struct.pack(*values[:-1])
                + values[-1])
    else:
        body = bytes((seq, spec.msg_id)) + spec.payload_struct.pack(*values)
    return body + zlib.crc32(body, CRC_INIT).to_bytes(4, "little")


def _spec_of(message: str | type[Message] | MessageSpec) -> MessageSpec:
    if isinstance(message, MessageSpec):
        return message
    if isinstance(message, str):
        return message_spec(message)
    if isinstance(message, type) and issubclass(message, Message) and message.name:
        return message.spec
    raise UnknownMessageError(f"{message!r} is not a message name or message class")


def encode_frame(message: str | type[Message] | MessageSpec, seq: int, /,
                 **fields: Any) -> bytes:
    """One frame as it goes on the wire (COBS-encoded, with its 0x00 delimiter)."""
    spec = _spec_of(message)
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= 255:
        raise SequenceError(f"{spec.name}: seq {seq!r} is not an integer in 0..255")
    return _cobs_encode(_pack(spec, seq, check_fields(spec, fields))) + b"\0"


def encode_message(msg: Message, seq: int | None = None) -> bytes:
    """The wire bytes of a message object (with its own seq unless ``seq`` is given)."""
    spec = msg.spec
    s = msg[0] if seq is None else seq
    if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s <= 255:
        raise SequenceError(f"{spec.name}: seq {s!r} is not an integer in 0..255")
    if len(msg) < 2 or msg[1] != spec.msg_id:
        raise ProtocolError(f"{spec.name}: not a message tuple (seq, msg_id, values...)")
    # values are checked again: a message may have been built from a bare tuple
    return _cobs_encode(_pack(spec, s, check_fields(spec, msg.to_dict()))) + b"\0"


class Encoder:
    """Encodes messages for one direction of a link; owns that direction's sequence number."""

    def __init__(self, first_seq: int = 0) -> None:
        if isinstance(first_seq, bool) or not isinstance(first_seq, int) \
                or not 0 <= first_seq <= 255:
            raise SequenceError(f"first seq {first_seq!r} is not an integer in 0..255")
        self._seq = first_seq

    @property
    def next_seq(self) -> int:
        """The sequence number the next :meth:`encode` will use."""
        return self._seq

    def encode(self, message: str | type[Message] | Message, /, **fields: Any) -> bytes:
        """Wire bytes of one message with the next sequence number.

        ``message`` is a name (``"IMU"``), a class (``messages.IMU``) with the raw
        field values as keywords, or a message object (its own seq is replaced).
        Values are checked: a bad one raises a :class:`FieldError` naming the field.
        """
        seq = self._seq
        if isinstance(message, Message):
            if fields:
                raise ProtocolError("Encoder.encode: give a message object or field values, "
                                    "not both")
            out = encode_message(message, seq)
        else:
            out = encode_frame(message, seq, **fields)
        self._seq = (seq + 1) & 0xFF
        return out

    @staticmethod
    def encode_frame(message: str | type[Message] | MessageSpec, seq: int, /,
                     **fields: Any) -> bytes:
        """Wire bytes with an explicit sequence number (the encoder's own is untouched)."""
        return encode_frame(message, seq, **fields)


# Decoder table, indexed by id: (frame length or -1 for a tail message, class, unpack,
# spec, iter_unpack).
_Entry = tuple[int, type[Message], Any, MessageSpec, Any]
_TABLE: list[_Entry | None] = [None] * 256
for _spec in MESSAGES.values():
    _TABLE[_spec.msg_id] = ((-1 if _spec.max_tail else _spec.frame_size), BY_ID[_spec.msg_id],
                            _spec.frame_struct.unpack, _spec, _spec.frame_struct.iter_unpack)
del _spec


# Per id: the raw length of a fixed-size message (0 for a tail message or an unknown
# id: no frame has length 0, so those never compare equal), its class, its unpack.
_FIXED_LEN: Final = bytes(e[0] if e is not None and e[0] > 0 else 0 for e in _TABLE)
_CLS: Final = tuple(e[1] if e is not None else None for e in _TABLE)
_UNPACK: Final = tuple(e[2] if e is not None else None for e in _TABLE)
_call: Final[Callable[..., Any]] = call
_BULK_MIN: Final = 4
_RAMP: Final = bytes(range(256))
_first = itemgetter(0)
_second = itemgetter(1)


# _fastdecode.feed(decoder, data): a list, (list, rest) or None (see _fastdecode.c)
_FastFeed = Callable[["StreamDecoder", bytes], Any]


def _load_fast() -> ModuleType | None:
    """The C helper (``_fastdecode.c``, ``make proto-ext``), set up with this
    catalogue's layouts; None where it is not built (the pure-Python paths then do
    its work, with the same results: the tests run both)."""
    try:
        mod = importlib.import_module("rotorlink.protocol._fastdecode")
    except ImportError:
        return None
    if not all(hasattr(mod, a) for a in ("State", "scan", "cobs_rows", "method", "field")):
        return None     # built from an older source: make proto-ext rebuilds it
    mod.setup(CRC_INIT, CRC_RESIDUE, [
        (s.msg_id, BY_ID[s.msg_id], s.frame_size, s.payload_struct.format)
        for s in MESSAGES.values() if not s.max_tail])
    return mod


_FAST: Final = _load_fast()
#: The C helper's feed, or None (the tests set it, and StreamDecoder.feed, to run
#: the Python paths).
_fast_feed: _FastFeed | None = None if _FAST is None else _FAST.feed


def _decode_all(parts: list[bytes]) -> tuple[list[bytes], set[int]] | None:
    """Every part COBS-decoded, if every one is a frame of 6..246 bytes with a good CRC,
    and the set of their lengths.

    The common case of a healthy link, checked with C-level loops only; None
    sends the caller down the frame-by-frame path, which judges each one.
    """
    try:
        raws = list(map(_cobs_decode, parts))
    except _CobsDecodeError:
        return None
    if list(map(zlib.crc32, raws, repeat(CRC_INIT, len(raws)))).count(CRC_RESIDUE) != len(raws):
        return None
    lens = set(map(len, raws))
    if min(lens) < MIN_FRAME or max(lens) > MAX_COLLECTED - 1:
        return None
    return raws, lens


def _judge_bad_crc(raw: bytes, data: bytes) -> DecodeError:
    for v, init in _OTHER_VERSIONS:
        if zlib.crc32(raw, init) == CRC_RESIDUE:
            return DecodeError(Outcome.WRONG_VERSION, data, raw[0], raw[1], v)
    return DecodeError(Outcome.CRC, data)


def _tail_message(ent: _Entry, raw: bytes) -> Message | None:
    spec = ent[3]
    n = len(raw)
    lo = spec.fixed_size + 6
    if not lo <= n <= lo + spec.max_tail:
        return None
    fixed = spec.payload_struct.unpack_from(raw, 2)
    return ent[1]((raw[0], raw[1], *fixed, bytes(raw[lo - 4:n - 4])))


# Where the helper is built, the decoder's state (_pend, _over, _expected,
# frames_ok, seq_gaps) is a C struct, its base class: the helper reads and moves
# it with no dict lookup and no bytes object per read; the Python paths see the
# same attributes with the same values.
_StateBase = object if TYPE_CHECKING or _FAST is None else _FAST.State


_STATE_ATTRS: Final = ("_pend", "_over", "_expected", "frames_ok", "seq_gaps")


def _as_bytes(data: object) -> bytes:
    if not isinstance(data, bytes | bytearray | memoryview):
        raise ProtocolError(f"StreamDecoder.feed takes bytes, not {type(data).__name__}")
    return bytes(data)


class StreamDecoder(_StateBase):
    """Turns a received byte stream into messages and error events (SPEC.md section 2).

    Feed it bytes in chunks of any size; it keeps at most 247 bytes between
    calls, whatever the input. Counters (attributes, and :meth:`counters`):
    ``frames_ok, cobs_errors, too_short, oversize, crc_errors, wrong_version,
    unknown_id, bad_length, seq_gaps``.
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget buffered bytes, counters and the expected sequence number."""
        self._pend = b""
        self._over = False
        self._expected = -1
        self.frames_ok = 0
        self.cobs_errors = 0
        self.too_short = 0
        self.oversize = 0
        self.crc_errors = 0
        self.wrong_version = 0
        self.unknown_id = 0
        self.bad_length = 0
        self.seq_gaps = 0

    def __getstate__(self) -> dict[str, Any]:
        # where the C helper is built part of the state lives outside __dict__: a
        # copy or a pickle carries all of it
        state = dict(self.__dict__)
        state.update({k: getattr(self, k) for k in _STATE_ATTRS})
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        for k, v in state.items():
            setattr(self, k, v)

    def counters(self) -> dict[str, int]:
        """All nine counters by name."""
        return {k: getattr(self, k) for k in COUNTERS}

    @property
    def buffered(self) -> int:
        """Bytes held for the frame in progress (never more than 247)."""
        return len(self._pend)

    def feed(self, data: bytes | bytearray | memoryview) -> list[Message | DecodeError]:
        """Decode ``data``; return the messages and errors of every frame it completes."""
        # Where the C helper is built, this method is replaced by its ``method``
        # (see the end of this module), which takes every read it can (bytes, the
        # sequence known, no oversized frame in progress: every healthy fixed-size
        # frame in one call, stopping at any other frame for _resume to judge) and
        # hands any other read to this one, as _feed_py, with nothing changed.
        if type(data) is not bytes:
            data = _as_bytes(data)
        # Small reads (a CAN frame, a low-latency serial read) come in far more often
        # than frames end: a read without a delimiter only extends the frame in
        # progress, and one that completes a few healthy frames (the sequence known)
        # is judged by the same checks as the bulk path with no per-call set-up.
        # Anything else, or any doubt, goes to the general path below, which judges
        # the same bytes from the same state: nothing here changes state before
        # every frame of the read has passed.
        if 0 not in data:
            if not self._over:
                pend = self._pend + data
                if len(pend) > MAX_COLLECTED:
                    self._over = True
                    pend = pend[:MAX_COLLECTED]
                self._pend = pend
            return []
        exp = self._expected
        if exp >= 0 and not self._over:
            parts = (self._pend + data).split(b"\0")
            tail = parts.pop()
            if len(parts) < _BULK_MIN and len(tail) <= MAX_COLLECTED:
                # Inlined (a method call costs as much as a frame here): each frame
                # must be a fixed-size message of its catalogue length with a good
                # CRC, else the general path judges the same bytes, nothing having
                # changed.
                done: list[Message | DecodeError] = []
                gaps = 0
                try:
                    for part in parts:
                        raw = _cobs_decode(part)
                        mid = raw[1]
                        if len(raw) != _FIXED_LEN[mid] \
                                or zlib.crc32(raw, CRC_INIT) != CRC_RESIDUE:
                            break
                        s = raw[0]
                        gaps += (s - exp) & 0xFF
                        exp = (s + 1) & 0xFF
                        done.append(_CLS[mid](_UNPACK[mid](raw)))
                    else:
                        self._pend = tail
                        self._expected = exp
                        self.frames_ok += len(done)
                        self.seq_gaps += gaps
                        return done
                except (_CobsDecodeError, IndexError):
                    pass     # not COBS, or under two bytes: the general path judges it
        return self._general(data)

    _feed_py = feed

    def _resume(self, buf: bytes) -> list[Message | DecodeError]:
        """The rest of a read after the C helper stopped at a frame it does not
        deliver (an error, a tail message) or at a frame in progress longer than any
        frame: the general path judges that frame, the helper goes on after it."""
        out: list[Message | DecodeError] = []
        fast = _fast_feed
        while True:
            if fast is None or 0 not in buf:
                return out + self._general(buf)
            end = buf.index(0) + 1
            out += self._general(buf[:end])
            buf = buf[end:]
            r = fast(self, buf)
            if r is None:        # nothing changed: a frame in progress too long
                return out + self._general(buf)
            if type(r) is list:
                return out + r
            out += r[0]
            buf = r[1]

    def _general(self, data: bytes) -> list[Message | DecodeError]:
        """Every frame ``data`` completes, each judged (SPEC.md section 2)."""
        out: list[Message | DecodeError] = []
        errors_before = self._errors()
        if self._over:                       # discarding an oversized frame
            i = data.find(0)
            if i < 0:
                return out
            self._over = False
            self.oversize += 1
            out.append(DecodeError(Outcome.OVERSIZE, self._pend))
            self._pend = b""
            data = data[i + 1:]
        parts = (self._pend + data if self._pend else data).split(b"\0")
        tail = parts.pop()
        if len(tail) > MAX_COLLECTED:
            self._over = True
            self._pend = tail[:MAX_COLLECTED]
        else:
            self._pend = tail
        if not parts:
            return out
        if len(parts) >= _BULK_MIN:
            bulk = _decode_all(parts)
            if bulk is not None:
                self._deliver_valid(bulk[0], bulk[1], parts, out)
                self.frames_ok += len(out) - (self._errors() - errors_before)
                return out
        append = out.append
        decode = _cobs_decode
        cobs_error = _CobsDecodeError
        crc32 = zlib.crc32
        init = CRC_INIT
        residue = CRC_RESIDUE
        table = _TABLE
        priming = self._expected < 0
        exp = 0 if priming else self._expected
        gaps = 0
        # Hot loop: one COBS decode, one CRC, one unpack per good frame. A collected
        # run longer than 247 bytes never decodes to a frame of 6..246 bytes, so its
        # OVERSIZE verdict can wait for the rejection paths.
        for part in parts:
            if not part:
                continue
            try:
                raw = decode(part)
            except cobs_error:
                append(self._reject_cobs(part))
                continue
            if crc32(raw, init) == residue and 6 <= (n := len(raw)) <= 246:
                s = raw[0]
                gaps += (s - exp) & 0xFF
                exp = (s + 1) & 0xFF
                ent = table[raw[1]]
                if ent is not None and n == ent[0]:
                    append(ent[1](ent[2](raw)))   # a tuple subclass: cls(values)
                    continue
                append(self._judge_valid(ent, raw, part))
                continue
            append(self._reject(raw, part))
        if priming:
            first = next((e for e in out if isinstance(e, Message) or (
                e.kind in (Outcome.UNKNOWN_ID, Outcome.BAD_LENGTH))), None)
            if first is None:
                exp = -1
            else:   # the first valid frame after start adds nothing
                gaps -= (first[0] if isinstance(first, Message) else first.seq or 0) & 0xFF
        self._expected = exp
        self.frames_ok += len(out) - (self._errors() - errors_before)
        self.seq_gaps += gaps
        return out

    def _deliver_valid(self, raws: list[bytes], lens: set[int], parts: list[bytes],
                       out: list[Message | DecodeError]) -> None:
        """Deliver frames whose COBS, CRC and length (6..246) all checked out."""
        k = len(raws)
        joined = b""
        n = 0
        if len(lens) == 1:       # one length: seq and id columns are strided slices
            n = next(iter(lens))
            joined = b"".join(raws)
            seqs = joined[0::n]
            ids = joined[1::n]
        else:
            seqs = bytes(map(_first, raws))
            ids = bytes(map(_second, raws))
        exp = self._expected
        s0 = seqs[0]
        gaps = (s0 - exp) & 0xFF if exp >= 0 else 0
        if seqs != (_RAMP * (k // 256 + 2))[s0:s0 + k]:     # not consecutive: count
            gaps += sum((b - a - 1) & 0xFF for a, b in pairwise(seqs))
        self._expected = (seqs[-1] + 1) & 0xFF
        self.seq_gaps += gaps
        mid = ids[0]
        ent = _TABLE[mid]
        if ent is not None and n == ent[0] and ids.count(mid) == k:
            out.extend(map(ent[1], ent[4](joined)))     # one message type, one length
            return
        if bytes(map(_FIXED_LEN.__getitem__, ids)) == bytes(map(len, raws)):
            # every frame a fixed-size message of its length (a healthy board's mix):
            # unpack and build through C-level maps, no Python step per frame
            out.extend(map(_call, map(_CLS.__getitem__, ids),
                           map(_call, map(_UNPACK.__getitem__, ids), raws)))
            return
        append = out.append
        table = _TABLE
        for raw, part in zip(raws, parts, strict=True):
            ent = table[raw[1]]
            if ent is not None and len(raw) == ent[0]:
                append(ent[1](ent[2](raw)))
            else:
                append(self._judge_valid(ent, raw, part))

    def _errors(self) -> int:
        return (self.cobs_errors + self.too_short + self.oversize + self.crc_errors
                + self.wrong_version + self.unknown_id + self.bad_length)

    def _reject_cobs(self, part: bytes) -> DecodeError:
        if len(part) > MAX_COLLECTED:
            self.oversize += 1
            return DecodeError(Outcome.OVERSIZE, part[:MAX_COLLECTED])
        self.cobs_errors += 1
        return DecodeError(Outcome.COBS, part)

    def _reject(self, raw: bytes, part: bytes) -> DecodeError:
        if len(part) > MAX_COLLECTED:
            self.oversize += 1
            return DecodeError(Outcome.OVERSIZE, part[:MAX_COLLECTED])
        if len(raw) < MIN_FRAME:
            self.too_short += 1
            return DecodeError(Outcome.TOO_SHORT, part)
        err = _judge_bad_crc(raw, part)
        if err.kind is Outcome.CRC:
            self.crc_errors += 1
        else:
            self.wrong_version += 1
        return err

    def _judge_valid(self, ent: _Entry | None, raw: bytes, part: bytes) -> Message | DecodeError:
        """A frame with a good CRC that is not a fixed-size message of the right length."""
        if ent is None:
            self.unknown_id += 1
            return DecodeError(Outcome.UNKNOWN_ID, part, raw[0], raw[1])
        msg = _tail_message(ent, raw) if ent[0] < 0 else None
        if msg is None:
            self.bad_length += 1
            return DecodeError(Outcome.BAD_LENGTH, part, raw[0], raw[1])
        return msg

    def feed_iter(self, chunks: Iterable[bytes]) -> list[Message | DecodeError]:
        """Feed several chunks; return all their events in order."""
        out: list[Message | DecodeError] = []
        for c in chunks:
            out += self.feed(c)
        return out


def _install_fields(field: Callable[..., Any]) -> None:
    """Every message class's fields as the C helper's descriptors: the same values
    as the generated property(itemgetter(...)) ones, read in one C call."""
    for cls in BY_ID.values():
        for f in cls.spec.fields:
            doc = getattr(cls, f.attr).__doc__ if f.attr in cls.__dict__ else None
            setattr(cls, f.attr, field(f.index, f.count if f.is_array else 0, doc))


if _FAST is not None:
    # an instance method around a C function: a read costs no Python frame
    setattr(StreamDecoder, "feed", _FAST.method)   # noqa: B010 (a method, typed above)
    _install_fields(_FAST.field)


def decode_frame(frame: bytes) -> Message | DecodeError:
    """Decode one encoded frame (with or without its delimiter), without sequence tracking."""
    body = bytes(frame[:-1] if frame[-1:] == b"\0" else frame)
    if not body:
        raise ProtocolError("decode_frame: empty frame (receivers ignore these)")
    if 0 in body:
        raise ProtocolError(f"decode_frame: 0x00 at offset {body.index(0)} inside the frame "
                            "(more than one frame? use StreamDecoder)")
    return StreamDecoder().feed(body + b"\0")[0]

