"""`rotorlink monitor URL`: a live terminal dashboard of every stream.

One row per message type seen: rate, count, age and the last values in SI
units (enums by name); then sensor health and the link counters, host side
and board side (STATUS). `--duration S` stops after S seconds, `--once`
collects for a second and prints one snapshot (for scripts and tests).

A board that resets while monitored (watchdog, brown-out) is an alert at
the top of the dashboard, with the reset cause and when; the monitor opens
a new session and goes on showing what the board sends."""

from __future__ import annotations

import argparse
import contextlib
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table

from rotorlink.board import Board, Sample, enum_name
from rotorlink.cliutil import add_connection_args, open_session
from rotorlink.errors import BoardReset
from rotorlink.protocol.catalogue import ENUMS
from rotorlink.protocol.message import Message

REFRESH_HZ = 4.0
ONCE_SECONDS = 1.0
STALE_PERIODS = 5
"""A stream whose last sample is older than this many of its periods ..."""
STALE_MIN_MS = 500.0
"""... and than this is shown as stale."""


def format_value(msg: Message, name: str) -> str:
    """One field of `msg` in engineering units: enums by name, tails as text."""
    f = msg.spec.by_name[name]
    if f.is_tail:
        raw = msg.field(name)
        return repr(raw.decode("utf-8", "replace"))
    if f.enum:
        return enum_name(f.enum, msg.field(name))
    value = msg.scaled(name) if (f.scale != 1.0 or f.offset != 0.0) else msg.field(name)
    if isinstance(value, tuple):
        text = "(" + ", ".join(_num(v) for v in value) + ")"
    else:
        text = _num(value)
    return f"{text} {f.unit}" if f.unit else text


def _num(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def format_message(msg: Message) -> str:
    """Every field but the board timestamp, `name=value unit`."""
    return "  ".join(
        f"{f.name}={format_value(msg, f.name)}"
        for f in msg.spec.fields
        if f.name not in ("t_us", "t0_us")
    )


@dataclass
class StreamState:
    count: int = 0
    last: Sample | None = None
    rate_hz: float = 0.0
    first_ns: int = 0
    """Host receive time of the first sample."""
    _mark_count: int = 0
    _mark_time: float = field(default_factory=time.monotonic)


class StreamStats:
    """Per-message counts, rates and last samples, fed from a subscription
    callback (thread-safe)."""

    def __init__(self) -> None:
        self.streams: dict[str, StreamState] = {}
        self.alerts: list[Alert] = []
        """Board resets seen while monitoring (filled when monitor() returns)."""
        self._lock = threading.Lock()

    def feed(self, sample: Sample) -> None:
        with self._lock:
            st = self.streams.get(sample.name)
            if st is None:
                st = self.streams[sample.name] = StreamState(first_ns=sample.t_host_ns)
            st.count += 1
            st.last = sample

    def update_rates(self, min_window: float = 0.5) -> None:
        now = time.monotonic()
        with self._lock:
            for st in self.streams.values():
                dt = now - st._mark_time
                if dt >= min_window:
                    st.rate_hz = (st.count - st._mark_count) / dt
                    st._mark_count, st._mark_time = st.count, now

    def average_rates(self) -> None:
        """Rates over everything seen: (count - 1) / (last - first receive time)."""
        with self._lock:
            for st in self.streams.values():
                span = (st.last.t_host_ns - st.first_ns) / 1e9 if st.last else 0.0
                st.rate_hz = (st.count - 1) / span if span > 0 else 0.0

    def snapshot(self) -> dict[str, StreamState]:
        with self._lock:
            return {
                k: StreamState(v.count, v.last, v.rate_hz, v.first_ns)
                for k, v in sorted(self.streams.items())
            }


@dataclass(frozen=True)
class Alert:
    t_host_ns: int
    text: str


def render(board: Board, stats: StreamStats, alerts: list[Alert] | None = None) -> Group:
    """The dashboard as a rich renderable."""
    now_ns = time.time_ns()
    parts: list[Any] = []
    for a in alerts or ():
        when = time.strftime("%H:%M:%S", time.localtime(a.t_host_ns / 1e9))
        parts.append(f"[bold white on red] ALERT {when} [/] [red]{a.text}[/]")
    streams = Table(title=f"rotorlink monitor: {board.transport.url}", expand=True)
    streams.add_column("stream")
    streams.add_column("rate Hz", justify="right")
    streams.add_column("count", justify="right")
    streams.add_column("age ms", justify="right")
    streams.add_column("last values (SI)", overflow="fold")
    for name, st in stats.snapshot().items():
        assert st.last is not None
        age = (now_ns - st.last.t_host_ns) / 1e6
        stale = st.rate_hz > 0 and age > max(STALE_MIN_MS, STALE_PERIODS * 1000 / st.rate_hz)
        streams.add_row(
            name,
            f"{st.rate_hz:.1f}",
            str(st.count),
            f"[red]{age:.0f} stale[/]" if stale else f"{age:.0f}",
            format_message(st.last.msg),
        )
    health = Table(title="board", expand=True, show_header=False)
    health.add_column("what")
    health.add_column("value", overflow="fold")
    if board.connected:
        info = board.info
        health.add_row(
            "identity",
            f"0x{info.board_id:04x} #{info.board_serial} {info.platform} firmware "
            f"{info.firmware} build {info.build_id:08x} image {info.image_state}",
        )
    status = board.status
    if status is not None:
        d = status.to_dict()
        sensors = []
        for n, bit in sorted(ENUMS["sensor_bit"].items(), key=lambda kv: kv[1]):
            if d["sensors_present"] >> bit & 1:
                ok = d["sensors_healthy"] >> bit & 1
                sensors.append(f"[{'green' if ok else 'red'}]{n} {'ok' if ok else 'BAD'}[/]")
        health.add_row("sensors", "  ".join(sensors) or "none present")
        health.add_row(
            "state",
            f"{enum_name('arm_state', d['arm_state'])}, failsafe "
            f"{enum_name('failsafe_state', d['failsafe'])}, outputs from "
            f"{enum_name('output_source', d['output_source'])}, up {d['uptime_ms'] / 1000:.1f} s, "
            f"load {d['load_permille'] / 10:.1f} %, loop max {d['loop_max_us']} us",
        )
        health.add_row(
            "board link",
            f"frames_ok {d['frames_ok']} crc_errors {d['crc_errors']} seq_gaps {d['seq_gaps']} "
            f"decode_errors {d['decode_errors']} rx_overruns {d['rx_overruns']} "
            f"tx_dropped {d['tx_dropped']}",
        )
    c = board.counters
    errs = " ".join(f"{k} {v}" for k, v in sorted(c.decode_errors.items())) or "no decode errors"
    health.add_row(
        "host link",
        f"frames_ok {c.frames_ok} seq_gaps {c.seq_gaps} {errs} queue_drops {c.queue_drops} "
        f"in {c.bytes_in} B out {c.bytes_out} B",
    )
    if board.connected:
        health.add_row("clock", f"aligned +-{board.clock.uncertainty_ns / 1000:.0f} us")
    return Group(*parts, streams, health)


def monitor(
    board: Board,
    duration: float | None = None,
    console: Console | None = None,
    live: bool = True,
) -> StreamStats:
    """Show the dashboard until `duration` seconds pass (None: until Ctrl-C).
    Without `live` (or on a non-terminal) it prints one final snapshot."""
    console = console or Console()
    stats = StreamStats()
    alerts: list[Alert] = []
    board.reopen_on_reset = True  # a reset is an alert, then a new session

    def check() -> None:
        try:
            board.check()
        except BoardReset as exc:
            alerts.append(Alert(time.time_ns(), str(exc)))
            if not exc.reopened:
                raise

    sub = board.subscribe("*", callback=stats.feed)
    deadline = None if duration is None else time.monotonic() + duration
    try:
        if live and console.is_terminal:
            with Live(render(board, stats), console=console, refresh_per_second=REFRESH_HZ) as lv:
                while deadline is None or time.monotonic() < deadline:
                    time.sleep(1 / REFRESH_HZ)
                    check()
                    stats.update_rates()
                    lv.update(render(board, stats, alerts))
        else:
            try:
                while deadline is None or time.monotonic() < deadline:
                    time.sleep(0.05)
                    check()
            finally:
                stats.average_rates()
                console.print(render(board, stats, alerts))
    finally:
        sub.close()
    stats.alerts = alerts
    return stats


def _json_value(msg: Message, name: str) -> Any:
    """One field as JSON: SI units, enums by name, a bytes tail as text."""
    f = msg.spec.by_name[name]
    if f.is_tail:
        return msg.field(name).decode("utf-8", "replace")
    if f.enum:
        return enum_name(f.enum, msg.field(name))
    value = msg.scaled(name) if (f.scale != 1.0 or f.offset != 0.0) else msg.field(name)
    return list(value) if isinstance(value, tuple) else value


def snapshot(board: Board, stats: StreamStats) -> dict[str, Any]:
    """What the dashboard shows, as a dict for `--json`: the board (as `rotorlink
    info --json` reports it), and per stream its rate, count, age and last
    values in SI units (`units` names each field's unit)."""
    from rotorlink.info import board_report

    now_ns = time.time_ns()
    streams: dict[str, Any] = {}
    for name, st in stats.snapshot().items():
        assert st.last is not None
        msg = st.last.msg
        streams[name] = {
            "rate_hz": st.rate_hz,
            "count": st.count,
            "age_ms": (now_ns - st.last.t_host_ns) / 1e6,
            "last": {f.name: _json_value(msg, f.name) for f in msg.spec.fields},
            "units": {f.name: f.unit for f in msg.spec.fields if f.unit},
        }
    return {"board": board_report(board, wait_status=0.0), "streams": streams,
            "alerts": [{"t_host_ns": a.t_host_ns, "text": a.text} for a in stats.alerts]}


def run(args: argparse.Namespace) -> int:
    duration = ONCE_SECONDS if args.once else args.duration
    if args.json:
        return _run_json(args, duration)
    console = Console(width=args.width) if args.width else Console()
    # Ctrl-C is the normal way to leave a live dashboard (the board still
    # gets disarmed and the port closed: suppress sits inside the session)
    from rotorlink.forward import forward_from_args

    with (
        open_session(args) as board,
        forward_from_args(board, args),
        contextlib.suppress(KeyboardInterrupt),
    ):
        monitor(board, duration, console, live=not args.once)
    return 0


def _run_json(args: argparse.Namespace, duration: float | None) -> int:
    import io

    from rotorlink.errors import RotorlinkError
    from rotorlink.forward import forward_from_args
    from rotorlink.jsonutil import dumps

    if duration is None:
        raise RotorlinkError("--json prints one snapshot: give --once or --duration S")
    with open_session(args) as board, forward_from_args(board, args):
        stats = monitor(board, duration, Console(file=io.StringIO()), live=False)
        report = snapshot(board, stats)
    print(dumps(report, indent=2))
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("monitor", help="live dashboard of every stream")
    add_connection_args(p, url_required=False)
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--once", action="store_true", help="collect 1 s, print one snapshot, exit")
    p.add_argument("--width", type=int, help="terminal width for the table")
    p.add_argument("--json", action="store_true",
                   help="with --once or --duration: print the snapshot as JSON (strict: null "
                        "for no value) instead of the table")
    from rotorlink.forward import add_forward_args

    add_forward_args(p)
    p.set_defaults(func=run)
