"""The forwarder: board telemetry to N UDP destinations, and (only when
turned on) authenticated commands back.

Forwarding runs inside the Board's reader thread, once per read of the
link. No queue, no extra thread, no waiting, and the work is per read, not
per frame, so a reader that was starved and then reads a large chunk
catches up in one pass instead of building a backlog. While attached
(`low_latency`, the default) the Board does not coalesce reads: each read is
forwarded as it arrives. Raw: on the Board's chunk tap (`add_tap(...,
frames=False)`), which sees each read before the Board decodes it, so raw
frames leave without waiting for the Board's decode (a raw forwarder sends
bytes as received and needs no decoded message; the decode before the taps
took a median 20-25 us, p99 about 45 us, of the added latency at full
telemetry in bench-forward). The read's whole frames (cut at its last
delimiter, the rest held for the next read) go out as one datagram per
destination (split at frame boundaries to stay under MAX_DATAGRAM); only
per-stream rate limits look at single frames. MAVLink: on the Board's batch
intake (`Board.add_batch_tap`, rotorlink.rx), the read's frames decoded once,
in bulk, by the Board; its messages are translated into one list of packed
messages (each packed once), cut into as few datagrams as fit, and the same
datagrams go to every destination (with rate limits: each destination the
messages it wants now). So a datagram holds several whole MAVLink messages
(at most MAX_DATAGRAM bytes), as a byte stream does: pymavlink's udpin and
the viewer parse every message of it.

IMU first: the IMU stream (SCALED_IMU or HIGHRES_IMU and ATTITUDE) is what a
remote controller closes its loop on and what an attitude display shows, at
1 kHz; the other streams run at 10-50 Hz. A read that holds both is sent in
two steps: its IMU samples are translated and sent first, then the rest. So
an IMU sample never waits for the translation of a STATUS, GPS or RC_INPUT
that arrived in the same read (on a quiet 2-core VM their translation took
about 140 us in situ, against the IMU's 20 in Python and 8 through the C
path, rotorlink.forward._fastmav). It costs one more datagram per
destination on those reads only (about 5 % of the reads at full telemetry).
Sequence numbers stay in the order the messages are packed, without gaps.

A send never blocks: a full socket buffer drops the datagram, an ICMP
unreachable is counted, both per destination.

MAVLink output has one sequence counter: telemetry, the 1 Hz HEARTBEAT (a
timer in the inbound thread, not tied to STATUS) and every COMMAND_ACK are
packed on the same MAVLink object under one lock, held until the datagrams
are sent, so each destination sees the sequence in order and without gaps
(except where its own rate limits drop messages). A COMMAND_ACK is
addressed (target_system, target_component) to the command's sender and
sent to every destination like the rest of the stream, so no ground station
sees a gap where another one's ACK went. With a key, every outgoing
MAVLink message is signed.

Inbound datagrams (a ground station's HEARTBEAT, a viewer's nothing) are
read by one small thread. Without `allow_commands` every one is dropped
and counted. With it, each must be authenticated (`rotorlink.forward.auth`)
and only SET_OUTPUTS, DISARM and (with `allow_arm`) ARM reach the board.
"""

from __future__ import annotations

import contextlib
import selectors
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from rotorlink.board import ARM_MAGIC as _ARM_MAGIC
from rotorlink.board import Board, Sample, enum_name
from rotorlink.errors import RotorlinkError
from rotorlink.forward.auth import DEFAULT_WINDOW_S, MavlinkVerifier, RawVerifier
from rotorlink.forward.dest import (
    MAX_DATAGRAM,
    Destination,
    DestinationSpec,
    open_destinations,
    parse_destination,
    parse_rates,
)
from rotorlink.forward.errors import BadDestination
from rotorlink.forward.mavlink import HEARTBEAT_PERIOD_NS, MavlinkTranslator, Packed
from rotorlink.forward.mavlink import STREAMS as MAVLINK_STREAMS
from rotorlink.protocol.catalogue import MESSAGES, MESSAGES_BY_ID
from rotorlink.protocol.codec import DecodeError, StreamDecoder, decode_frame

FORMATS = ("raw", "mavlink")
_IMU_ID_SET = frozenset(MESSAGES[n].msg_id for n in ("IMU", "IMU_BATCH"))
"""The board messages whose MAVLink leaves first in a read (IMU first)."""
RAW_STREAMS = tuple(MESSAGES)
COMMANDS = ("SET_OUTPUTS", "DISARM")
"""What an authenticated sender may command; ARM needs allow_arm as well."""
MAX_PARTIAL = 4 * 248
"""Bytes kept of an unterminated frame (more is garbage: a frame is <= 248)."""


def streams_of(fmt: str) -> tuple[str, ...]:
    """The stream names rate limits may use for a format."""
    if fmt == "raw":
        return RAW_STREAMS
    if fmt == "mavlink":
        return MAVLINK_STREAMS
    raise BadDestination(f"format {fmt!r} is not one of {', '.join(FORMATS)}")


def frame_id(frame: bytes) -> int:
    """The message id of an encoded frame (the second decoded byte), or -1."""
    out: list[int] = []
    i, n = 0, len(frame)
    while i < n and len(out) < 2:
        code = frame[i]
        if code == 0:
            return -1
        i += 1
        end = i + code - 1
        while i < end and i < n and len(out) < 2:
            out.append(frame[i])
            i += 1
        if code < 0xFF and len(out) < 2 and i < n and frame[i] != 0:
            out.append(0)  # the zero a code byte < 0xFF stands for, unless at the end
    return out[1] if len(out) == 2 else -1


#: A `--to` destination with this prefix is a live Foxglove WebSocket feed.
FOXGLOVE_SCHEME = "foxglove://"


@dataclass

class InboundCounters:
    datagrams: int = 0
    ignored: int = 0
    """Datagrams dropped because commands are off (a GCS's HEARTBEATs)."""
    malformed: int = 0
    unknown_messages: int = 0
    refused: int = 0
    """Authenticated but not allowed (ARM without allow_arm, other commands)."""
    forwarded: int = 0
    by_name: dict[str, int] = field(default_factory=dict)


@dataclass
class ForwarderStats:
    format: str
    frames: int
    messages: int
    board_resets: int
    partial_dropped: int
    translate_errors: int
    decode_errors: int
    destinations: dict[str, dict[str, int]]
    inbound: dict[str, Any]
    auth: dict[str, int]
    heartbeats: int = 0
    attached_s: float = 0.0
    """Seconds a board was attached (the span rate limits apply over)."""


class Forwarder:
    """Sends one board's telemetry to `destinations` (see module docstring)."""

    def __init__(
        self,
        destinations: Sequence[DestinationSpec | str],
        fmt: str = "raw",
        *,
        rates: Mapping[str, float] | Iterable[str] = (),
        bind: tuple[str, int] | None = None,
        system_id: int = 1,
        imu: str = "SCALED_IMU",
        allow_commands: bool = False,
        key: bytes | None = None,
        allow_arm: bool = False,
        window_s: float = DEFAULT_WINDOW_S,
        sndbuf: int | None = None,
        on_event: Callable[[str], None] | None = None,
        record_latency: bool = False,
        low_latency: bool = True,
    ) -> None:
        names = streams_of(fmt)
        # foxglove://ADDR:PORT: a live Foxglove WebSocket feed beside the UDP destinations
        fox = [d for d in destinations if isinstance(d, str) and d.startswith(FOXGLOVE_SCHEME)]
        specs = [d if isinstance(d, DestinationSpec) else parse_destination(d, names)
                 for d in destinations if not (isinstance(d, str) and d in fox)]
        for spec in specs:
            bad = set(spec.rates) - set(names)
            if bad:
                raise BadDestination(f"destination {spec}: no {fmt} stream named {sorted(bad)}")
        if isinstance(rates, Mapping):
            default_rates = {k.upper(): float(v) for k, v in rates.items()}
            parse_rates([f"{k}={v}" for k, v in default_rates.items()], names, "--rate")
        else:
            default_rates = parse_rates(rates, names, "--rate")
        if allow_commands and key is None:
            raise BadDestination("commands from the network need a key (--key FILE)")
        if allow_arm and not allow_commands:
            raise BadDestination("--allow-arm needs --allow-commands")
        self.format = fmt
        self.low_latency = low_latency
        """While attached, the Board reads without coalescing (its rx_coalesce
        is 0): each read is forwarded as soon as it arrives. False keeps the
        Board's coalescing (fewer wake-ups; up to the Board's rx_coalesce_unwatched,
        20 ms, more latency while no subscription is open, rx_coalesce with one)."""
        self.allow_commands = allow_commands
        self.allow_arm = allow_arm
        self.on_event = on_event or (lambda _text: None)
        self.destinations: list[Destination] = open_destinations(specs, bind, sndbuf)
        for d in self.destinations:
            d.set_rates(default_rates)
        self._limited = any(d.limits for d in self.destinations)
        self._board: Board | None = None
        self._detach: list[Callable[[], None]] = []
        self._partial = b""
        self._align = False
        self.frames = 0
        self.messages = 0
        self.board_resets = 0
        self.partial_dropped = 0
        self.translate_errors = 0
        self.decode_errors = 0
        self._synced = False
        self._attached_at: float | None = None
        self._attached_s = 0.0
        self.latency_ns: list[int] | None = [] if record_latency else None
        """With record_latency: per chunk, ns from its read to its last datagram sent."""
        self.busy_ns = 0
        """With record_latency: ns spent forwarding (the cost the forwarder adds)."""
        self.cpu_ns = 0
        """With record_latency: CPU ns of the reader thread spent in the forwarder's
        own code (its taps: translation, packing, the sends' system calls), the
        part of the process's CPU that is not the Board's intake."""
        self.translator = MavlinkTranslator(
            system_id=system_id, imu=imu, signing_key=key) if fmt == "mavlink" else None
        self._now_ns = 0
        self._tx = threading.Lock()
        """Held while MAVLink messages are packed and sent: one sequence, in order."""
        self._next_heartbeat_ns: int | None = None
        self.heartbeats = 0
        self.inbound = InboundCounters()
        self.raw_verifier = RawVerifier(key, window_s) if key is not None else None
        self.mav_verifier = MavlinkVerifier(key) if key is not None else None
        self.system_id = system_id
        self.reset_seen = threading.Event()
        self._stop = threading.Event()
        self._selector = selectors.DefaultSelector()
        for d in self.destinations:
            self._selector.register(d.sock, selectors.EVENT_READ, d)
        self.feeds: list[Any] = []
        """Live Foxglove feeds (rotorlink.export.foxglove_live.FoxgloveFeed): one-way."""
        try:
            for spec in fox:
                from rotorlink.export.foxglove_live import FoxgloveFeed, parse_address

                feed = FoxgloveFeed(*parse_address(spec))
                self.feeds.append(feed)
                self.on_event(f"serving Foxglove on {feed.url} (one-way: nothing it receives "
                              "reaches the board)")
        except BaseException:
            for feed in self.feeds:
                feed.close()
            for d in self.destinations:
                d.close()
            raise
        self._inbound_thread = threading.Thread(
            target=self._inbound_loop, name="rotorlink-forward-in", daemon=True)
        self._inbound_thread.start()

    # ---------------------------------------------------------- attaching

    def attach(self, board: Board) -> Forwarder:
        """Start forwarding `board`'s telemetry (detaching from any previous board)."""
        self.detach()
        self._board = board
        self._attached_at = time.monotonic()
        self._partial = b""
        # a byte stream opened mid-frame: what comes before its first
        # delimiter is the tail of a frame sent before we listened
        self._align = not board.transport.aligned
        if self.format == "raw":
            # each read as it arrives, before the Board decodes it (module docstring)
            self._detach.append(board.add_tap(self._on_chunk, frames=False))
        else:
            # the Board's bulk intake: once per read, its whole frames, decoded once
            self._synced = board.transport.aligned
            self._detach.append(board.add_batch_tap(self._on_batch_mavlink))
            self._next_heartbeat_ns = time.monotonic_ns()  # announce ourselves at once
        coalesce = getattr(board, "rx_coalesce", None)
        if self.low_latency and coalesce:
            # the Board may let bytes gather between reads to save wake-ups; a
            # forwarder is there for latency: every read goes out as it arrives
            board.rx_coalesce = 0.0

            def restore(b: Any = board, c: float = coalesce) -> None:
                b.rx_coalesce = c

            self._detach.append(restore)
        hello = board.subscribe("HELLO", callback=self._on_hello)
        self._detach.append(hello.close)
        for feed in self.feeds:
            self._detach.append(board.add_batch_tap(
                lambda batch, f=feed: f.feed(batch.data, batch.t_host_ns)))
        return self

    def detach(self) -> None:
        self._next_heartbeat_ns = None  # no board, no vehicle: the GCS sees the link lost
        for undo in self._detach:
            with contextlib.suppress(Exception):
                undo()
        self._detach = []
        self._board = None
        if self._attached_at is not None:
            self._attached_s += time.monotonic() - self._attached_at
            self._attached_at = None

    def close(self) -> None:
        self.detach()
        self._stop.set()
        self._inbound_thread.join(timeout=2.0)
        self._selector.close()
        for d in self.destinations:
            d.close()
        for feed in self.feeds:
            feed.close()

    def __enter__(self) -> Forwarder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------- outbound

    def _on_chunk(self, data: bytes, t_host_ns: int) -> None:
        if self.latency_ns is not None:
            c0 = time.thread_time_ns()
            self._forward_chunk(data, t_host_ns, time.time_ns())
            self.cpu_ns += time.thread_time_ns() - c0
        else:
            self._forward_chunk(data, t_host_ns, 0)

    def _forward_chunk(self, data: bytes, t_host_ns: int, t_in: int) -> None:
        if self._align:
            buf = self._partial + data
            end = buf.find(b"\x00")
            if end < 0:
                self._partial = buf if len(buf) <= MAX_PARTIAL else b""
                return
            self._align = False
            self._partial = b""
            # the piece before the first delimiter: a whole frame if we were
            # listening from its start, else the tail of one (dropped)
            if end and isinstance(decode_frame(buf[: end + 1]), DecodeError):
                self.partial_dropped += end
                data = buf[end + 1 :]
            else:
                data = buf
        buf = self._partial + data if self._partial else data
        cut = buf.rfind(b"\x00") + 1
        if cut == 0:
            self._partial = buf
            if len(buf) > MAX_PARTIAL:
                self.partial_dropped += len(buf)
                self._partial = b""
            return
        self._partial = buf[cut:]
        out = buf[:cut]
        self.frames += out.count(b"\x00")
        if self._limited:
            self._send_limited(out)
        elif len(out) <= MAX_DATAGRAM:
            for d in self.destinations:
                d.send(out)
        else:
            for part in _split_frames(out):
                for d in self.destinations:
                    d.send(part)
        if self.latency_ns is not None:
            done = time.time_ns()
            self.latency_ns.append(done - t_host_ns)
            self.busy_ns += done - t_in

    def _send_limited(self, out: bytes) -> None:
        now = time.monotonic_ns()
        frames = [f + b"\x00" for f in out.split(b"\x00")[:-1] if f]
        names = []
        for f in frames:
            spec = MESSAGES_BY_ID.get(frame_id(f))
            names.append(spec.name if spec is not None else "")
        for d in self.destinations:
            keep = [f for f, n in zip(frames, names, strict=True) if d.allow(n, now)]
            if keep:
                for part in _split_frames(b"".join(keep)):
                    d.send(part)

    def _on_batch_mavlink(self, batch: Any) -> None:
        """One read of the link, decoded once by the Board (rotorlink.rx.RxBatch)."""
        c0 = time.thread_time_ns() if self.latency_ns is not None else 0
        t_in = time.time_ns() if self.latency_ns is not None else 0
        if batch.errors and self._synced:
            self.decode_errors += len(batch.errors)
        if batch.messages:
            self._synced = True
            self._forward_samples(batch.samples(), batch.t_host_ns, t_in)
        if self.latency_ns is not None:
            self.cpu_ns += time.thread_time_ns() - c0

    def _forward_samples(self, samples: Sequence[Sample], t_host_ns: int, t_in: int) -> None:
        """Translate a read's samples into packed messages and send them: the
        per-message work is the translation alone. The IMU's messages leave
        first: a read that holds IMU samples and others too (a 10-50 Hz
        stream's turn) is sent in two steps, its IMU samples translated and
        sent before the rest is translated (module docstring, "IMU first")."""
        tr = self.translator
        assert tr is not None
        now = time.monotonic_ns()
        self._now_ns = now
        want = self._want if self._limited else _want_all
        first: Sequence[Sample] = samples
        rest: Sequence[Sample] = ()
        if len(samples) > 1:
            imu = [s for s in samples if s.msg[1] in _IMU_ID_SET]
            if imu and len(imu) < len(samples):
                first = imu
                rest = [s for s in samples if s.msg[1] not in _IMU_ID_SET]
        with self._tx:
            tr.begin()
            self._translate_send(first, want, now)
            if rest:
                self._translate_send(rest, want, now)
            self.frames += len(samples)
        if self.latency_ns is not None:
            done = time.time_ns()
            self.latency_ns.append(done - t_host_ns)
            self.busy_ns += done - t_in

    def _translate_send(self, samples: Sequence[Sample], want: Callable[[str], bool],
                        now: int) -> None:
        """Samples translated into one list of packed messages, then sent (_tx held)."""
        tr = self.translator
        assert tr is not None
        out: Packed = []
        for sample in samples:
            try:
                tr.translate_into(sample, want, now, out)
            except Exception as exc:  # a bad value must not stop the board's reader
                self.translate_errors += 1
                if self.translate_errors == 1:
                    self.on_event(f"cannot translate {sample.msg.name} to MAVLink: {exc!r}")
        if out:
            self.messages += len(out)
            self._send_packed(out, now)

    def _want(self, name: str) -> bool:
        """Does any destination take `name` now (asked before a message is built)?"""
        now = self._now_ns
        for d in self.destinations:
            lim = d.limits.get(name)
            if lim is None or lim.ready(now):
                return True
        return False

    def _send_packed(self, out: Packed, now: int) -> None:
        """One batch of packed MAVLink messages to every destination (called with _tx held)."""
        if not self._limited:
            parts = _pack_datagrams([m for _, m in out])
            for d in self.destinations:
                for part in parts:
                    d.send(part)
            return
        for d in self.destinations:
            keep = [m for name, m in out if d.allow(name, now)]
            if keep:
                for part in _pack_datagrams(keep):
                    d.send(part)

    def _heartbeat_due(self) -> float:
        """Send the HEARTBEAT if its time has come; seconds until the next one
        (a steady 1 Hz on the monotonic clock: no drift, no burst after a stall)."""
        due = self._next_heartbeat_ns
        tr = self.translator
        if due is None or tr is None:
            return 0.2
        now = time.monotonic_ns()
        if now < due:
            return (due - now) / 1e9
        with self._tx:
            if self._next_heartbeat_ns is None:  # detached meanwhile
                return 0.2
            self._send_packed([("HEARTBEAT", tr.heartbeat())], now)
            self.heartbeats += 1
            self.messages += 1
            nxt = due + HEARTBEAT_PERIOD_NS
            self._next_heartbeat_ns = nxt if nxt > now else now + HEARTBEAT_PERIOD_NS
            return (self._next_heartbeat_ns - now) / 1e9

    def _on_hello(self, sample: Sample) -> None:
        # a HELLO with the session closed, after ours was open, is the one a
        # board sends at boot; the reply to our HELLO_REQ has session_open = 1
        if self._board is None or _known(self._board, "info") is None \
                or sample.msg.field("session_open"):
            return
        self.board_resets += 1
        if self.translator is not None:
            self.translator.reset()
        if self.format == "raw" and not self._board.transport.aligned:
            # the Board flushes its input when it re-opens the session: the
            # next read may start inside a frame. Held bytes that the next read
            # completes into a valid frame are kept, others dropped (counted)
            self._align = True
        cause = sample.msg.field("reset_cause")
        self.on_event(f"board reset (reset cause {enum_name('reset_cause', cause)})")
        self.reset_seen.set()

    # ---------------------------------------------------------- inbound

    def _inbound_loop(self) -> None:
        sel = self._selector
        while not self._stop.is_set():
            wait = min(0.2, self._heartbeat_due())
            try:
                events = sel.select(timeout=wait)
            except (OSError, ValueError):
                return
            for key, _ in events:
                dest: Destination = key.data
                while True:
                    try:
                        data = dest.sock.recv(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    except ConnectionRefusedError:
                        dest.counters.unreachable += 1
                        continue
                    except OSError:
                        break
                    self.handle_datagram(data, dest)

    def handle_datagram(self, data: bytes, dest: Destination | None = None) -> None:
        """One datagram from the network (public for tests and other listeners)."""
        inb = self.inbound
        inb.datagrams += 1
        if not self.allow_commands:
            inb.ignored += 1
            return
        if self.format == "raw":
            self._raw_command(data)
        else:
            self._mavlink_command(data, dest)

    def _raw_command(self, data: bytes) -> None:
        assert self.raw_verifier is not None
        frames = self.raw_verifier.verify(data)
        if frames is None:
            return
        inb = self.inbound
        events = StreamDecoder().feed(frames)
        if not events or not frames.endswith(b"\x00"):
            inb.malformed += 1
        for ev in events:
            if isinstance(ev, DecodeError):
                if ev.kind == "UNKNOWN_ID":
                    inb.unknown_messages += 1
                else:
                    inb.malformed += 1
                continue
            self._command(ev.name, ev.to_dict())

    def _command(self, name: str, fields: dict[str, Any]) -> bool:
        inb = self.inbound
        allowed = name in COMMANDS or (name == "ARM" and self.allow_arm)
        board = self._board
        if not allowed or board is None:
            inb.refused += 1
            return False
        try:
            board.send(name, **fields)
        except Exception:
            inb.refused += 1
            return False
        inb.forwarded += 1
        inb.by_name[name] = inb.by_name.get(name, 0) + 1
        return True

    def _mavlink_command(self, data: bytes, dest: Destination | None) -> None:
        assert self.mav_verifier is not None
        inb = self.inbound
        parser = mavlink.MAVLink(None)  # a datagram is parsed on its own: no carried state
        parser.robust_parsing = True
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:
            inb.malformed += 1
            return
        if parser.buf_len() or not msgs:
            inb.malformed += 1  # junk, or a message cut short at the end
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA":
                inb.malformed += 1
                continue
            if kind.startswith("UNKNOWN_"):  # an id the common dialect does not define
                inb.unknown_messages += 1
                continue
            if not self.mav_verifier.verify(bytes(m.get_msgbuf())):
                continue
            self._mavlink_message(m, dest)

    def _mavlink_message(self, m: Any, dest: Destination | None) -> None:
        inb = self.inbound
        kind = m.get_type()
        if kind == "HEARTBEAT":
            return
        if kind != "COMMAND_LONG" or m.target_system not in (0, self.system_id):
            inb.unknown_messages += 1
            return
        ok = False
        if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 == 1.0:
                ok = self._command("ARM", {"magic": _ARM_MAGIC})
            elif m.param1 == 0.0:
                ok = self._command("DISARM", {})
            else:
                inb.refused += 1
        elif m.command == mavlink.MAV_CMD_DO_SET_SERVO:
            servo = int(m.param1)
            if 1 <= servo <= 8 and 0.0 <= m.param2 <= 0xFFFF:
                pulses = [0] * 8
                pulses[servo - 1] = int(m.param2)
                ok = self._command("SET_OUTPUTS", {"mask": 1 << (servo - 1), "pulse_us": pulses})
            else:
                inb.refused += 1
        else:
            inb.unknown_messages += 1
            return
        result = mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED
        tr = self.translator
        assert tr is not None
        with self._tx:  # the telemetry's own sequence, and in order with it
            ack = tr.command_ack(m.command, result, m.get_srcSystem(), m.get_srcComponent())
            self.messages += 1
            for d in self.destinations:
                d.send(ack)

    # ---------------------------------------------------------- counters

    def stats(self) -> ForwarderStats:
        auth: dict[str, int] = {}
        for v in (self.raw_verifier, self.mav_verifier):
            if v is not None:
                for k, n in asdict(v.counters).items():
                    auth[k] = auth.get(k, 0) + n
        return ForwarderStats(
            format=self.format,
            frames=self.frames,
            messages=self.messages,
            board_resets=self.board_resets,
            partial_dropped=self.partial_dropped,
            translate_errors=self.translate_errors,
            decode_errors=self.decode_errors,
            destinations={str(d.spec): asdict(d.counters) for d in self.destinations},
            inbound=asdict(self.inbound),
            auth=auth,
            heartbeats=self.heartbeats,
            attached_s=self._attached_s + (time.monotonic() - self._attached_at
                                           if self._attached_at is not None else 0.0),
        )


def _known(board: Board, attr: str) -> Any:
    """board.info / board.clock, or None before the handshake (a Board may
    raise NotConnected for them then instead of returning None)."""
    try:
        return getattr(board, attr)
    except RotorlinkError:
        return None


def _want_all(name: str) -> bool:
    return True


def _pack_datagrams(msgs: list[bytes]) -> list[bytes]:
    """Whole MAVLink messages packed into datagrams of at most MAX_DATAGRAM bytes."""
    if len(msgs) == 1:
        return msgs
    parts: list[bytes] = []
    cur: list[bytes] = []
    size = 0
    for m in msgs:
        if size + len(m) > MAX_DATAGRAM and cur:
            parts.append(b"".join(cur))
            cur, size = [], 0
        cur.append(m)
        size += len(m)
    if cur:
        parts.append(b"".join(cur))
    return parts


def _split_frames(out: bytes) -> list[bytes]:
    """Whole frames packed into datagrams of at most MAX_DATAGRAM bytes."""
    if len(out) <= MAX_DATAGRAM:
        return [out]
    parts: list[bytes] = []
    start = 0
    n = len(out)
    while start < n:
        end = min(start + MAX_DATAGRAM, n)
        if end < n:
            cut = out.rfind(b"\x00", start, end) + 1
            end = cut if cut > start else out.find(b"\x00", end) + 1 or n
        parts.append(out[start:end])
        start = end
    return parts



def attach(board: Board, destinations: Sequence[DestinationSpec | str] | str,
           fmt: str = "raw", **options: Any) -> Forwarder:
    """Forward `board`'s telemetry to `destinations` ("HOST:PORT" or a list of
    them); `options` as for Forwarder. Close the returned Forwarder when done
    (it is a context manager)."""
    dests = [destinations] if isinstance(destinations, str) else list(destinations)
    fwd = Forwarder(dests, fmt, **options)
    try:
        return fwd.attach(board)
    except BaseException:
        fwd.close()
        raise
