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
            if s is not None:
                print(s.t_board_us, board.clock.to_host_ns(s.t_board_us), s.msg.accel)
    # leaving the block disarms the board and closes the port, also on Ctrl-C

API (everything else is private):

- `connect(url, *, timeout=1.0, baudrate=921600, handshake=True,
  link_timeout=2.0, sync_interval=1.0, reopen_on_reset=False,
  rx_coalesce=0.005, rx_coalesce_unwatched=0.02) -> Board`; `Board(transport, ...)` for a transport
  opened by hand. The session is here; the receive side (bulk decode,
  batches, subscriptions) in rotorlink.rx, the typed commands in
  rotorlink.commands, the clock fit in rotorlink.clock.
- `board.info: BoardInfo` (from HELLO) and `board.clock: ClockSync` (board
  µs -> host ns, with the uncertainty from the best round trip): never None;
  before the handshake they raise NotConnected (`board.connected` says
  whether a session is open). `board.status` (latest STATUS message or
  None), `board.board_counters` (its counters as a dict), `board.counters:
  LinkCounters` (host side).
- Commands wait for ACK and return None, or raise `CommandRefused` (one
  subclass per NACK error: `RefusedSafety`, `NoSession`, `OutOfRange`, ...,
  with `error_name` and `detail_name`), `CommandTimeout`, `BoardLost` or
  `BoardReset`: `arm`, `disarm`, `configure_output`, `configure_output_rate`,
  `configure_stream`, `configure_failsafe`, `configure_arming`,
  `configure_imu`, `configure_loadcell`, `configure_rpm`, `configure_rc`,
  `tare`, `reboot`, and `command(name, **raw_fields)` for any of them
  (rotorlink.commands).
- `set_outputs({channel: pulse_us})` and `send(name, **raw_fields)` are
  unacknowledged.
- `subscribe(name_or_names, callback=None, maxlen=10000, low_latency=False)
  -> Subscription`:
  `Sample`s of the given messages ("*" for every message). Without a
  callback, samples queue (oldest dropped and counted when full): `get()`,
  `drain()`, iteration. With a callback, it is called in the reader thread.
- `add_batch_tap(callback) -> remove`: `callback(batch: RxBatch)` in the
  reader thread once per read: `batch.data` (the received bytes through
  the read's last 0x00: whole frames as received, valid or not: what `log`
  records and a raw forwarder relays), `batch.t_host_ns`, `batch.messages`
  (typed, in order), `batch.errors`, `batch.samples(names)` and
  `batch.capture()` (numpy). See rotorlink.rx. This is the cheap path: no
  Python runs per frame for it.
- `add_tap(callback, frames=True) -> remove`: `callback(data: bytes,
  t_host_ns: int)` for every delimited frame as received, or with
  `frames=False` for every chunk exactly as read (older API; per frame
  costs a call per frame).
  Pass `handshake=False`, add the tap, then call `handshake()` to see it all.
- `handshake() -> BoardInfo` (discards what was queued on the line before
  it), `timesync(rounds=8) -> ClockSync`, `check()` (raises BoardLost,
  BoardReset or a callback's exception), `close()`; `Board` is a context
  manager.

Deadlines count link time, not wall time: while received bytes wait unread
(the transport's `in_waiting()`) or the reader is still working through a
read, no command, TIMESYNC, HELLO or link watchdog times out; nor does time
in which this process did not run (a wait's look, a reader's turn, that
comes later than it asked for counts only the time it asked for: on a
machine that froze both the host and the board, the host first back finds
nothing unread). Only time in which the link was drained and silent, and
the host watched it, counts. A busy host therefore sees late answers, never
false timeouts; a silent link still fails after `timeout` (or
`link_timeout`) of link time with the same errors (later in wall time on a
starved host; a command's wait is bounded in wall time by BUSY_LINK_FACTOR).

Intake: the reader decodes each read in bulk (rotorlink.rx). When nobody
waits for an answer or a sample, it lets `rx_coalesce` seconds (5 ms) of
bytes gather between reads (one wake-up per 5 ms instead of per emulator
write: the cost per frame then is a few hundred ns), and
`rx_coalesce_unwatched` (20 ms) while no subscription is open (taps only:
a recorder such as `log`; a wake-up costs more than a read's decode); a
pending command, TIMESYNC, or handshake wakes it at once, and so does a
`get()` waiting on a `subscribe(..., low_latency=True)` queue.
`rx_coalesce=0` turns both off (the forwarder does: its taps are live).

A reset the host did not ask for (a boot HELLO, a STATUS whose uptime went
back or whose session flag cleared) raises BoardReset with the board's
reset cause from `check()`, `command()`, `send()`/`set_outputs()` and a
waiting `get()`. The reader judges it in the order it receives frames: from
the HELLO that opened the session on, even while `handshake()` still runs
its TIMESYNC rounds (a reset then is reported by the next `check()`, as one
just after the handshake would be); each handshake starts the session's
state, the clock fit included, anew at its flush. With
`reopen_on_reset=True` the Board opens a new session first and raises
BoardReset(reopened=True) once; later calls work again (the board's
settings are back to their defaults: configure it again).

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
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, cast

from rotorlink.clock import ClockSync, fit_clock
from rotorlink.commands import (
    ARM_MAGIC,
    OUTPUT_CHANNELS,
    PWM_GROUPS,
    REBOOT_MAGIC,
    Commands,
    enum_name,
    enum_value,
    rate_group_of,
)
from rotorlink.errors import (
    NACK_EXCEPTIONS,
    BoardLost,
    BoardReset,
    CommandRefused,
    CommandTimeout,
    InvalidArgument,
    LinkLost,
    NoBoardAnswer,
    NotConnected,
    PortBusy,
    RotorlinkError,
    TransportClosed,
    TransportError,
)
from rotorlink.protocol.catalogue import (
    CATALOGUE_HASH,
    ENUMS,
    MESSAGES,
    PROTOCOL_VERSION,
    message_spec,
)
from rotorlink.protocol.codec import Encoder
from rotorlink.protocol.message import Message
from rotorlink.protocol.messages import HELLO
from rotorlink.protocol.session import check_hello
from rotorlink.rx import LinkCounters, Receiver, RxBatch, Sample, Subscription
from rotorlink.transport import DEFAULT_BAUD, Transport, open_transport

__all__ = [
    "ARM_MAGIC",
    "OUTPUT_CHANNELS",
    "PWM_GROUPS",
    "REBOOT_MAGIC",
    "Board",
    "BoardInfo",
    "ClockSync",
    "LinkCounters",
    "RxBatch",
    "Sample",
    "Subscription",
    "connect",
    "enum_name",
    "enum_value",
    "fit_clock",
    "rate_group_of",
]

log = logging.getLogger("rotorlink.board")

DEFAULT_TIMEOUT = 1.0
"""Seconds of link time a command waits for its ACK, and the handshake for HELLO."""
LINK_TIMEOUT = 2.0
"""Seconds of silence (nothing valid, nothing unread, this process running) after
which the board counts as lost."""
SYNC_INTERVAL = 1.0
"""Seconds between the reader's background TIMESYNC rounds."""
SYNC_WINDOW = 64
"""Round trips the clock fit keeps (about a minute at SYNC_INTERVAL)."""
HELLO_ATTEMPTS = 3
RX_COALESCE = 0.005
"""Seconds the reader lets bytes gather between reads when nobody waits: the
latency bound of a subscription's samples."""
RX_COALESCE_UNWATCHED = 0.02
"""The same while no subscription is open (only taps, a recorder's path, or
nobody): nobody looks at the samples live, and each wake-up costs more than
decoding a read (about 100 us of CPU on a 2-core VM against 0.6 us a frame),
so a quarter of the wake-ups halves the intake's CPU. 20 ms at 921600 baud is
1.8 KB, under a pty's or tty's 4 KB read buffer."""
WAIT_SLICE = 0.02
"""Seconds between a waiter's looks at the link (is anything still unread?)."""
FLUSH_WAIT = 10.0
"""Wall seconds the handshake waits at most for the reader to discard the backlog: a
bound for a reader held by a tap that hangs, not a timing (a reader starved of the
CPU gets there late, and HELLO_REQ must not go out before: its answer would be
discarded with the backlog)."""
CLOSE_DISARM_WALL_S = 1.0
"""Wall seconds close() waits for its DISARM's ACK at most (the DISARM itself is sent
at once; the board's own failsafe covers a board that never hears it)."""
BUSY_LINK_FACTOR = 10.0
BUSY_LINK_MIN_S = 10.0
"""A wait of `wait` s of link time ends after at most wait + max(BUSY_LINK_FACTOR
* wait, BUSY_LINK_MIN_S) s of wall time however busy the link: a link that
keeps delivering data that is not the reply (a command lost on its way while
telemetry streams on) must still time out, while a host starved of the CPU
for seconds, whose unread bytes stop the clock, does not."""
SILENCE_TURN_SLACK = 0.05
"""Seconds a reader turn may take beyond its read's timeout (and the coalescing
wait) and still count whole as link-quiet time; the rest of a longer turn is
time this process did not run."""
STATUS_SESSION_FLAG = 1 << 1
"""STATUS.flags bit1: session open (protocol/catalogue.toml)."""

_SPECIAL = ("ACK", "NACK", "TIMESYNC", "STATUS", "HELLO", "TEXT")
_STATUS_ID = MESSAGES["STATUS"].msg_id
_ST_UPTIME = MESSAGES["STATUS"].by_name["uptime_ms"].index
_ST_CAUSE = MESSAGES["STATUS"].by_name["reset_cause"].index
_ST_FLAGS = MESSAGES["STATUS"].by_name["flags"].index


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


class _Wake:
    """The reader's nudge: `set()` ends the current or next `wait()` early.

    A bare lock rather than threading.Event: the reader waits once per read
    (the coalescing pause), and Event.wait builds a Condition and a waiter
    lock each time, which costs more than the read's decode on this path.
    The lock is held while no nudge is pending; set() releases it, wait()
    takes it back (and so consumes the nudge)."""

    __slots__ = ("_lock",)

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._lock.acquire()

    def set(self) -> None:
        with contextlib.suppress(RuntimeError):  # already set: one nudge is enough
            self._lock.release()

    def clear(self) -> None:
        """Drop a pending nudge (one for a wait that has been served)."""
        self._lock.acquire(blocking=False)

    def wait(self, timeout: float) -> bool:
        """Up to `timeout` s; True if nudged (the nudge is consumed)."""
        return self._lock.acquire(timeout=timeout)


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


# --------------------------------------------------------------------- Board


class Board(Commands):
    """A session with one board over an open transport (see module docstring)."""

    def __init__(
        self,
        transport: Transport,
        *,
        timeout: float = DEFAULT_TIMEOUT,
        handshake: bool = True,
        link_timeout: float = LINK_TIMEOUT,
        sync_interval: float = SYNC_INTERVAL,
        reopen_on_reset: bool = False,
        rx_coalesce: float = RX_COALESCE,
        rx_coalesce_unwatched: float = RX_COALESCE_UNWATCHED,
    ) -> None:
        self.transport = transport
        self.timeout = timeout
        self.link_timeout = link_timeout
        self.sync_interval = sync_interval
        self.reopen_on_reset = reopen_on_reset
        self.rx_coalesce = rx_coalesce
        self.rx_coalesce_unwatched = rx_coalesce_unwatched
        self._info: BoardInfo | None = None
        self._clock: ClockSync | None = None
        self.status: Message | None = None
        self.status_time_ns = 0
        self._encoder = Encoder()
        self._lock = threading.Lock()
        self._pending: dict[int, _Pending] = {}
        self._timesync: dict[int, _Pending] = {}
        self._hello_event = threading.Event()
        self._hellos: list[Message] = []
        self._subs: list[Subscription] = []
        self._taps: list[Callable[[bytes, int], None]] = []
        self._chunk_taps: list[Callable[[bytes, int], None]] = []
        self._partial = b""
        self._rx = Receiver(
            transport.aligned,
            (MESSAGES[n].msg_id for n in _SPECIAL),
            self._on_special,
            self._board_us_at,
        )
        self._rx.on_callback_error = self._callback_failed
        self._counters = self._rx.counters
        self._lost: RotorlinkError | None = None
        self._reset: BoardReset | None = None
        self._callback_error: BaseException | None = None
        self._last_rx = time.monotonic()
        # the reader's count of link-quiet time (see _watch_silence): the wall time
        # of its last turn, and the quiet seconds counted since the last valid frame
        self._turn_at = self._last_rx
        self._quiet_s = 0.0
        self._last_sync = time.monotonic()
        self._bg_sync: dict[int, float] = {}
        self._sync_points: deque[tuple[int, int, int]] = deque(maxlen=SYNC_WINDOW)
        self._closing = False
        self._close_by: float | None = None  # set by close(): the wall bound of its DISARM
        self._quiet = False
        self._reset_expected = False
        self._last_uptime_ms = -1
        # the HELLO that opened the session, in the order the reader received it (the
        # reader's own state): set by the first session-opening HELLO after a
        # handshake's flush, cleared by the next flush. From it on, a boot HELLO or a
        # STATUS whose uptime went back is a reset of this session, whether or not
        # handshake() has returned yet (its TIMESYNC rounds follow the HELLO)
        self._opened_by: Message | None = None
        self._session_board_us = -1
        self._rx_raw = bytearray()
        self._rx_raw_limit = 64
        # the reader's state, read by waiters: how many wait for an answer
        # (no coalescing then), since when it sits in read() with nothing
        # left to work through (None while it works)
        self._waiters = 0
        self._wake = _Wake()
        self._idle_since: float | None = None
        self._flush_req = threading.Event()
        self._flush_done = threading.Event()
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
                # leaving (a `with` block, Ctrl-C): the DISARM is sent at once; its ACK
                # is waited for at most CLOSE_DISARM_WALL_S of wall time, however busy
                # the link, so a Ctrl-C never hangs on a board that does not answer
                self._close_by = time.monotonic() + CLOSE_DISARM_WALL_S
                with contextlib.suppress(RotorlinkError):
                    self.disarm(timeout=min(self.timeout, 0.5))
        finally:  # a second Ctrl-C during the DISARM still closes the port
            self._closing = True
            self._wake.set()
            if self._reader is not threading.current_thread():
                self._reader.join(timeout=self.transport.read_timeout + 1.0)
            self.transport.close()
            for sub in list(self._subs):
                sub._wake()
            self._fail_pending(BoardLost(f"{self.transport.url}: session closed"))

    @property
    def closed(self) -> bool:
        return self._closing

    @property
    def connected(self) -> bool:
        """True once a handshake opened the session (and it was not lost)."""
        return self._info is not None and self._lost is None and not self._closing

    @property
    def info(self) -> BoardInfo:
        """What the board said in the HELLO that opened the session."""
        if self._info is None:
            raise NotConnected(f"{self.transport.url}: no session yet: board.info is known "
                               "after the handshake (connect(), or handshake())")
        return self._info

    @property
    def clock(self) -> ClockSync:
        """Board clock -> host clock, fitted from every TIMESYNC round so far."""
        if self._clock is None:
            raise NotConnected(f"{self.transport.url}: no clock yet: board.clock is known "
                               "after the handshake's TIMESYNC (connect(), or handshake())")
        return self._clock

    def check(self) -> None:
        """Raise BoardLost (BoardReset after a reset) if the board is gone, or
        the exception a callback raised. With `reopen_on_reset`, a reset is
        raised once, after the new session is open."""
        if self._callback_error is not None:
            err, self._callback_error = self._callback_error, None
            raise err
        if self._reset is not None:
            if self.reopen_on_reset:
                err = self._reset
                self._reset = None
                self.handshake()
                raise BoardReset(err.url, err.cause, err.cause_code, err.seen_by, reopened=True)
            raise self._reset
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
        with self._lock, self._rx.lock:
            c = self._counters.copy()
        c.bytes_in = self.transport.bytes_in
        c.bytes_out = self.transport.bytes_out
        return c

    # ---------------------------------------------------------- deadlines

    def _want_data(self, delta: int) -> None:
        """A thread starts (+1) or stops (-1) waiting for something from the
        board: while anyone waits, the reader reads as soon as bytes arrive."""
        with self._lock:
            self._waiters += delta
        if delta > 0:
            self._wake.set()

    def _backlog(self) -> bool:
        """True while received bytes wait unread or the reader works on a read."""
        return self._idle_since is None or self.transport.in_waiting() > 0

    def _await(self, event: threading.Event, wait: float,
               ready: Callable[[], bool] | None = None) -> bool:
        """Wait until `ready()` (default: `event` is set), for up to `wait`
        seconds of link time: time in which received bytes waited unread, or
        the reader was still working through what it read, does not count
        (the answer may be in there), nor does time in which this process did
        not run (a look counts at most the WAIT_SLICE it waited for). `event`
        wakes the wait early. `hard` (wall time) bounds a wait however busy or
        late."""
        done = event.is_set if ready is None else ready
        self._want_data(1)
        try:
            left = wait
            last = time.monotonic()
            hard = last + wait + max(BUSY_LINK_FACTOR * wait, BUSY_LINK_MIN_S)
            if self._close_by is not None:
                hard = min(hard, self._close_by)
            while True:
                if done():
                    return True
                last_slice = min(max(left, 0.0), WAIT_SLICE)
                event.wait(last_slice)
                if done():
                    return True
                if self._lost is not None or self._closing or self._reset is not None:
                    return False
                now = time.monotonic()
                if now >= hard:  # data kept coming, never the reply
                    return done()
                idle = self._idle_since
                if idle is None or self.transport.in_waiting() > 0:
                    last = now  # bytes wait or are being worked through: no time passes
                    continue
                # a look later than the slice it asked for counts as that slice: the
                # rest is time this process did not run (a host starved of the CPU, or
                # a frozen machine whose board, stopped too, had no chance to answer:
                # the host, first back, finds nothing unread and must not count the gap)
                left -= min(now - max(last, idle), last_slice)
                last = now
                if left <= 0:
                    return done()
        finally:
            self._want_data(-1)

    # ---------------------------------------------------------- handshake

    def handshake(self) -> BoardInfo:
        """HELLO_REQ until a HELLO opens the session (done by the constructor
        unless `handshake=False`); then a TIMESYNC. What the line held before
        is discarded first (a busy line's backlog is nobody's answer). Raises
        CatalogueMismatch (both sides' version and hash), PortBusy, or
        NoBoardAnswer (what was sent, what came back)."""
        self._reset = None  # a new session starts: the old one's reset is moot
        self._flush_input()
        sent: list[bytes] = []
        per_try = self.timeout / HELLO_ATTEMPTS
        for _ in range(HELLO_ATTEMPTS):
            _, frame = self._encode(
                "HELLO_REQ", proto_version=PROTOCOL_VERSION, catalogue_hash=CATALOGUE_HASH
            )
            frame = b"\x00" + frame
            sent.append(frame)
            self._write(frame)
            info = self._await_hello(per_try)
            if info is not None:
                return info
        raise NoBoardAnswer(self._no_answer_text(sent))

    def _await_hello(self, per_try: float) -> BoardInfo | None:
        found: list[BoardInfo] = []

        def ready() -> bool:
            self._hello_event.clear()
            with self._lock:
                hellos, self._hellos = self._hellos, []
            for hello in hellos:
                check_hello(cast(HELLO, hello))
                if hello.field("session_open"):
                    found.append(BoardInfo.from_hello(hello))
                    return True
            return self._lost is not None

        self._await(self._hello_event, per_try, ready)
        if self._lost is not None and not found:
            if isinstance(self._lost, PortBusy):
                raise self._lost
            raise NoBoardAnswer(
                f"{self.transport.url}: the link failed during the handshake ({self._lost})"
            ) from self._lost
        if not found:
            return None
        info = found[0]
        self._info = info
        try:
            self.timesync()
        except RotorlinkError:
            if self._reset is None:
                raise
            # the board reset after its HELLO opened this session (the reader saw
            # it): as for a reset a moment after handshake() returns, the next
            # check() or command reports it (and reopens, with reopen_on_reset)
            return info
        clock = self._clock
        if self._reset is None and clock is not None:
            self._session_board_us = clock.board_time_us
        return info

    def _flush_input(self) -> None:
        """Have the reader drop what the line holds and start the stream anew
        (and the session's state with it: see `_new_stream`)."""
        if not self._reader.is_alive() or self._lost is not None:
            with self._lock:
                self._hellos = []
            return
        self._flush_done.clear()
        self._flush_req.set()
        self._wake.set()
        end = time.monotonic() + FLUSH_WAIT
        while not self._flush_done.wait(WAIT_SLICE):
            if not self._reader.is_alive() or self._lost is not None \
                    or time.monotonic() >= end:
                break

    def _new_stream(self) -> None:
        """The reader, at a handshake's flush: what it reads from here on is the
        new session's, in order. Done here, not by the handshake's thread, so no
        frame is judged by the state of the wrong session: a HELLO or STATUS read
        before the flush belongs to the old one, everything after to the new."""
        self.transport.reset_input()
        self._rx.reset()
        self._partial = b""
        with self._lock:
            self._hellos = []
            # a board that reset has restarted its clock: the old rounds would bend
            # the new session's fit (the handshake's TIMESYNC refits from its own)
            self._sync_points.clear()
            self._bg_sync.clear()
        self._opened_by = None
        self._reset = None
        self._session_board_us = -1

    def _no_answer_text(self, sent: list[bytes]) -> str:
        with self._lock:
            raw = bytes(self._rx_raw)
        c = self.counters
        got_total = self.transport.bytes_in
        if got_total == 0:
            got = "nothing came back"
        else:
            rejected = dict(self._rx.presync_errors)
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
        """Send a command and wait for its ACK; raise on NACK or timeout
        (`timeout` seconds of link time: see the module docstring)."""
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
            if not self._await(pending.event, wait):
                if self._reset is not None:
                    raise self._reset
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

    def _expect_reset(self, expected: bool = True) -> None:
        self._reset_expected = expected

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
                if not self._await(pending.event, wait):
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
        if answered == 0 or self._clock is None:
            raise CommandTimeout("TIMESYNC_REQ", -1, wait)
        return self._clock

    def _add_sync_point(self, t_send: int, t_recv: int, board_us: int) -> None:
        with self._lock:
            self._sync_points.append((t_send, t_recv, board_us))
            points = list(self._sync_points)
        self._clock = fit_clock(points)

    def _board_us_at(self, t_host_ns: int) -> int | None:
        clock = self._clock
        return None if clock is None else clock.to_board_us(t_host_ns)

    def _clock_ns_to_us(self, t_host_ns: int) -> int:
        v = self._board_us_at(t_host_ns)
        return 0 if v is None else v

    # ---------------------------------------------------------- subscriptions

    def subscribe(
        self,
        names: str | Iterable[str],
        callback: Callable[[Sample], None] | None = None,
        maxlen: int = 10000,
        low_latency: bool = False,
    ) -> Subscription:
        """Samples of the named messages ("*" for all); see Subscription for
        `low_latency`."""
        wanted = frozenset([names] if isinstance(names, str) else names)
        for n in wanted:
            if n != "*":
                message_spec(n)
        sub = Subscription(self, wanted, callback, maxlen, low_latency)
        with self._lock:
            self._subs = [*self._subs, sub]
            self._rx.set_subs(self._subs)
        return sub

    def _unsubscribe(self, sub: Subscription) -> None:
        with self._lock:
            if sub in self._subs:
                self._subs = [s for s in self._subs if s is not sub]
                self._rx.set_subs(self._subs)

    def _note_drops(self, n: int) -> None:
        self._counters.queue_drops += n

    def add_batch_tap(self, callback: Callable[[RxBatch], None]) -> Callable[[], None]:
        """Call `callback(batch)` in the reader thread once per read (see
        rotorlink.rx.RxBatch). Returns a function that removes the tap. A tap
        that raises is removed; `check()` re-raises its error."""
        with self._lock:
            self._rx.batch_taps = [*self._rx.batch_taps, callback]

        def remove() -> None:
            with self._lock:
                self._rx.batch_taps = [t for t in self._rx.batch_taps if t is not callback]

        return remove

    def add_tap(
        self, callback: Callable[[bytes, int], None], frames: bool = True
    ) -> Callable[[], None]:
        """Call `callback(data, t_host_ns)` in the reader thread for every
        received delimited frame (`frames=True`: encoded, with its 0x00,
        valid or not), or for every chunk exactly as read from the transport
        (`frames=False`). Returns a function that removes the tap. A tap that
        raises is removed; `check()` re-raises its error. (`add_batch_tap`
        is the cheaper path for the same bytes.)"""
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
        wake = self._wake
        while not self._closing:
            if self._flush_req.is_set():
                self._flush_req.clear()
                self._new_stream()
                self._flush_done.set()
            self._idle_since = time.monotonic()
            try:
                data = transport.read()
            except TransportClosed:
                return
            except PortBusy as exc:
                self._set_lost(exc)
                return
            except TransportError as exc:
                self._set_lost(BoardLost(f"board lost: {exc}"))
                return
            if data:
                self._idle_since = None
                if self._flush_req.is_set():
                    continue  # read before the handshake asked: part of the backlog
            now_ns = time.time_ns()
            try:
                if data:
                    self._on_bytes(data, now_ns)
                    self._idle_since = time.monotonic()
                self._watch_silence()
            except Exception as exc:  # a bug must not silently kill the reader
                log.exception("reader failed")
                self._set_lost(BoardLost(f"host reader failed: {exc!r}"))
                return
            if not data:
                continue
            # A nudge left from a waiter this read already served must not cut
            # the pause short; one that comes after the clear either shows in
            # the checks below or ends the pause (waiters count, then nudge).
            wake.clear()
            if not self._waiters and not self._flush_req.is_set() and not self._closing:
                # nobody waits: let a few ms of bytes gather, read them in one go
                pause = self._coalesce()
                if pause > 0:
                    wake.wait(pause)

    def _coalesce(self) -> float:
        """The reader's pause between reads while nobody waits: rx_coalesce
        while a subscription is open, else (taps only) rx_coalesce_unwatched;
        rx_coalesce=0 turns both off."""
        c = self.rx_coalesce
        if c <= 0 or self._subs:
            return c
        return max(c, self.rx_coalesce_unwatched)

    def _watch_silence(self) -> None:
        """Once per reader turn: count the link's quiet time, declare the board
        lost after `link_timeout` s of it, and send the background TIMESYNC.

        Quiet time is counted per turn, at most one read's timeout (plus
        SILENCE_TURN_SLACK) per turn: a turn that took longer is this process
        not running (a starved host, a frozen machine), not the board being
        silent; a machine that stopped the board too shows nothing unread when
        the host, first back, looks, and the whole gap would read as a lost
        board. A valid frame starts the count anew."""
        now = time.monotonic()
        turn_start, self._turn_at = self._turn_at, now
        if self._last_rx >= turn_start:  # a valid frame in this turn
            self._quiet_s = now - self._last_rx
        else:
            cap = self.transport.read_timeout + self._coalesce() + SILENCE_TURN_SLACK
            self._quiet_s += min(now - turn_start, cap)
        if self._info is None or self._lost is not None or self._closing or self._quiet:
            return
        quiet = self._quiet_s
        if quiet > self.link_timeout:
            if self.transport.in_waiting() > 0:
                return  # bytes wait unread: the board is not silent, we are late
            self._set_lost(
                BoardLost(
                    f"board lost: nothing valid received on {self.transport.url} "
                    f"for {quiet:.1f} s of link time ({now - self._last_rx:.1f} s of wall "
                    "time; unplugged, reset or stopped?)"
                )
            )
        elif now - self._last_sync >= self.sync_interval and self._reset is None:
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
        if self._info is None and len(self._rx_raw) < self._rx_raw_limit:
            self._rx_raw += data[: self._rx_raw_limit - len(self._rx_raw)]
        for tap in self._chunk_taps:
            try:
                tap(data, now_ns)
            except Exception as exc:
                self._callback_failed(exc)
                with self._lock:
                    self._chunk_taps = [t for t in self._chunk_taps if t is not tap]
        if self._taps:
            self._tap_frames(data, now_ns, self._taps)
        batch = self._rx.feed(data, now_ns)
        if batch is not None and batch.messages:
            self._last_rx = time.monotonic()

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

    # ------------------------------------------------- replies (reader thread)

    def _on_special(self, msg: Message, now_ns: int) -> None:
        """A message the session acts on (rx.Receiver calls this per reply)."""
        if msg[1] == _STATUS_ID:  # the frequent one first, by tuple index
            self.status = msg
            self.status_time_ns = now_ns
            self._judge_status(msg)
            return
        name = msg.name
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
            self._rx.anchor_on(board_us)
        elif name == "HELLO":
            if self._opened_by is None:
                # no session yet in this stream: every HELLO goes to the handshake
                # (a boot HELLO before the answer, a mismatch's answer are its to judge);
                # the first that opens a session opens it here, in stream order
                if msg.field("session_open") and msg.field("proto_version") == PROTOCOL_VERSION \
                        and msg.field("catalogue_hash") == CATALOGUE_HASH:
                    self._opened_by = msg
                    self._last_uptime_ms = -1
                    self._reset_expected = False
                    self._quiet = False
                with self._lock:
                    self._hellos.append(msg)
                self._hello_event.set()
            elif not msg.field("session_open"):
                # after the session's HELLO, a HELLO saying no session is the one the
                # board sends at boot (an answer to a retried HELLO_REQ says open)
                self._board_reset(msg.field("reset_cause"), "the HELLO it sends at boot")
        elif name == "TEXT":
            log.info("board: %s", msg.field("text").decode("utf-8", "replace"))

    def _judge_status(self, st: Message) -> None:
        uptime = st[_ST_UPTIME]
        last, self._last_uptime_ms = self._last_uptime_ms, uptime
        if self._opened_by is None:
            return  # no session in this stream yet: nothing to judge against
        if 0 <= uptime < last:
            self._board_reset(st[_ST_CAUSE],
                              f"a STATUS whose uptime went back ({last} -> {uptime} ms)")
        elif not st[_ST_FLAGS] & STATUS_SESSION_FLAG and self._session_board_us >= 0 \
                and uptime * 1000 > self._session_board_us + 100_000:
            # a STATUS sent well after the session opened, saying it is not:
            # the board lost its session (older STATUS may still be queued)
            self._board_reset(st[_ST_CAUSE], "a STATUS whose session flag cleared")

    def _board_reset(self, cause_code: int, seen_by: str) -> None:
        if self._opened_by is None or self._reset is not None or self._lost is not None:
            return
        if self._reset_expected or self._quiet or self._closing:
            return  # our own REBOOT
        self._counters.board_resets += 1
        err = BoardReset(self.transport.url, enum_name("reset_cause", cause_code), cause_code,
                         seen_by)
        log.warning("%s", err)
        self._reset = err
        self._session_board_us = -1
        self._rx.anchor = None  # the board clock started again
        self._fail_pending(err)
        for sub in list(self._subs):
            sub._wake()


def connect(
    url: str,
    *,
    timeout: float = DEFAULT_TIMEOUT,
    baudrate: int = DEFAULT_BAUD,
    handshake: bool = True,
    link_timeout: float = LINK_TIMEOUT,
    sync_interval: float = SYNC_INTERVAL,
    reopen_on_reset: bool = False,
    rx_coalesce: float = RX_COALESCE,
    rx_coalesce_unwatched: float = RX_COALESCE_UNWATCHED,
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
            reopen_on_reset=reopen_on_reset,
            rx_coalesce=rx_coalesce,
            rx_coalesce_unwatched=rx_coalesce_unwatched,
        )
    except BaseException:
        transport.close()
        raise
