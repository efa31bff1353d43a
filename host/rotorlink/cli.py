"""The `rotorlink` command: one argparse parser, one subcommand per job.

Each subcommand lives in a module with `register(subparsers)` that adds its
parser and sets `func(args) -> int`. The host's own (`ports`, `info`,
`monitor`, `log`, `decode`, `outputs`) are always there; the feature
packages (`bench`, `forward`/`view`, `flash`, `fly`, `sim`) are registered
when they import, and a missing or broken one is reported when asked for,
never crashing the others. Expected failures (`RotorlinkError`) print as one
line `rotorlink: error: ...` and exit 1; `--debug` shows the traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
import traceback
from collections.abc import Sequence

from rotorlink import __version__
from rotorlink.errors import RotorlinkError

HOST_COMMANDS = (
    "rotorlink.ports",
    "rotorlink.info",
    "rotorlink.monitor",
    "rotorlink.log",
    "rotorlink.decode",
    "rotorlink.outputs",
)
FEATURE_COMMANDS: dict[str, tuple[str, ...]] = {
    "rotorlink.bench.cli": ("bench",),
    "rotorlink.forward.cli": ("forward", "view"),
    "rotorlink.flash.cli": ("flash",),
    "rotorlink.fly.cli": ("fly",),
    "rotorlink.simcli": ("sim",),
}


class FeatureUnavailable(RotorlinkError):
    """A subcommand whose package failed to import."""


def _unavailable(module: str, reason: str) -> int:
    raise FeatureUnavailable(
        f"this subcommand is unavailable: {module} failed to import ({reason})"
    )


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, str]]:
    """The full parser, and the feature modules that failed, with why."""
    parser = argparse.ArgumentParser(
        prog="rotorlink",
        description="Host tools for the rotorlink interface board (and its emulator).",
    )
    parser.add_argument("--version", action="version", version=f"rotorlink {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logs")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in HOST_COMMANDS:
        importlib.import_module(name).register(sub)
    failed: dict[str, str] = {}
    for module, commands in FEATURE_COMMANDS.items():
        try:
            mod = importlib.import_module(module)
            mod.register(sub)
        except Exception as exc:  # a feature that is missing or broken
            reason = f"{type(exc).__name__}: {exc}"
            failed[module] = reason
            for command in commands:
                if command in sub.choices:
                    continue
                p = sub.add_parser(command, help=f"(unavailable: {module} did not import)")
                p.set_defaults(
                    func=lambda _args, m=module, r=reason: _unavailable(m, r), unavailable=True
                )
    return parser, failed


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `rotorlink` console script."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args_list
    logging.basicConfig(
        level=logging.DEBUG if debug else logging.WARNING,
        format="%(name)s: %(levelname)s: %(message)s",
    )
    parser, failed = build_parser()
    for module, reason in failed.items():
        logging.getLogger("rotorlink.cli").debug("%s not registered: %s", module, reason)
    args, unknown = parser.parse_known_args(args_list)
    if unknown and not getattr(args, "unavailable", False):
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("rotorlink: interrupted", file=sys.stderr)
        return 130
    except RotorlinkError as exc:
        if args.debug:
            traceback.print_exc()
        print(f"rotorlink: error: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        return 1


if __name__ == "__main__":
    sys.exit(main())
