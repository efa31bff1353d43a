"""`rotorlink log URL -o FILE`: record the received byte stream, with host
receive times, into a rotorlink log (`rotorlink.protocol.log.LogWriter`).

Received bytes are recorded as each frame completes (one record per read
that ends frames, stamped with that read's receive time, through the
Board's batch tap), from the handshake on (it discards what the line held
before), so the log decodes from its first byte. A board reset while
recording is reported as an event, and recording goes on. The writer gathers
records into blocks written and flushed at least every 50 ms (so small CAN
reads still decode at numpy speed); Ctrl-C and every normal stop flush what
is pending, so only a killed process can lose its last 50 ms. On Ctrl-C or a
failed write (a full disk) recording stops, the message says why, and the
file is valid up to its last whole record."""

from __future__ import annotations

import argparse
import contextlib
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from rotorlink.board import Board
from rotorlink.cliutil import add_connection_args
from rotorlink.errors import BoardReset, RotorlinkError
from rotorlink.protocol.errors import LogWriteError
from rotorlink.protocol.log import LogWriter
from rotorlink.rx import RxBatch
from rotorlink.transport import open_transport


@dataclass(frozen=True)
class LogSummary:
    path: Path
    records: int
    bytes_logged: int
    seconds: float
    frames_ok: int
    decode_errors: int
    stopped_by: str
    """"duration", "interrupt" or "error"."""
    events: tuple[LogEvent, ...] = ()
    """Board resets seen while recording, in order."""


class _Recorder:
    """The batch tap, in the reader thread: each read's bytes up to and
    including its last 0x00 (`RxBatch.data`: the Board holds an unfinished
    frame back until its delimiter arrives) become one record, stamped with
    that read's receive time. So every frame keeps the exact time its last
    byte arrived (what decode_log reports), while a link that trickles a
    frame in many small reads (a paced UART) costs one record per burst of
    frames, not one per read. A frame still incomplete when recording stops
    was never received whole, and is the only thing not written."""

    def __init__(self, writer: LogWriter) -> None:
        self.writer = writer
        self.lock = threading.Lock()

    def __call__(self, batch: RxBatch) -> None:
        if batch.data:
            with self.lock:
                self.writer.write(batch.data, batch.t_host_ns)


@dataclass(frozen=True)
class LogEvent:
    """Something that happened to the session while recording."""

    t_host_ns: int
    kind: str
    """"board_reset"."""
    text: str


def record(
    board: Board,
    writer: LogWriter,
    duration: float | None = None,
    progress: float | None = None,
    on_ready: Callable[[], None] | None = None,
) -> LogSummary:
    """Record until `duration` seconds pass (None: until Ctrl-C). Errors of
    the writer (LogWriteError) and of the link (BoardLost) propagate after
    the writer is closed; Ctrl-C ends the recording normally. A board that
    resets mid-recording is an event (LogSummary.events, one line on
    stderr), not an end: the board's boot HELLO is in the log, and the
    recording goes on (a Board made with `reopen_on_reset=True` also opens a
    new session). `on_ready` runs once the session is open."""
    rec = _Recorder(writer)
    resets_before = board.counters.board_resets
    remove = board.add_batch_tap(rec)
    if not board.connected:
        board.handshake()
    if on_ready is not None:
        on_ready()
    start = time.monotonic()
    next_report = start + progress if progress else None
    stopped_by = "duration"
    events: list[LogEvent] = []
    try:
        while duration is None or time.monotonic() - start < duration:
            time.sleep(0.05)
            try:
                board.check()
            except BoardReset as exc:
                # a Board without reopen_on_reset raises the same reset again
                # on every check: one event, and the recording goes on
                if not events or events[-1].text != str(exc) or exc.reopened:
                    events.append(LogEvent(time.time_ns(), "board_reset", str(exc)))
                    print(f"event: {exc}", file=sys.stderr)
            if next_report is not None and time.monotonic() >= next_report:
                print(f"{writer.records} records, {writer.bytes_logged} bytes", file=sys.stderr)
                next_report += progress or 1.0
    except KeyboardInterrupt:
        stopped_by = "interrupt"
    except BaseException:
        remove()
        with rec.lock, contextlib.suppress(LogWriteError):
            writer.close()  # the error in flight says what failed first
        raise
    remove()
    with rec.lock:
        writer.close()
    c = board.counters
    # a reset the reader judged but no check() reported: the duration ended
    # first, or Ctrl-C came while check() was opening the new session
    for _ in range(c.board_resets - resets_before - len(events)):
        events.append(LogEvent(time.time_ns(), "board_reset",
                               "board reset seen by the reader as the recording ended "
                               "(not yet reported by the session)"))
    return LogSummary(
        writer.path,
        writer.records,
        writer.bytes_logged,
        time.monotonic() - start,
        c.frames_ok,
        c.errors,
        stopped_by,
        tuple(events),
    )


def open_writer(path: Path, fmt: str | None = None, append: bool = False) -> LogWriter:
    """The writer for `path`: a rotorlink log, or MCAP (`fmt` "mcap", or a .mcap name)
    through rotorlink.export (same loss guarantees, chunk by chunk; see its docs)."""
    fmt = fmt or ("mcap" if path.suffix.lower() == ".mcap" else "rlog")
    if fmt == "mcap":
        if append:
            raise RotorlinkError("--append works with rotorlink logs only: an MCAP file is "
                                 "complete once closed (record to a new file)")
        from rotorlink.export.mcapfile import McapRecorder

        return McapRecorder(path)  # type: ignore[return-value]  # LogWriter's interface
    return LogWriter(path, append=append)


def run(args: argparse.Namespace) -> int:
    path = Path(args.output)
    writer = open_writer(path, args.format, args.append)
    try:
        if args.sim:
            from rotorlink import sim

            with sim.launch(rig=args.sim, speed="real") as emu:
                summary = _record_url(emu.url, writer, args)
        else:
            summary = _record_url(args.url, writer, args)
    except BaseException:
        with contextlib.suppress(LogWriteError):
            writer.close()
        raise
    writer.close()
    how = {"duration": "done", "interrupt": "stopped by Ctrl-C"}[summary.stopped_by]
    resets = f", {len(summary.events)} board reset(s)" if summary.events else ""
    print(
        f"{how}: {summary.records} records, {summary.bytes_logged} bytes "
        f"({summary.frames_ok} frames, {summary.decode_errors} rejected{resets}) in "
        f"{summary.seconds:.1f} s written to {summary.path}; "
        "the file is complete up to its last record"
    )
    return 130 if summary.stopped_by == "interrupt" else 0


def _record_url(url: str, writer: LogWriter, args: argparse.Namespace) -> LogSummary:
    if not url or url == "-":
        raise RotorlinkError("give the board's URL (or --sim RIG to start the emulator)")
    transport = open_transport(url, baudrate=args.baud)
    try:
        board = Board(transport, timeout=args.timeout, handshake=False, reopen_on_reset=True)
    except BaseException:
        transport.close()
        raise
    from rotorlink.forward import forward_from_args

    with board, contextlib.ExitStack() as stack:
        def attach_forwarder() -> None:
            # once the session is open: the forwarder reads the board's clock
            stack.enter_context(forward_from_args(board, args))

        return record(board, writer, args.duration, args.progress, on_ready=attach_forwarder)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("log", help="record the raw frame stream with host receive times")
    add_connection_args(p, url_required=False)
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="log file to write")
    p.add_argument("--append", action="store_true", help="continue an existing log")
    p.add_argument("--format", choices=("rlog", "mcap"),
                   help="rlog (every byte, the default) or mcap (decoded messages for Foxglove "
                        "and PlotJuggler); default from FILE's suffix")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--progress", type=float, metavar="S", help="report every S seconds")
    from rotorlink.forward import add_forward_args

    add_forward_args(p)
    p.set_defaults(func=run)
