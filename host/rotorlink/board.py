"""`rotorlink.Board`: one session with one board.

The library a 20-line control script is written against::

    import rotorlink

    with rotorlink.connect("socket://127.0.0.1:40123") as board:   # handshake
        print(board.info.firmware, board.info.sensors)             # from HELLO
        imu = board.subscribe("IMU")                               # typed samples
        board.configure_output(0, "MOTOR", 1000, 2000, 1000, 1000, 1000)
        board.arm()                                                # ACK or raises
        for _ in range(100):
            board.set_outputs({0: 1200})                           # unacknowledged
            s = imu.get(timeout=1.0)                               # Sample | None
            print(s.t_board_us, board.clock.to_host_ns(s.t_board_us), s.msg.accel)
    # leaving the block disarms the board and closes the port, also on Ctrl-C

API (everything else is private):

- `connect(url, *, timeout=1.0, baudrate=921600, handshake=True,
  link_timeout=2.0, sync_interval=1.0) -> Board`;
  `Board(transport, ...)` for a transport opened by hand.
- `board.info: BoardInfo` (from HELLO), `board.status` (latest STATUS
  message or None), `board.board_counters` (its counters as a dict),
  `board.clock: ClockSync` (board µs -> host ns, with the uncertainty from
  the best round trip), `board.counters: LinkCounters` (host side).
- Commands wait for ACK and return None, or raise `CommandRefused` (one
  subclass per NACK error: `RefusedSafety`, `NoSession`, `OutOfRange`, ...,
  with `error_name` and `detail_name`), `CommandTimeout`, or `BoardLost`:
  `arm`, `disarm`, `configure_output`, `configure_output_rate`,
  `configure_stream`, `configure_failsafe`, `configure_arming`,
  `configure_imu`, `configure_loadcell`, `configure_rpm`, `configure_rc`,
  `tare`, `reboot`, and `command(name, **raw_fields)` for any of them.
- `set_outputs({channel: pulse_us})` and `send(name, **raw_fields)` are
  unacknowledged.
- `subscribe(name_or_names, callback=None, maxlen=10000) -> Subscription`:
  `Sample`s of the given messages ("*" for every message). Without a
  callback, samples queue (oldest dropped and counted when full): `get()`,
  `drain()`, iteration. With a callback, it is called in the reader thread.
- `add_tap(callback, frames=True) -> remove`: `callback(data: bytes,
  t_host_ns: int)` for every delimited frame as received (encoded, with its
  0x00, valid or not: what the forwarder relays), or with `frames=False`
  for every chunk exactly as read (what `rotorlink log` records). Pass
  `handshake=False`, add the tap, then call `handshake()` to see it all.
- `handshake() -> BoardInfo`, `timesync(rounds=8) -> ClockSync`, `check()` (raises BoardLost or a
  callback's exception), `close()`; `Board` is a context manager.

Times: host times are `time.time_ns()`; board timestamps (`t_us`, `t0_us`)
are unwrapped to 64-bit board microseconds, anchored on TIMESYNC's 64-bit
board clock. The reader thread runs one TIMESYNC round every
`sync_interval` s (the clock fit then tracks drift: `ClockSync.skew_ppm`)
and declares the board lost after `link_timeout` s without a valid frame.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, cast

from rotorlink.errors import (
    NACK_EXCEPTIONS,
    BoardLost,
    CommandRefused,
    CommandTimeout,
    InvalidArgument,
    LinkLost,
    NoBoardAnswer,
    RotorlinkError,
    TransportClosed,
    TransportError,
)
from rotorlink.protocol._catalogue import CATALOGUE
from rotorlink.protocol.catalogue import (
    CATALOGUE_HASH,
    ENUMS,
    MESSAGES,
    PROTOCOL_VERSION,
    message_spec,
)
from rotorlink.protocol.codec import DecodeError, Encoder, StreamDecoder
from rotorlink.protocol.message import Message
from rotorlink.protocol.messages import HELLO
from rotorlink.protocol.session import check_hello
from rotorlink.transport import DEFAULT_BAUD, Transport, open_transport

__all__ = [
    "Board",
    "BoardInfo",
    "ClockSync",
    "LinkCounters",
    "Sample",
    "Subscription",
    "connect",
    "enum_name",
    "enum_value",
    "fit_clock",
    "rate_group_of",
]

log = logging.getLogger("rotorlink.board")

ARM_MAGIC: int = CATALOGUE["protocol"]["arm_magic"]
REBOOT_MAGIC: int = CATALOGUE["protocol"]["reboot_magic"]
OUTPUT_CHANNELS: int = CATALOGUE["protocol"]["output_channels"]

PWM_GROUPS = 2
"""Channels 0-3 are rate group 0, 4-7 group 1 (board/hal/hal.h CFG_PWM_GROUPS:
one timer per group, hardware/pinmap.toml)."""


def rate_group_of(channel: int) -> int:
    """The PWM rate group a channel's timer belongs to."""
    return channel // (OUTPUT_CHANNELS // PWM_GROUPS)


DEFAULT_TIMEOUT = 1.0
"""Seconds a command waits for its ACK, and the handshake for HELLO."""
LINK_TIMEOUT = 2.0
"""Seconds without a valid frame after which the board counts as lost."""
SYNC_INTERVAL = 1.0
"""Seconds between the reader's background TIMESYNC rounds."""
SYNC_WINDOW = 64
"""Round trips the clock fit keeps (about a minute at SYNC_INTERVAL)."""
HELLO_ATTEMPTS = 3

_WRAP = 1 << 32
_HALF = 1 << 31


def enum_name(enum: str, value: int) -> str:
    """The member name of `value` in catalogue enum `enum` (`"?(n)"` if none)."""
    for name, v in ENUMS[enum].items():
        if v == value:
            return name
    return f"?({value})"


def enum_value(enum: str, name: str) -> int:
    """The value of member `name` (any case) of catalogue enum `enum`;
    InvalidArgument naming the members if there is none."""
    members = ENUMS[enum]
    value = members.get(name.upper())
    if value is None:
        known = ", ".join(sorted(members, key=lambda k: members[k]))
        raise InvalidArgument(f"{name!r} is not a {enum} (one of {known})")
    return value


def _bits(enum: str, mask: int) -> frozenset[str]:
    return frozenset(n for n, bit in ENUMS[enum].items() if mask >> bit & 1)


# ------------------------------------------------------------------ values


@dataclass(frozen=True)
class BoardInfo:
    """What the board said about itself in HELLO."""

    proto_version: int
    catalogue_hash: int
    session_open: bool
    fw_version: tuple[int, int, int]
    build_id: int
    board_id: int
    board_serial: int
    platform: str
    capabilities: frozenset[str]
    sensors: frozenset[str]
    image_state: str
    reset_cause: str

    @property
    def firmware(self) -> str:
        return "{}.{}.{}".format(*self.fw_version)

    @classmethod
    def from_hello(cls, hello: Message) -> BoardInfo:
        d = hello.to_dict()
        caps = int(d["capabilities"])
        return cls(
            proto_version=d["proto_version"],
            catalogue_hash=d["catalogue_hash"],
            session_open=bool(d["session_open"]),
            fw_version=(d["fw_major"], d["fw_minor"], d["fw_patch"]),
            build_id=d["build_id"],
            board_id=d["board_id"],
            board_serial=d["board_serial"],
            platform=enum_name("platform", d["platform"]),
            capabilities=_bits("capability_bit", caps),
            sensors=_bits("sensor_bit", caps & 0xFFFF),
            image_state=enum_name("image_state", d["image_state"]),
            reset_cause=enum_name("reset_cause", d["reset_cause"]),
        )


@dataclass(frozen=True)
class Sample:
    """One received message: `msg` is the typed message (raw values; use
    `msg.scaled(field)` for SI), `t_board_us` its board timestamp unwrapped
    to 64 bits (None if the message has none), `t_host_ns` when the host read
    it (`time.time_ns()`)."""

    msg: Message
    t_board_us: int | None
    t_host_ns: int

    @property
    def name(self) -> str:
        return self.msg.name


@dataclass(frozen=True)
class ClockSync:
    """Board clock -> host clock, from TIMESYNC round trips:
    host_ns ~ board_us * 1000 + offset_ns + (board_us - board_time_us) * skew_ppm / 1000,
    within +-uncertainty_ns (half the best round trip, or the fit's scatter
    if larger). Host time advances (1 + skew_ppm / 1e6) * 1000 ns per board
    microsecond: a board clock that runs fast gives a negative skew. Skew is
    fitted once the round trips span a second of board time, else 0."""

    offset_ns: int
    uncertainty_ns: int
    rtt_ns: int
    rounds: int
    """Round trips the estimate rests on."""
    board_time_us: int
    """64-bit board time of the best round's reply: the fit's reference."""
    skew_ppm: float = 0.0

    def to_host_ns(self, board_us: int) -> int:
        drift = (board_us - self.board_time_us) * self.skew_ppm / 1000.0
        return board_us * 1000 + self.offset_ns + round(drift)

    def to_board_us(self, host_ns: int) -> int:
        k = self.skew_ppm / 1000.0  # ns of offset per us of board time
        return round((host_ns - self.offset_ns + self.board_time_us * k) / (1000.0 + k))


def fit_clock(points: Sequence[tuple[int, int, int]]) -> ClockSync:
    """ClockSync from (host send ns, host receive ns, board us) round trips.

    Rounds slower than both twice the fastest (plus 20 us) and the median
    are dropped: queueing delays them asymmetrically. With at least 3 rounds
    spanning 1 s of board time, offset and skew come from a least-squares
    line through the rest."""
    if not points:
        raise InvalidArgument("fit_clock needs at least one round trip")
    rtts = sorted(r - s for s, r, _ in points)
    limit = max(2 * rtts[0] + 20_000, rtts[(len(rtts) - 1) // 2])  # at least the better half
    good = [(s + (r - s) // 2, b, r - s) for s, r, b in points if r - s <= limit]
    best_mid, best_b, best_rtt = min(good, key=lambda g: g[2])
    span = max(g[1] for g in good) - min(g[1] for g in good)
    offset = best_mid - best_b * 1000
    k = 0.0
    scatter = 0.0
    if len(good) >= 3 and span >= 1_000_000:
        xs = [float(b - best_b) for _, b, _ in good]
        ys = [float(mid - b * 1000) for mid, b, _ in good]
        mx = sum(xs) / len(xs)
        my = sum(ys) / len(ys)
        var = sum((x - mx) ** 2 for x in xs)
        k = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / var
        offset = round(my - k * mx)
        scatter = (sum((y - (offset + k * x)) ** 2 for x, y in zip(xs, ys, strict=True))
                   / len(xs)) ** 0.5
    return ClockSync(
        offset_ns=offset,
        uncertainty_ns=max((best_rtt + 1) // 2, round(scatter)),
        rtt_ns=best_rtt,
        rounds=len(good),
        board_time_us=best_b,
        skew_ppm=k * 1000.0,
    )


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
        )


# ------------------------------------------------------------ subscriptions


class Subscription:
    """Samples of some messages. Without a callback they queue here."""

    def __init__(
        self,
        board: Board,
        names: frozenset[str],
        callback: Callable[[Sample], None] | None,
        maxlen: int,
    ) -> None:
        self.names = names
        self.callback = callback
        self.dropped = 0
        self.received = 0
        self._board = board
        self._queue: deque[Sample] = deque()
        self._maxlen = maxlen
        self._cond = threading.Condition()
        self._closed = False

    def _push(self, sample: Sample) -> None:
        self.received += 1
        if self.callback is not None:
            self.callback(sample)
            return
        with self._cond:
            if len(self._queue) >= self._maxlen:
                self._queue.popleft()
                self.dropped += 1
                self._board._counters.queue_drops += 1
            self._queue.append(sample)
            self._cond.notify()

    def _wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    def get(self, timeout: float | None = None) -> Sample | None:
        """The oldest queued sample, waiting up to `timeout` (None: forever);
        None on timeout. Raises BoardLost when the board is gone and the
        queue is empty."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while not self._queue:
                if self._closed:
                    return None
                self._board.check()
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None
                self._cond.wait(0.1 if remaining is None else min(remaining, 0.1))
            return self._queue.popleft()

    def drain(self) -> list[Sample]:
        """Every queued sample, oldest first, without waiting."""
        with self._cond:
            out = list(self._queue)
            self._queue.clear()
        return out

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


# --------------------------------------------------------------- internals


class _Unwrap:
    """u32 board microseconds -> 64-bit, nearest to the last value seen."""

    def __init__(self) -> None:
        self.last: int | None = None

    def anchor(self, t64: int) -> None:
        self.last = t64

    def __call__(self, t32: int) -> int:
        last = self.last
        if last is None:
            self.last = t32
            return t32
        delta = (t32 - last) % _WRAP
        if delta >= _HALF:
            delta -= _WRAP
        t = last + delta
        if delta > 0:
            self.last = t
        return t


class _Pending:
    __slots__ = ("event", "msg_id", "name", "reply", "rx_ns")

    def __init__(self, name: str) -> None:
        self.name = name
        self.msg_id = -1
        self.event = threading.Event()
        self.reply: Message | BaseException | None = None
        self.rx_ns = 0


_STATUS_COUNTERS = frozenset(
    f.name
    for f in MESSAGES["STATUS"].fields
    if f.name.endswith(("_errors", "_gaps", "_overruns", "_dropped", "_clamped", "_rejected",
                        "_events", "_ok"))
)

_TIME_FIELD = {
    spec.name: spec.by_name[f].index
    for spec in MESSAGES.values()
    for f in ("t_us", "t0_us")
    if f in spec.by_name
}


# --------------------------------------------------------------------- Board


class Board:
    """A session with one board over an open transport (see module docstring)."""

    def __init__(
        self,
        transport: Transport,
        *,
        timeout: float = DEFAULT_TIMEOUT,
        handshake: bool = True,
        link_timeout: float = LINK_TIMEOUT,
        sync_interval: float = SYNC_INTERVAL,
    ) -> None:
        self.transport = transport
        self.timeout = timeout
        self.link_timeout = link_timeout
        self.info: BoardInfo | None = None
        self.status: Message | None = None
        self.status_time_ns = 0
        self.clock: ClockSync | None = None
        self._counters = LinkCounters()
        self._encoder = Encoder()
        self._decoder = StreamDecoder()
        self._lock = threading.Lock()
        self._pending: dict[int, _Pending] = {}
        self._timesync: dict[int, _Pending] = {}
        self._hello_event = threading.Event()
        self._hellos: list[Message] = []
        self._subs: list[Subscription] = []
        self._by_name: dict[str, list[Subscription]] = {}
        self._taps: list[Callable[[bytes, int], None]] = []
        self._chunk_taps: list[Callable[[bytes, int], None]] = []
        self._partial = b""
        self._synced = transport.aligned
        self._presync_errors: dict[str, int] = {}
        self._unwrap = _Unwrap()
        self._lost: RotorlinkError | None = None
        self._callback_error: BaseException | None = None
        self._last_rx = time.monotonic()
        self._last_sync = time.monotonic()
        self._bg_sync: dict[int, float] = {}
        self._sync_points: deque[tuple[int, int, int]] = deque(maxlen=SYNC_WINDOW)
        self.sync_interval = sync_interval
        self._closing = False
        self._quiet = False
        self._rx_raw = bytearray()
        self._rx_raw_limit = 64
        self._reader = threading.Thread(
            target=self._read_loop, name=f"rotorlink-reader {transport.url}", daemon=True
        )
        self._reader.start()
        if handshake:
            try:
                self.handshake()
            except BaseException:
                self.close(disarm=False)
                raise

    # ---------------------------------------------------------- lifecycle

    def __enter__(self) -> Board:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self, disarm: bool = True) -> None:
        """Disarm (if the board is still there), stop the reader, close the port."""
        if self._closing:
            return
        try:
            if disarm and self._lost is None and not self._quiet and self.transport.is_open:
                with contextlib.suppress(RotorlinkError):
                    self.disarm(timeout=min(self.timeout, 0.5))
        finally:  # a second Ctrl-C during the DISARM still closes the port
            self._closing = True
            if self._reader is not threading.current_thread():
                self._reader.join(timeout=self.transport.read_timeout + 1.0)
            self.transport.close()
            for sub in list(self._subs):
                sub._wake()
            self._fail_pending(BoardLost(f"{self.transport.url}: session closed"))

    @property
    def closed(self) -> bool:
        return self._closing

    def check(self) -> None:
        """Raise BoardLost if the board is gone, or the exception a callback raised."""
        if self._callback_error is not None:
            err, self._callback_error = self._callback_error, None
            raise err
        if self._lost is not None:
            raise self._lost
        if self._closing:
            raise BoardLost(f"{self.transport.url}: session closed")

    @property
    def board_counters(self) -> dict[str, int]:
        """The board's own link and sensor counters from the latest STATUS
        ({} before the first STATUS)."""
        st = self.status
        if st is None:
            return {}
        d = st.to_dict()
        return {k: int(v) for k, v in d.items() if k in _STATUS_COUNTERS}

    @property
    def counters(self) -> LinkCounters:
        """A snapshot of the host-side counters."""
        with self._lock:
            c = self._counters.copy()
        c.bytes_in = self.transport.bytes_in
        c.bytes_out = self.transport.bytes_out
        return c

    # ---------------------------------------------------------- handshake

    def handshake(self) -> BoardInfo:
        """HELLO_REQ until a HELLO opens the session (done by the constructor
        unless `handshake=False`); then a TIMESYNC. Raises CatalogueMismatch
        (both sides' version and hash) or NoBoardAnswer (what was sent, what
        came back)."""
        sent: list[bytes] = []
        per_try = self.timeout / HELLO_ATTEMPTS
        for _ in range(HELLO_ATTEMPTS):
            _, frame = self._encode(
                "HELLO_REQ", proto_version=PROTOCOL_VERSION, catalogue_hash=CATALOGUE_HASH
            )
            frame = b"\x00" + frame
            sent.append(frame)
            self._write(frame)
            deadline = time.monotonic() + per_try
            while time.monotonic() < deadline:
                self._hello_event.wait(max(0.0, deadline - time.monotonic()))
                self._hello_event.clear()
                with self._lock:
                    hellos, self._hellos = self._hellos, []
                for hello in hellos:
                    check_hello(cast(HELLO, hello))
                    if hello.field("session_open"):
                        self.info = BoardInfo.from_hello(hello)
                        self.timesync()
                        return self.info
                if self._lost is not None:
                    raise NoBoardAnswer(
                        f"{self.transport.url}: the link failed during the handshake "
                        f"({self._lost})"
                    ) from self._lost
        raise NoBoardAnswer(self._no_answer_text(sent))

    def _no_answer_text(self, sent: list[bytes]) -> str:
        with self._lock:
            raw = bytes(self._rx_raw)
            c = self._counters.copy()
        got_total = self.transport.bytes_in
        if got_total == 0:
            got = "nothing came back"
        else:
            rejected = dict(self._presync_errors)
            for k, v in c.decode_errors.items():
                rejected[k] = rejected.get(k, 0) + v
            errs = ", ".join(f"{k} {v}" for k, v in sorted(rejected.items())) or "none"
            msgs = ", ".join(f"{k} {v}" for k, v in sorted(c.by_message.items())) or "none"
            got = (
                f"{got_total} bytes came back (first: {raw[:32].hex(' ')}), "
                f"messages: {msgs}, rejected frames: {errs}"
            )
        return (
            f"no board answered on {self.transport.url}: sent HELLO_REQ {len(sent)} times "
            f"({sent[0].hex(' ')}) over {self.timeout:.1f} s; {got}"
        )

    # ------------------------------------------------------- encode / write

    def _encode(self, name: str, **fields: Any) -> tuple[int, bytes]:
        """(seq, wire bytes) of one message; FieldError names a bad value."""
        with self._lock:
            seq = self._encoder.next_seq
            return seq, self._encoder.encode(name, **fields)

    def _write(self, data: bytes) -> None:
        if self._lost is not None:
            raise self._lost
        try:
            self.transport.write(data)
        except LinkLost as exc:
            self._set_lost(BoardLost(f"board lost: {exc}"))
            raise self._lost from exc  # type: ignore[misc]
        except TransportClosed as exc:
            raise BoardLost(f"{self.transport.url}: session closed") from exc

    def send(self, name: str, **fields: Any) -> int:
        """Send one unacknowledged message built from raw field values; its seq."""
        self.check()
        seq, data = self._encode(name, **fields)
        self._write(data)
        return seq

    def command(self, name: str, timeout: float | None = None, **fields: Any) -> None:
        """Send a command and wait for its ACK; raise on NACK or timeout."""
        self.check()
        spec = message_spec(name)
        if spec.reply != "ACK":
            raise InvalidArgument(f"{name} is not acknowledged (reply {spec.reply}); use send()")
        pending = _Pending(name)
        pending.msg_id = spec.msg_id
        with self._lock:
            seq = self._encoder.next_seq
            data = self._encoder.encode(name, **fields)
            self._pending[seq] = pending
        try:
            self._write(data)
            wait = self.timeout if timeout is None else timeout
            if not pending.event.wait(wait):
                if self._lost is not None:
                    raise self._lost
                raise CommandTimeout(name, seq, wait)
        finally:
            with self._lock:
                if self._pending.get(seq) is pending:
                    del self._pending[seq]
        reply = pending.reply
        if isinstance(reply, BaseException):
            raise reply
        if reply is not None and reply.name == "NACK":
            d = reply.to_dict()
            err = enum_name("nack_error", d["error"])
            detail = d["detail"]
            detail_name = (
                enum_name("refuse_reason", detail) if err == "REFUSED_SAFETY" else f"field {detail}"
            )
            exc_cls = NACK_EXCEPTIONS.get(err, CommandRefused)
            raise exc_cls(name, seq, d["error"], err, detail, detail_name)

    # ------------------------------------------------------- typed commands

    def arm(self, timeout: float | None = None) -> None:
        """ARM with the catalogue's magic."""
        self.command("ARM", timeout, magic=ARM_MAGIC)

    def disarm(self, timeout: float | None = None) -> None:
        """DISARM (always accepted, even without a session)."""
        self.command("DISARM", timeout)

    def set_outputs(self, pulses: Mapping[int, int] | Sequence[int]) -> int:
        """SET_OUTPUTS: `{channel: pulse_us}` (others unchanged) or all 8
        pulse widths. Unacknowledged; returns the frame's seq."""
        if isinstance(pulses, Mapping):
            values = [0] * OUTPUT_CHANNELS
            mask = 0
            for ch, us in pulses.items():
                if not 0 <= ch < OUTPUT_CHANNELS:
                    raise InvalidArgument(f"output channel {ch} not in 0..{OUTPUT_CHANNELS - 1}")
                values[ch] = int(us)
                mask |= 1 << ch
        else:
            values = [int(v) for v in pulses]
            if len(values) != OUTPUT_CHANNELS:
                raise InvalidArgument(
                    f"{len(values)} pulse widths given, {OUTPUT_CHANNELS} expected"
                )
            mask = (1 << OUTPUT_CHANNELS) - 1
        return self.send("SET_OUTPUTS", mask=mask, pulse_us=values)

    def configure_output(
        self,
        channel: int,
        kind: str,
        min_us: int,
        max_us: int,
        neutral_us: int,
        failsafe_us: int,
        disarmed_us: int,
        rate_group: int | None = None,
    ) -> None:
        """CONFIG_OUTPUTS for one channel; `kind` is SERVO, MOTOR or DISABLED.
        The rate group is fixed by the timers (default: the channel's own)."""
        if rate_group is None:
            rate_group = rate_group_of(channel)
        self.command(
            "CONFIG_OUTPUTS",
            channel=channel,
            kind=enum_value("output_kind", kind),
            min_us=min_us,
            max_us=max_us,
            neutral_us=neutral_us,
            failsafe_us=failsafe_us,
            disarmed_us=disarmed_us,
            rate_group=rate_group,
        )

    def configure_output_rate(self, group: int, rate_hz: int) -> None:
        self.command("CONFIG_OUTPUT_RATE", group=group, rate_hz=rate_hz)

    def configure_stream(self, stream: str | int, rate_hz: int) -> None:
        """CONFIG_STREAMS: telemetry rate of one message (name or id); 0 = off."""
        msg_id = message_spec(stream).msg_id
        self.command("CONFIG_STREAMS", msg_id=msg_id, rate_hz=rate_hz)

    def configure_failsafe(self, hold_ms: int, failsafe_ms: int) -> None:
        self.command("CONFIG_FAILSAFE", hold_ms=hold_ms, failsafe_ms=failsafe_ms)

    def configure_arming(self, required_sensors: Iterable[str]) -> None:
        """CONFIG_ARMING: sensors (sensor_bit names) that must be healthy to arm."""
        mask = 0
        for s in required_sensors:
            mask |= 1 << enum_value("sensor_bit", s)
        self.command("CONFIG_ARMING", required_sensors=mask)

    def configure_imu(self, odr_hz: int) -> None:
        self.command("CONFIG_IMU", odr_hz=odr_hz)

    def configure_loadcell(self, channel: int, scale: float) -> None:
        self.command("CONFIG_LOADCELL", channel=channel, scale=float(scale))

    def configure_rpm(self, channel: int, pulses_per_rev: int) -> None:
        self.command("CONFIG_RPM", channel=channel, pulses_per_rev=pulses_per_rev)

    def configure_rc(
        self,
        protocol: str,
        takeover_channel: int = 0xFF,
        takeover_threshold_us: int = 1700,
        passthrough: Sequence[int] = (0xFF,) * 8,
    ) -> None:
        self.command(
            "CONFIG_RC",
            protocol=enum_value("rc_protocol", protocol),
            takeover_channel=takeover_channel,
            takeover_threshold_us=takeover_threshold_us,
            passthrough=list(passthrough),
        )

    def tare(self, channels: Iterable[int] = (0, 1), samples: int = 16) -> None:
        mask = 0
        for ch in channels:
            mask |= 1 << ch
        self.command("TARE", mask=mask, samples=samples)

    def reboot(self, mode: str = "NORMAL") -> None:
        """REBOOT (NORMAL or BOOTLOADER); the session ends with the reset.
        After the ACK the client sends nothing more (no background TIMESYNC,
        no DISARM on close: the board boots disarmed, and a ROM bootloader
        would take those bytes for its autobaud)."""
        self.command("REBOOT", mode=enum_value("reboot_mode", mode), magic=REBOOT_MAGIC)
        self._quiet = True

    # ------------------------------------------------------------ timesync

    def timesync(self, rounds: int = 8, timeout: float | None = None) -> ClockSync:
        """Measure the board clock against the host's with `rounds` round
        trips (the reader adds one every SYNC_INTERVAL s in the background)."""
        if rounds < 1:
            raise InvalidArgument(f"timesync needs at least one round, not {rounds}")
        wait = self.timeout if timeout is None else timeout
        # A round is a measurement, not a command: one lost to a corrupted
        # frame or a reply stuck behind a telemetry burst is skipped (and
        # counted), and only a clock with no round at all is an error.
        answered = 0
        for _ in range(rounds):
            pending = _Pending("TIMESYNC_REQ")
            t_send = time.time_ns()
            with self._lock:
                self._timesync[t_send] = pending
                data = self._encoder.encode("TIMESYNC_REQ", host_time_ns=t_send)
            try:
                self._write(data)
                if not pending.event.wait(wait):
                    if self._lost is not None:
                        raise self._lost
                    with self._lock:
                        self._counters.timesync_lost += 1
                    continue
            finally:
                with self._lock:
                    self._timesync.pop(t_send, None)
            if isinstance(pending.reply, BaseException):
                raise pending.reply
            answered += 1
        if answered == 0 or self.clock is None:
            raise CommandTimeout("TIMESYNC_REQ", -1, wait)
        return self.clock

    def _add_sync_point(self, t_send: int, t_recv: int, board_us: int) -> None:
        with self._lock:
            self._sync_points.append((t_send, t_recv, board_us))
            points = list(self._sync_points)
        self.clock = fit_clock(points)

    # ---------------------------------------------------------- subscriptions

    def subscribe(
        self,
        names: str | Iterable[str],
        callback: Callable[[Sample], None] | None = None,
        maxlen: int = 10000,
    ) -> Subscription:
        """Samples of the named messages ("*" for all)."""
        wanted = frozenset([names] if isinstance(names, str) else names)
        for n in wanted:
            if n != "*":
                message_spec(n)
        sub = Subscription(self, wanted, callback, maxlen)
        with self._lock:
            self._subs.append(sub)
            self._rebuild_routes()
        return sub

    def _unsubscribe(self, sub: Subscription) -> None:
        with self._lock:
            if sub in self._subs:
                self._subs.remove(sub)
                self._rebuild_routes()

    def _rebuild_routes(self) -> None:
        routes: dict[str, list[Subscription]] = {}
        for sub in self._subs:
            targets = MESSAGES.keys() if "*" in sub.names else sub.names
            for n in targets:
                routes.setdefault(n, []).append(sub)
        self._by_name = routes

    def add_tap(
        self, callback: Callable[[bytes, int], None], frames: bool = True
    ) -> Callable[[], None]:
        """Call `callback(data, t_host_ns)` in the reader thread for every
        received delimited frame (`frames=True`: encoded, with its 0x00,
        valid or not), or for every chunk exactly as read from the transport
        (`frames=False`: what a log records). Returns a function that removes
        the tap. A tap that raises is removed; `check()` re-raises its error."""
        with self._lock:
            if frames:
                self._taps = [*self._taps, callback]
            else:
                self._chunk_taps = [*self._chunk_taps, callback]

        def remove() -> None:
            with self._lock:
                self._taps = [t for t in self._taps if t is not callback]
                self._chunk_taps = [t for t in self._chunk_taps if t is not callback]

        return remove

    # ------------------------------------------------------------ reader

    def _set_lost(self, err: RotorlinkError) -> None:
        if self._lost is None and not self._closing:
            self._lost = err
            self._fail_pending(err)
            for sub in list(self._subs):
                sub._wake()
            self._hello_event.set()

    def _fail_pending(self, err: BaseException) -> None:
        with self._lock:
            waiting = [*self._pending.values(), *self._timesync.values()]
        for p in waiting:
            if p.reply is None:
                p.reply = err
            p.event.set()

    def _read_loop(self) -> None:
        transport = self.transport
        while not self._closing:
            try:
                data = transport.read()
            except TransportClosed:
                return
            except TransportError as exc:
                self._set_lost(BoardLost(f"board lost: {exc}"))
                return
            now_ns = time.time_ns()
            try:
                if data:
                    self._on_bytes(data, now_ns)
                self._watch_silence()
            except Exception as exc:  # a bug must not silently kill the reader
                log.exception("reader failed")
                self._set_lost(BoardLost(f"host reader failed: {exc!r}"))
                return

    def _watch_silence(self) -> None:
        if self.info is None or self._lost is not None or self._closing or self._quiet:
            return
        now = time.monotonic()
        quiet = now - self._last_rx
        if quiet > self.link_timeout:
            self._set_lost(
                BoardLost(
                    f"board lost: nothing valid received on {self.transport.url} "
                    f"for {quiet:.1f} s (unplugged, reset or stopped?)"
                )
            )
        elif now - self._last_sync >= self.sync_interval:
            # one background TIMESYNC round: tracks the clock's drift, and
            # keeps a board that streams nothing answering
            self._last_sync = now
            t_send = time.time_ns()
            with self._lock:
                self._bg_sync[t_send] = now
                for old in [t for t, at in self._bg_sync.items() if now - at > 10.0]:
                    del self._bg_sync[old]
            with contextlib.suppress(RotorlinkError):
                self.send("TIMESYNC_REQ", host_time_ns=t_send)

    def _on_bytes(self, data: bytes, now_ns: int) -> None:
        self._note_raw(data)
        self._tap_chunks(data, now_ns)
        if self._taps:
            self._tap_frames(data, now_ns, self._taps)
        self._decode(data, now_ns)

    def _note_raw(self, data: bytes) -> None:
        if self.info is None and len(self._rx_raw) < self._rx_raw_limit:
            self._rx_raw += data[: self._rx_raw_limit - len(self._rx_raw)]

    def _tap_chunks(self, data: bytes, now_ns: int) -> None:
        for tap in self._chunk_taps:
            try:
                tap(data, now_ns)
            except Exception as exc:
                self._callback_failed(exc)
                with self._lock:
                    self._chunk_taps = [t for t in self._chunk_taps if t is not tap]

    def _decode(self, data: bytes, now_ns: int) -> None:
        events = self._decoder.feed(data)
        for ev in events:
            if isinstance(ev, DecodeError):
                if not self._synced:
                    # a stream opened mid-frame: what comes before the first
                    # valid frame is the tail of one sent before we listened
                    self._counters.bytes_skipped += len(ev.data) + 1
                    pre = self._presync_errors
                    pre[ev.kind] = pre.get(ev.kind, 0) + 1
                    continue
                with self._lock:
                    c = self._counters.decode_errors
                    c[ev.kind] = c.get(ev.kind, 0) + 1
                continue
            self._on_message(ev, now_ns)
        self._counters.seq_gaps = self._decoder.seq_gaps

    def _tap_frames(
        self, data: bytes, now_ns: int, taps: list[Callable[[bytes, int], None]]
    ) -> None:
        parts = data.split(b"\x00")
        parts[0] = self._partial + parts[0]
        self._partial = parts.pop()
        for part in parts:
            if not part:
                continue
            frame = part + b"\x00"
            for tap in taps:
                try:
                    tap(frame, now_ns)
                except Exception as exc:
                    self._callback_failed(exc)
                    with self._lock:
                        self._taps = [t for t in self._taps if t is not tap]

    def _callback_failed(self, exc: BaseException) -> None:
        log.debug("callback raised %r; removed", exc)
        self._counters.callback_errors += 1
        if self._callback_error is None:
            self._callback_error = exc

    def _on_message(self, msg: Message, now_ns: int) -> None:
        self._synced = True
        name = msg.name
        self._last_rx = time.monotonic()
        c = self._counters
        c.frames_ok += 1
        c.by_message[name] = c.by_message.get(name, 0) + 1
        if name == "ACK" or name == "NACK":
            seq = msg.field("seq")
            with self._lock:
                pending = self._pending.get(seq)
            if pending is not None and msg.field("msg_id") == pending.msg_id:
                pending.reply = msg
                pending.event.set()
        elif name == "TIMESYNC":
            echo = msg.field("host_time_ns")
            board_us = msg.field("board_time_us")
            with self._lock:
                pending = self._timesync.get(echo)
                background = self._bg_sync.pop(echo, None) is not None
            if pending is not None or background:
                self._add_sync_point(echo, now_ns, board_us)
            if pending is not None:
                pending.rx_ns = now_ns
                pending.reply = msg
                pending.event.set()
            self._unwrap.anchor(board_us)
        elif name == "STATUS":
            self.status = msg
            self.status_time_ns = now_ns
        elif name == "HELLO":
            with self._lock:
                self._hellos.append(msg)
            self._hello_event.set()
        elif name == "TEXT":
            log.info("board: %s", msg.field("text").decode("utf-8", "replace"))
        subs = self._by_name.get(name)
        if subs:
            idx = _TIME_FIELD.get(name)
            t_board = self._unwrap(msg[idx]) if idx is not None else None
            sample = Sample(msg, t_board, now_ns)
            for sub in subs:
                try:
                    sub._push(sample)
                except Exception as exc:
                    self._callback_failed(exc)
                    sub.close()
        elif name in _TIME_FIELD:
            self._unwrap(msg[_TIME_FIELD[name]])


def connect(
    url: str,
    *,
    timeout: float = DEFAULT_TIMEOUT,
    baudrate: int = DEFAULT_BAUD,
    handshake: bool = True,
    link_timeout: float = LINK_TIMEOUT,
    sync_interval: float = SYNC_INTERVAL,
) -> Board:
    """Open `url` (see `rotorlink.transport`) and start a session on it."""
    transport = open_transport(url, baudrate=baudrate)
    try:
        return Board(
            transport,
            timeout=timeout,
            handshake=handshake,
            link_timeout=link_timeout,
            sync_interval=sync_interval,
        )
    except BaseException:
        transport.close()
        raise
