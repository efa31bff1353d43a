"""`python -m rotorlink.demo` (what `make demo` runs): start the emulator's
thrust-stand rig, show what the board reports, then a few seconds of the
live streams. Everything goes through the public API: `sim.launch`,
`rotorlink.connect`, `rotorlink.info.board_report`, `rotorlink.monitor`."""

from __future__ import annotations

import argparse
import sys

from rich.console import Console

from rotorlink.board import connect
from rotorlink.errors import RotorlinkError
from rotorlink.info import board_report, format_report
from rotorlink.monitor import monitor


def run_demo(rig: str = "stand", seconds: float = 3.0, console: Console | None = None) -> int:
    import sim

    console = console or Console()
    with sim.launch(rig=rig, seed=1, speed="real") as emu:
        console.print(f"emulator ({rig} rig) on {emu.url} and {emu.pty}")
        with connect(emu.url) as board:
            console.print(format_report(board_report(board)))
            monitor(board, seconds, console, live=console.is_terminal)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rotorlink.demo", description=__doc__)
    p.add_argument("--rig", default="stand", choices=("still", "stand", "coaxial"))
    p.add_argument("--seconds", type=float, default=3.0)
    args = p.parse_args(argv)
    try:
        return run_demo(args.rig, args.seconds)
    except RotorlinkError as exc:
        print(f"rotorlink demo: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
