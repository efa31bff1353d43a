"""`rotorlink forward` and `rotorlink view` (thin wrappers over
`rotorlink.forward.serve` and `rotorlink.view`)."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from dataclasses import asdict

from rotorlink.cliutil import SimUnavailable
from rotorlink.errors import RotorlinkError
from rotorlink.forward.auth import DEFAULT_WINDOW_S, load_key
from rotorlink.forward.core import FORMATS, FOXGLOVE_SCHEME, Forwarder, streams_of
from rotorlink.forward.dest import DestinationSpec, parse_destination, split_host_port
from rotorlink.forward.errors import BadDestination
from rotorlink.forward.mavlink import IMU_FORMATS
from rotorlink.forward.service import format_stats, serve
from rotorlink.transport import DEFAULT_BAUD


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "forward",
        help="send the board's telemetry to UDP destinations (raw or MAVLink)",
        description="Read the board and send its telemetry to each --to destination as UDP "
        "datagrams: raw (our frames, for `rotorlink view`) or MAVLink 2 (QGroundControl, "
        "Mission Planner, MAVProxy). One-way unless --allow-commands --key FILE.",
    )
    p.add_argument("url", metavar="URL", nargs="?",
                   help="the board: /dev/ttyUSB0, socket://HOST:PORT, ...; omit with --sim")
    p.add_argument("--sim", metavar="RIG", help="start the emulator with this rig and forward it")
    p.add_argument("--baud", type=int, default=DEFAULT_BAUD, help="serial baud rate")
    p.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for replies")
    p.add_argument("--to", action="append", required=True, metavar="HOST:PORT[,STREAM=HZ...]",
                   help="a UDP destination (repeatable), with optional per-stream rate limits; "
                   "or foxglove://ADDR:PORT: serve a live Foxglove WebSocket feed there "
                   "(127.0.0.1 unless ADDR is given; one-way)")
    p.add_argument("--format", choices=FORMATS, default="raw", dest="fmt")
    p.add_argument("--rate", action="append", default=[], metavar="STREAM=HZ",
                   help="rate limit for every destination (repeatable; 0 turns a stream off)")
    p.add_argument("--bind", metavar="ADDR:PORT",
                   help="send from (and take commands on) this local address")
    p.add_argument("--imu", choices=IMU_FORMATS, default="SCALED_IMU",
                   help="MAVLink IMU message")
    p.add_argument("--system-id", type=int, default=1, help="MAVLink system id (1-255)")
    p.add_argument("--allow-commands", action="store_true",
                   help="accept authenticated SET_OUTPUTS and DISARM from the network")
    p.add_argument("--key", metavar="FILE", help="shared key file (64 hex digits or a passphrase)")
    p.add_argument("--allow-arm", action="store_true",
                   help="with --allow-commands: accept ARM from the network too")
    p.add_argument("--window", type=float, default=DEFAULT_WINDOW_S,
                   help="raw commands: seconds a datagram's timestamp may differ from this "
                   "PC's clock (MAVLink follows the signing rules: a new link within a "
                   "minute, then strictly increasing timestamps)")
    p.add_argument("--duration", type=float, help="stop after S seconds")
    p.add_argument("--stats-interval", type=float, default=0.0,
                   help="print the counters every S seconds (stderr)")
    p.add_argument("--stats-json", metavar="FILE", help="write the final counters as JSON")
    p.set_defaults(func=run_forward)

    v = subparsers.add_parser(
        "view",
        help="live plots of forwarded telemetry (the second PC); never sends to the board",
        description="Listen for raw or MAVLink telemetry datagrams and plot attitude, rates, "
        "accelerations, altitude, track, outputs, bench values and the link's rate and loss.",
    )
    v.add_argument("--listen", required=True, metavar="[ADDR:]PORT",
                   help="UDP port to listen on (a bare PORT: every interface)")
    v.add_argument("--png", metavar="FILE",
                   help="render headless to this PNG after --duration seconds")
    v.add_argument("--duration", type=float, help="seconds to collect (with --png: required)")
    v.add_argument("--window", type=float, default=30.0, help="seconds shown on the time axes")
    v.set_defaults(func=run_view)


def build_forwarder(args: argparse.Namespace) -> Forwarder:
    """The Forwarder the arguments describe (every bad value is a clear error)."""
    names = streams_of(args.fmt)
    dests: list[DestinationSpec | str] = [
        t if t.startswith(FOXGLOVE_SCHEME) else parse_destination(t, names) for t in args.to]
    bind = split_host_port(args.bind, "--bind") if args.bind else None
    if not 1 <= args.system_id <= 255:
        raise BadDestination(f"--system-id must be 1..255, got {args.system_id}")
    if args.key and not args.allow_commands:
        raise BadDestination("--key is only used with --allow-commands")
    if args.allow_commands and not args.key:
        raise BadDestination("--allow-commands needs --key FILE")
    if args.window <= 0:
        raise BadDestination(f"--window must be > 0 s, got {args.window}")
    key = load_key(args.key) if args.key else None
    return Forwarder(
        dests, args.fmt, rates=args.rate, bind=bind, system_id=args.system_id, imu=args.imu,
        allow_commands=args.allow_commands, key=key, allow_arm=args.allow_arm,
        window_s=args.window,
        on_event=lambda text: print(f"rotorlink forward: {text}", file=sys.stderr, flush=True),
    )


def run_forward(args: argparse.Namespace) -> int:
    if args.duration is not None and args.duration <= 0:
        raise BadDestination(f"--duration must be > 0 s, got {args.duration}")
    if bool(args.url and args.url != "-") == bool(args.sim):
        raise RotorlinkError("give the board's URL, or --sim RIG (not both)")

    def say(text: str) -> None:
        print(f"rotorlink forward: {text}", file=sys.stderr, flush=True)

    with contextlib.ExitStack() as stack:
        fwd = stack.enter_context(build_forwarder(args))
        url = args.url
        if args.sim:
            try:
                from rotorlink import sim
            except ImportError as exc:
                raise SimUnavailable(f"--sim needs the emulator package: {exc}") from exc
            url = stack.enter_context(sim.launch(rig=args.sim, speed="real")).url
        try:
            stats = serve(url, fwd, duration=args.duration, timeout=args.timeout,
                          baudrate=args.baud, say=say, stats_interval=args.stats_interval)
        except KeyboardInterrupt:
            stats = fwd.stats()
        say(format_stats(stats))
        if args.stats_json:
            tmp = f"{args.stats_json}.tmp"
            with open(tmp, "w") as f:
                json.dump(asdict(stats), f, indent=1)
            os.replace(tmp, args.stats_json)
    return 0


def run_view(args: argparse.Namespace) -> int:
    from rotorlink.view import Listener, parse_listen, render_png, show

    if args.duration is not None and args.duration <= 0:
        raise BadDestination(f"--duration must be > 0 s, got {args.duration}")
    if args.png and args.duration is None:
        raise BadDestination("--png needs --duration S (how long to collect)")
    address = parse_listen(args.listen)
    with Listener(address) as lis:
        print(f"rotorlink view: listening on {lis.address[0]}:{lis.address[1]}",
              file=sys.stderr, flush=True)
        if args.png:
            with contextlib.suppress(KeyboardInterrupt):
                time.sleep(args.duration)
            out = render_png(lis.state, args.png, args.window)
            link = lis.state.link
            print(f"rotorlink view: {link.datagrams} datagrams, {link.messages} messages, "
                  f"{link.lost} lost, {link.errors} errors -> {out}", file=sys.stderr)
            return 0
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
                or sys.platform in ("win32", "darwin")):
            raise BadDestination("no display for a window: use --png FILE --duration S")
        with contextlib.suppress(KeyboardInterrupt):
            show(lis.state, args.window, args.duration)
    return 0
