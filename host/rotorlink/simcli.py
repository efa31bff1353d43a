"""``rotorlink sim``: the board emulator (sim/README.md)."""

from __future__ import annotations

import argparse


def _handler(args: argparse.Namespace) -> int:
    from rotorlink.sim.cli import run

    return run(args)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Adds the `sim` subcommand."""
    from rotorlink.sim.cli import add_arguments

    p = subparsers.add_parser("sim", help="run the board emulator (pty + TCP link)",
                              description="Run the rotorlink board emulator: the firmware on the "
                                          "host against device models and a physics rig.")
    add_arguments(p)
    p.set_defaults(func=_handler)
