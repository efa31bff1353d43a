"""Shared pieces of the host subcommands: the connection arguments, and a
session that opens the board (or first starts the emulator with `--sim`)."""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator

from rotorlink.board import DEFAULT_TIMEOUT, Board, connect
from rotorlink.errors import RotorlinkError
from rotorlink.transport import DEFAULT_BAUD


def add_connection_args(parser: argparse.ArgumentParser, url_required: bool = True) -> None:
    """URL (or --sim RIG), --baud, --timeout."""
    parser.add_argument(
        "url",
        nargs=None if url_required else "?",
        metavar="URL",
        help="the board: /dev/ttyUSB0, COM3, socket://HOST:PORT, udp://HOST:PORT, "
        "can://INTERFACE/CHANNEL, a pty path; '-' with --sim",
    )
    parser.add_argument(
        "--sim",
        metavar="RIG",
        help="start the emulator with this rig (still, stand, coaxial) and use it; URL is '-'",
    )
    parser.add_argument("--baud", type=int, default=DEFAULT_BAUD, help="serial baud rate")
    parser.add_argument(
        "--timeout", type=float, default=DEFAULT_TIMEOUT, help="seconds to wait for replies"
    )


class SimUnavailable(RotorlinkError):
    """--sim was asked for but the emulator package cannot start."""


@contextlib.contextmanager
def open_session(args: argparse.Namespace) -> Iterator[Board]:
    """The Board the arguments name; the emulator too when --sim is given.
    Leaving the block disarms the board, closes the port, stops the emulator."""
    rig = getattr(args, "sim", None)
    if rig:
        try:
            from rotorlink import sim
        except ImportError as exc:
            raise SimUnavailable(f"--sim needs the emulator package: {exc}") from exc
        with sim.launch(rig=rig, speed="real") as emu, connect(
            emu.url, timeout=args.timeout
        ) as board:
            yield board
        return
    if not args.url or args.url == "-":
        raise RotorlinkError("give the board's URL (or --sim RIG to start the emulator)")
    with connect(args.url, timeout=args.timeout, baudrate=args.baud) as board:
        yield board
