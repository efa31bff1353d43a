"""The receive side of a Board session: bulk decode of each read, batches for
taps, typed samples for subscriptions (python-can keeps its `Notifier` and
listeners apart from the bus the same way).

Why in bulk: at 921600 baud a board sends about 2,500 frames a second, and a
host given a tenth of a core must keep up. So the reader decodes each read
as a whole: through `StreamDecoder.feed` where the protocol's C helper is
built (one C call decodes every healthy frame into its typed message), else
through this module's own C-level loops over the read (COBS, CRC, lengths,
seqs; messages built only when asked for), with the StreamDecoder judging
any read that holds anything else. It counts and routes by message id over
the batch's id column, and runs Python per frame only for the few replies a
session must act on
(ACK, NACK, TIMESYNC, HELLO, STATUS, TEXT) and for the frames a subscriber
asked for. A subscription queues whole batches; a `Sample` is built when
`get()` takes it, not when the frame arrives.

The batch API (used by `rotorlink log` and the forwarder):

    remove = board.add_batch_tap(callback)     # callback(batch: RxBatch)

is called in the reader thread once per read that completed at least one
frame (or that holds MAX_HELD bytes without a delimiter), with

- `batch.t_host_ns`: `time.time_ns()` when the read returned;
- `batch.data`: the received bytes up to and including this read's last
  0x00, behind the unfinished frame the previous read left: every frame
  exactly as received (encoded, valid or not). The concatenation of every
  batch's `data` is the received stream, minus what `handshake()` discarded
  and an unfinished last frame;
- `batch.messages`: the valid frames as typed messages, in order;
- `batch.errors`: the rejected frames (decode errors), in order;
- `batch.samples(names=None)`: `Sample`s with 64-bit board times;
- `batch.capture()`: the batch decoded into numpy arrays
  (`rotorlink.protocol.batch.Capture`), for a consumer that wants columns.
"""

from __future__ import annotations

import threading
import time
import zlib
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from itertools import compress
from operator import itemgetter, le
from typing import TYPE_CHECKING, NamedTuple, Protocol

from cobs.cobs import DecodeError as _CobsError
from cobs.cobs import decode as _cobs_decode

from rotorlink.protocol import codec as _codec
from rotorlink.protocol.catalogue import MESSAGES, message_spec
from rotorlink.protocol.codec import (
    CRC_INIT,
    CRC_RESIDUE,
    MAX_COLLECTED,
    DecodeError,
    StreamDecoder,
)
from rotorlink.protocol.message import Message
from rotorlink.protocol.messages import BY_ID

if TYPE_CHECKING:
    from rotorlink.protocol.batch import Capture

__all__ = ["MAX_HELD", "TIME_FIELD", "LinkCounters", "Receiver", "RxBatch", "Sample",
           "Subscription", "id_mask", "nearest"]

MAX_HELD = 4096
"""Bytes without a delimiter after which a batch carries them anyway
(garbage: no frame is that long), so a log still records them."""

_WRAP = 1 << 32
_HALF = 1 << 31

TIME_FIELD: dict[int, int] = {
    spec.msg_id: spec.by_name[f].index
    for spec in MESSAGES.values()
    for f in ("t_us", "t0_us")
    if f in spec.by_name
}
"""msg id -> tuple index of its u32 board timestamp (t_us, or t0_us)."""

_NAME = {spec.msg_id: spec.name for spec in MESSAGES.values()}
_msg_id = itemgetter(1)
_seq = itemgetter(0)
_RAMP = bytes(range(256)) * 2

# The fast path's tables, by id: the decoded length of a fixed-size message
# (0: unknown id, or a message with a bytes tail, which the fast path leaves
# to the StreamDecoder), its class and its unpack.
_CLASS: list[type[Message] | None] = [None] * 256
_UNPACK: list[Callable[[bytes], tuple[object, ...]] | None] = [None] * 256


def _tables() -> bytes:
    lens = bytearray(256)
    for spec in MESSAGES.values():
        if not spec.max_tail:
            lens[spec.msg_id] = spec.frame_size
            _CLASS[spec.msg_id] = BY_ID[spec.msg_id]
            _UNPACK[spec.msg_id] = spec.frame_struct.unpack
    return bytes(lens)


_FIXED_LEN = _tables()
_TIME_MASK = bytes(1 if i in TIME_FIELD else 0 for i in range(256))


def _build(raws: Iterable[bytes]) -> list[Message]:
    """Typed messages of fast-path frames (known fixed-size ids, checked)."""
    cls, unpack = _CLASS, _UNPACK
    return [cls[r[1]](unpack[r[1]](r)) for r in raws]  # type: ignore[misc]


def nearest(anchor: int, t32: int) -> int:
    """The 64-bit board time whose low 32 bits are `t32`, nearest `anchor`."""
    delta = (t32 - anchor) % _WRAP
    if delta >= _HALF:
        delta -= _WRAP
    return anchor + delta


def id_mask(ids: Iterable[int]) -> bytes:
    """A `bytes.translate` table: 1 for the given ids, 0 for every other."""
    table = bytearray(256)
    for i in ids:
        table[i] = 1
    return bytes(table)


class Sample(NamedTuple):
    """One received message: `msg` is the typed message (raw values; use
    `msg.scaled(field)` for SI), `t_board_us` its board time in 64-bit
    microseconds, `t_host_ns` when the host read it (`time.time_ns()`).

    `t_board_us` is the message's own timestamp (`t_us`, `t0_us`) unwrapped
    when it has one (`timestamped` True); for a message without one (STATUS,
    ACK, HELLO, ...) it is the board time at `t_host_ns` estimated through
    the session's clock (0 before the first TIMESYNC), `timestamped` False."""

    msg: Message
    t_board_us: int
    t_host_ns: int
    timestamped: bool = True

    @property
    def name(self) -> str:
        return self.msg.name


@dataclass
class LinkCounters:
    """Host-side counters of this session (the board's own are in STATUS)."""

    frames_ok: int = 0
    """Frames decoded into messages."""
    decode_errors: dict[str, int] = field(default_factory=dict)
    """Rejected frames by error name (CRC, COBS, TOO_SHORT, ...)."""
    seq_gaps: int = 0
    """Board frames lost in transit, from the board's sequence numbers."""
    queue_drops: int = 0
    """Samples dropped because a subscription's queue was full."""
    callback_errors: int = 0
    by_message: dict[str, int] = field(default_factory=dict)
    bytes_in: int = 0
    bytes_out: int = 0
    bytes_skipped: int = 0
    """Bytes of rejected frames before the first valid one (a frame cut by
    opening the link mid-stream), not counted as decode errors."""
    timesync_lost: int = 0
    """TIMESYNC rounds that got no answer in time (skipped, not fatal)."""
    reads: int = 0
    """Reads that returned bytes (frames per read = frames_ok / reads)."""
    board_resets: int = 0
    """Resets of the board seen during the session (BoardReset)."""

    @property
    def errors(self) -> int:
        return sum(self.decode_errors.values())

    def copy(self) -> LinkCounters:
        return LinkCounters(
            self.frames_ok,
            dict(self.decode_errors),
            self.seq_gaps,
            self.queue_drops,
            self.callback_errors,
            dict(self.by_message),
            self.bytes_in,
            self.bytes_out,
            self.bytes_skipped,
            self.timesync_lost,
            self.reads,
            self.board_resets,
        )


class RxBatch:
    """What one read of the link delivered (see the module docstring)."""

    __slots__ = ("_anchor", "_clock", "_ids", "_messages", "_raws", "data", "errors",
                 "t_host_ns")

    def __init__(self, data: bytes, t_host_ns: int, messages: list[Message] | None,
                 raws: list[bytes] | None, ids: bytes, errors: list[DecodeError],
                 anchor: int | None, clock: Callable[[int], int] | None) -> None:
        self.data = data
        self.t_host_ns = t_host_ns
        self._messages = messages
        self._raws = raws
        self.errors = errors
        self._ids = ids
        self._anchor = anchor
        self._clock = clock

    @property
    def messages(self) -> list[Message]:
        """The valid frames as typed messages, in order (built on first use)."""
        msgs = self._messages
        if msgs is None:
            msgs = self._messages = _build(self._raws or ())
        return msgs

    @property
    def ids(self) -> bytes:
        """The message id of each valid frame, in order, as one bytes object."""
        return self._ids

    def select(self, names: Iterable[str]) -> list[Message]:
        """The messages of the given names, in order."""
        return self._pick(id_mask(message_spec(n).msg_id for n in names))

    def _pick(self, mask: bytes) -> list[Message]:
        flags = self._ids.translate(mask)
        if self._messages is None and self._raws is not None:
            return _build(compress(self._raws, flags))
        return list(compress(self.messages, flags))

    def samples(self, names: Iterable[str] | None = None) -> list[Sample]:
        """The batch's messages (or those named) as `Sample`s."""
        msgs = self.messages if names is None else self.select(names)
        return _samples(msgs, self._anchor, self.t_host_ns, self._clock)

    def capture(self) -> Capture:
        """`data` decoded into numpy arrays (one structured array per message)."""
        from rotorlink.protocol.batch import decode_log

        return decode_log(self.data)

    def __len__(self) -> int:
        return len(self._ids)

    def __repr__(self) -> str:
        return (f"RxBatch({len(self.data)} bytes, {len(self._ids)} messages, "
                f"{len(self.errors)} errors)")


def _samples(msgs: list[Message], anchor: int | None, t_host_ns: int,
             clock: Callable[[int], int] | None) -> list[Sample]:
    out: list[Sample] = []
    append = out.append
    tf = TIME_FIELD
    est: int | None = None
    for m in msgs:
        idx = tf.get(m[1])
        if idx is not None:
            t32 = m[idx]
            append(Sample(m, t32 if anchor is None else nearest(anchor, t32), t_host_ns))
        else:
            if est is None:
                est = clock(t_host_ns) if clock is not None else 0
            append(Sample(m, est, t_host_ns, False))
    return out


class Receiver:
    """Decodes each read in bulk into an RxBatch and routes it.

    Runs in the Board's reader thread only; `special(msg, t_host_ns)` is
    called for each message whose id is in `special_ids` (the replies the
    session acts on), before subscribers and taps see the batch."""

    def __init__(self, aligned: bool, special_ids: Iterable[int],
                 special: Callable[[Message, int], None],
                 clock: Callable[[int], int | None]) -> None:
        self.counters = LinkCounters()
        self.lock = threading.Lock()
        self.presync_errors: dict[str, int] = {}
        self._aligned = aligned
        self._special_mask = id_mask(special_ids)
        self._special = special
        self._clock_fn = clock
        self.subs: list[Subscription] = []
        self.batch_taps: list[Callable[[RxBatch], None]] = []
        self.on_callback_error: Callable[[BaseException], None] = lambda exc: None
        self.anchor: int | None = None
        """64-bit board time of the newest timestamp seen (the unwrap's reference)."""
        self.reset()

    def reset(self) -> None:
        """Forget the stream (after the input was flushed): partial frame,
        decoder state, sequence tracking."""
        self._decoder = StreamDecoder()
        self._partial = b""
        self.synced = self._aligned
        self._routes: list[tuple[Subscription, bytes | None]] = []
        self._rebuild()

    def anchor_on(self, board_us: int) -> None:
        """A 64-bit board time known now (TIMESYNC): later u32 stamps unwrap near it."""
        self.anchor = board_us

    def _clock(self, t_host_ns: int) -> int:
        v = self._clock_fn(t_host_ns)
        return 0 if v is None else v

    # ------------------------------------------------------------ routing

    def set_subs(self, subs: list[Subscription]) -> None:
        self.subs = subs
        self._rebuild()

    def _rebuild(self) -> None:
        routes: list[tuple[Subscription, bytes | None]] = []
        for sub in self.subs:
            if "*" in sub.names:
                routes.append((sub, None))
            else:
                routes.append((sub, id_mask(message_spec(n).msg_id for n in sub.names)))
        self._routes = routes

    # ------------------------------------------------------------- decode

    def feed(self, data: bytes, now_ns: int) -> RxBatch | None:
        """Decode one read; deliver it; the batch, or None if it completed nothing."""
        c = self.counters
        c.reads += 1
        buf = self._partial + data if self._partial else data
        cut = buf.rfind(0) + 1
        if cut:
            self._partial = buf[cut:]
            chunk = buf[:cut] if cut < len(buf) else buf
        elif len(buf) >= MAX_HELD:
            self._partial = b""
            chunk = buf
        else:
            self._partial = buf
            chunk = b""
        msgs: list[Message] | None
        errors: list[DecodeError]
        raws: list[bytes] | None = None
        if _codec._fast_feed is not None:
            # The C helper is StreamDecoder.feed: one C call decodes every healthy
            # frame of the read into its typed message (cheaper than this module's
            # own column checks, which build nothing), and hands any other frame
            # to the Python decoder, which judges and counts it. frames_ok moves
            # by one per message, so a read with as many as it returned events
            # held no error and needs no Python step per frame.
            dec = self._decoder
            ok0 = dec.frames_ok
            events = dec.feed(data)
            built: list[Message]
            if dec.frames_ok - ok0 == len(events):
                built, errors = events, []  # type: ignore[assignment]  # all Messages
            else:
                built, errors = self._sort(events)
            ids = bytes(map(_msg_id, built))
            msgs = built
        else:
            fast = self._fast(data)
            if fast is not None:
                raws, ids = fast
                msgs = None
                errors = []
            else:
                built, errors = self._sort(self._decoder.feed(data))
                ids = bytes(map(_msg_id, built))
                msgs = built
        if not chunk and not ids and not errors:
            return None
        anchor = self.anchor
        batch = RxBatch(chunk, now_ns, msgs, raws, ids, errors, anchor, self._clock)
        if ids:
            self.synced = True
            c.frames_ok += len(ids)
            by = c.by_message
            count = ids.count
            for mid in set(ids):  # a handful of distinct ids a read: C-level counts
                name = _NAME[mid]
                by[name] = by.get(name, 0) + count(mid)
            c.seq_gaps = self._decoder.seq_gaps
            if ids.translate(self._special_mask).count(1):
                for m in batch._pick(self._special_mask):
                    self._special(m, now_ns)
            last = ids.translate(_TIME_MASK).rfind(1)
            if last >= 0:
                self._advance_anchor(batch, last)
            for sub, mask in self._routes:
                picked = batch.messages if mask is None else batch._pick(mask)
                if picked:
                    try:
                        sub._push(picked, anchor, now_ns)
                    except Exception as exc:  # a subscriber's callback raised
                        self.on_callback_error(exc)
                        sub.close()
        for tap in self.batch_taps:
            try:
                tap(batch)
            except Exception as exc:
                self.on_callback_error(exc)
                self.batch_taps = [t for t in self.batch_taps if t is not tap]
        return batch

    def _fast(self, data: bytes) -> tuple[list[bytes], bytes] | None:
        """The common case of a healthy link, checked with C-level loops only:
        every frame this read completes decodes (COBS), checks (CRC) and is a
        known fixed-size message of its exact length. Then the decoded frames
        and their ids, with the StreamDecoder's state moved on as if it had
        decoded them; None sends the read down the StreamDecoder (which
        judges every frame and counts each error by kind)."""
        dec = self._decoder
        # the decoder's own state (it keeps the unfinished frame and the next
        # expected seq); kept exact so either path can take the next read
        if dec._over:
            return None
        pend = dec._pend
        parts = (pend + data if pend else data).split(b"\0")
        tail = parts.pop()
        if len(tail) > MAX_COLLECTED:
            return None
        if not parts:
            dec._pend = tail
            return [], b""
        try:
            raws = list(map(_cobs_decode, parts))
        except _CobsError:
            return None
        k = len(raws)
        crc = zlib.crc32
        if list(map(crc, raws, [CRC_INIT] * k)).count(CRC_RESIDUE) != k:
            return None
        ids = bytes(map(_msg_id, raws))
        if bytes(map(len, raws)) != ids.translate(_FIXED_LEN):
            return None  # empty parts, unknown ids, tails or wrong lengths: judge each
        seqs = bytes(map(_seq, raws))
        exp = dec._expected
        s0 = seqs[0]
        gaps = (s0 - exp) & 0xFF if exp >= 0 else 0
        if k > 1 and (k > 256 or seqs != _RAMP[s0:s0 + k]):
            # sum of (b - a - 1) mod 256 over successive pairs: the raw
            # differences telescope, and each pair with b <= a wrapped once
            wraps = sum(map(le, seqs[1:], seqs[:-1]))
            gaps += seqs[-1] - s0 - (k - 1) + 256 * wraps
        dec._expected = (seqs[-1] + 1) & 0xFF
        dec.seq_gaps += gaps
        dec.frames_ok += k
        dec._pend = tail
        return raws, ids

    def _sort(self, events: list[Message | DecodeError]
              ) -> tuple[list[Message], list[DecodeError]]:
        """The decoder's events split into messages and counted errors (those
        before the stream's first valid frame counted apart, as skipped)."""
        msgs: list[Message] = []
        errors: list[DecodeError] = []
        c = self.counters
        for ev in events:
            if isinstance(ev, DecodeError):
                if not self.synced:
                    # a stream opened mid-frame: what comes before the first
                    # valid frame is the tail of one sent before we listened
                    c.bytes_skipped += len(ev.data) + 1
                    pre = self.presync_errors
                    pre[ev.kind] = pre.get(ev.kind, 0) + 1
                    continue
                errors.append(ev)
                with self.lock:
                    d = c.decode_errors
                    d[ev.kind] = d.get(ev.kind, 0) + 1
            else:
                self.synced = True
                msgs.append(ev)
        return msgs, errors

    def _advance_anchor(self, batch: RxBatch, last: int) -> None:
        msgs = batch._messages
        if msgs is not None:
            m = msgs[last]
        else:
            raws = batch._raws
            assert raws is not None
            m = _build((raws[last],))[0]
        t32 = m[TIME_FIELD[m[1]]]
        anchor = self.anchor
        if anchor is None:
            self.anchor = t32
        else:
            t = nearest(anchor, t32)
            if t > anchor:
                self.anchor = t


# ------------------------------------------------------------ subscriptions


class _Source(Protocol):
    """What a Subscription needs of its board."""

    def check(self) -> None: ...
    def _unsubscribe(self, sub: Subscription) -> None: ...
    def _note_drops(self, n: int) -> None: ...
    def _clock_ns_to_us(self, t_host_ns: int) -> int: ...
    def _want_data(self, delta: int) -> None: ...


class Subscription:
    """Samples of some messages. Without a callback they queue here, a
    read's worth at a time; `get()` builds each `Sample` as it hands it out.
    Samples arrive a read at a time, so at most the Board's `rx_coalesce`
    (5 ms) after the board sent them; `low_latency=True` makes a waiting
    get() wake the reader at once (for a control loop that needs the
    newest sample sooner, at the cost of a wake-up per write)."""

    def __init__(
        self,
        board: _Source,
        names: frozenset[str],
        callback: Callable[[Sample], None] | None,
        maxlen: int,
        low_latency: bool = False,
    ) -> None:
        self.names = names
        self.callback = callback
        self.low_latency = low_latency
        """While get() waits, the reader reads as soon as bytes arrive instead
        of letting rx_coalesce seconds gather (costs a wake-up per write)."""
        self.dropped = 0
        self.received = 0
        self._board = board
        # entries: [messages, next index, unwrap anchor, t_host_ns]
        self._queue: deque[list[object]] = deque()
        self._queued = 0
        self._maxlen = maxlen
        self._cond = threading.Condition(threading.Lock())
        self._closed = False
        self._ready: list[Sample] = []

    def _push(self, msgs: list[Message], anchor: int | None, t_host_ns: int) -> None:
        n = len(msgs)
        self.received += n
        if self.callback is not None:
            cb = self.callback
            for s in _samples(msgs, anchor, t_host_ns, self._board._clock_ns_to_us):
                cb(s)
            return
        with self._cond:
            self._queue.append([msgs, 0, anchor, t_host_ns])
            self._queued += n
            if self._queued > self._maxlen:
                self._trim()
            self._cond.notify()

    def _trim(self) -> None:
        over = self._queued - self._maxlen
        dropped = 0
        while over > 0 and self._queue:
            head = self._queue[0]
            left = len(head[0]) - head[1]  # type: ignore[arg-type, operator]
            if left <= over:
                self._queue.popleft()
                over -= left
                dropped += left
            else:
                head[1] += over  # type: ignore[operator]
                dropped += over
                over = 0
        self._queued -= dropped
        self.dropped += dropped
        self._board._note_drops(dropped)

    def _wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    def _take(self) -> Sample:
        """The oldest queued sample (the queue is not empty; lock held)."""
        head = self._queue[0]
        msgs: list[Message] = head[0]  # type: ignore[assignment]
        i: int = head[1]  # type: ignore[assignment]
        m = msgs[i]
        if i + 1 >= len(msgs):
            self._queue.popleft()
        else:
            head[1] = i + 1
        self._queued -= 1
        anchor: int | None = head[2]  # type: ignore[assignment]
        t_host: int = head[3]  # type: ignore[assignment]
        idx = TIME_FIELD.get(m[1])
        if idx is not None:
            t32 = m[idx]
            return Sample(m, t32 if anchor is None else nearest(anchor, t32), t_host)
        return Sample(m, self._board._clock_ns_to_us(t_host), t_host, False)

    def get(self, timeout: float | None = None) -> Sample | None:
        """The oldest queued sample, waiting up to `timeout` (None: forever);
        None on timeout. Raises BoardLost (or BoardReset) when the board is
        gone and the queue is empty."""
        with self._cond:
            if self._queued:
                return self._take()
        deadline = None if timeout is None else time.monotonic() + timeout
        board = self._board
        urgent = self.low_latency
        if urgent:
            board._want_data(1)  # the reader reads at once while we wait
        try:
            while True:
                # check() runs outside the lock: with reopen_on_reset it opens
                # a new session, whose HELLO the reader may route to us
                board.check()
                with self._cond:
                    if self._queued:
                        return self._take()
                    if self._closed:
                        return None
                    remaining = None if deadline is None else deadline - time.monotonic()
                    if remaining is not None and remaining <= 0:
                        return None
                    self._cond.wait(0.1 if remaining is None else min(remaining, 0.1))
                    if self._queued:
                        return self._take()
        finally:
            if urgent:
                board._want_data(-1)

    def drain(self) -> list[Sample]:
        """Every queued sample, oldest first, without waiting."""
        with self._cond:
            out: list[Sample] = []
            for head in self._queue:
                msgs: list[Message] = head[0]  # type: ignore[assignment]
                i: int = head[1]  # type: ignore[assignment]
                anchor: int | None = head[2]  # type: ignore[assignment]
                t_host: int = head[3]  # type: ignore[assignment]
                out += _samples(msgs[i:] if i else msgs, anchor, t_host,
                                self._board._clock_ns_to_us)
            self._queue.clear()
            self._queued = 0
        return out

    def __len__(self) -> int:
        """Samples queued now."""
        return self._queued

    def __iter__(self) -> Iterator[Sample]:
        while not self._closed:
            sample = self.get(timeout=0.1)
            if sample is not None:
                yield sample

    def close(self) -> None:
        self._closed = True
        self._board._unsubscribe(self)
        self._wake()

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


