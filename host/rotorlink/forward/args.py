"""`--forward HOST:PORT` for the other long-running commands (monitor, log,
bench, fly): they own the serial port, so they forward their own link."""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator

from rotorlink.board import Board
from rotorlink.forward.core import FORMATS, Forwarder, attach


def add_forward_args(parser: argparse.ArgumentParser) -> None:
    """Add `--forward HOST:PORT[,STREAM=HZ...]` (repeatable) and `--forward-format`."""
    parser.add_argument(
        "--forward", action="append", default=[], metavar="HOST:PORT",
        help="also send the telemetry to this UDP destination (repeatable; "
        "HOST:PORT,STREAM=HZ,... limits streams); one-way, never commands",
    )
    parser.add_argument(
        "--forward-format", choices=FORMATS, default="raw",
        help="raw (our frames, for `rotorlink view`) or mavlink (ground stations)",
    )


@contextlib.contextmanager
def forward_from_args(board: Board, args: argparse.Namespace) -> Iterator[Forwarder | None]:
    """Forward `board` as `--forward` asks while the block runs (None without it)."""
    dests = list(getattr(args, "forward", None) or [])
    if not dests:
        yield None
        return
    fwd = attach(board, dests, getattr(args, "forward_format", "raw"))
    try:
        yield fwd
    finally:
        fwd.close()
