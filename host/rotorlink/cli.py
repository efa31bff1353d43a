"""The `rotorlink` command (also `python -m rotorlink`): one subcommand per job.

Each subcommand lives in a module with `register(subparsers)` that adds its
parser and sets `func(args) -> int`. Only the module of the subcommand being
run is imported: `rotorlink --help` lists every subcommand from the table
below without importing any of them (so it needs nothing but argparse), and
`rotorlink info ...` never imports the bench, the plots or the emulator.

- Global options (`--debug`) are accepted anywhere on the line: before or
  after the subcommand, also after a nested one (`bench step ... --debug`).
- Expected failures (`RotorlinkError`) print as one line `rotorlink: error:
  ...` and exit 1; `--debug` shows the traceback. A missing optional
  dependency names the extra that installs it (rotorlink.extras).
- Ctrl-C at any moment (while importing, starting the emulator, running)
  ends with one line and exit 130. A second Ctrl-C while the first is still
  cleaning up (stopping motors, closing the emulator) exits at once.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
from collections.abc import Sequence
from types import FrameType
from typing import Any, NamedTuple, NoReturn

from rotorlink import FIRMWARE_VERSION, __version__
from rotorlink.errors import RotorlinkError

INTERRUPTED = 130  # 128 + SIGINT, what a shell reports for a Ctrl-C'd program
_INTERRUPT_LINE = b"rotorlink: interrupted\n"


class Subcommand(NamedTuple):
    name: str
    module: str  # has register(subparsers); may register several names
    help: str  # what `rotorlink --help` lists (tests check it against the module's own)


SUBCOMMANDS: tuple[Subcommand, ...] = (
    Subcommand("ports", "rotorlink.ports", "list serial ports and which answer HELLO"),
    Subcommand("info", "rotorlink.info", "board identity, firmware, sensors and counters"),
    Subcommand("monitor", "rotorlink.monitor", "live dashboard of every stream"),
    Subcommand("log", "rotorlink.log", "record the raw frame stream with host receive times"),
    Subcommand("decode", "rotorlink.decode",
               "a recorded log to CSV, .npz or Parquet per message type, or to one MCAP file "
               "or MAVLink tlog"),
    Subcommand("outputs", "rotorlink.outputs", "configure outputs; move one output (motor test)"),
    Subcommand("bench", "rotorlink.bench.cli", "thrust/torque stand tests, calibration, fits"),
    Subcommand("forward", "rotorlink.forward.cli",
               "send the board's telemetry to UDP destinations (raw or MAVLink)"),
    Subcommand("view", "rotorlink.forward.cli",
               "live plots of forwarded telemetry (the second PC); never sends to the board"),
    Subcommand("flash", "rotorlink.flash.cli",
               "flash a firmware image through the STM32 ROM bootloader"),
    Subcommand("fly", "rotorlink.fly.cli",
               "fly a QGC WPL 110 mission through the board (closed loop)"),
    Subcommand("sim", "rotorlink.simcli", "run the board emulator (pty + TCP link)"),
)


def _lookup(name: str | None) -> Subcommand | None:
    return next((c for c in SUBCOMMANDS if c.name == name), None)


class FeatureUnavailable(RotorlinkError):
    """A subcommand whose module failed to import."""


class _Interrupts:
    """SIGINT while rotorlink runs: the first raises KeyboardInterrupt (so
    every `finally` and context manager cleans up), a second one during that
    clean-up, or any after the message is printed, ends the process at once
    with the same one line (no traceback from a half-finished clean-up)."""

    def __init__(self) -> None:
        self.count = 0
        self.reported = False

    def install(self) -> None:
        self._previous: Any = None
        with contextlib.suppress(ValueError):  # not the main thread (main() from a thread)
            self._previous = signal.signal(signal.SIGINT, self._handler)

    def restore(self) -> None:
        """Puts back the handler there was (for main() called from Python)."""
        if self._previous is not None and not self.reported:
            with contextlib.suppress(ValueError):
                signal.signal(signal.SIGINT, self._previous)

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        self.count += 1
        if self.count > 1 or self.reported:
            self.exit_now()
        raise KeyboardInterrupt

    def exit_now(self) -> NoReturn:
        if not self.reported:
            os.write(2, _INTERRUPT_LINE)
        os._exit(INTERRUPTED)

    def report(self) -> int:
        """Prints the line once; from here on a SIGINT exits silently."""
        if not self.reported:
            self.reported = True
            with contextlib.suppress(Exception):  # a broken stderr must not hide the exit code
                sys.stderr.flush()
            os.write(2, _INTERRUPT_LINE)
        return INTERRUPTED


def _version_text() -> str:
    # the protocol package imports numpy: only when --version is asked for
    from rotorlink.protocol import CATALOGUE_HASH, PROTOCOL_VERSION

    return (f"rotorlink {__version__} (firmware {FIRMWARE_VERSION}, protocol "
            f"{PROTOCOL_VERSION}, catalogue 0x{CATALOGUE_HASH:08x})")


class _VersionAction(argparse.Action):
    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 default: str = argparse.SUPPRESS, help: str | None = None) -> None:
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0,
                         help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        print(_version_text())
        parser.exit()


def _add_global_options(parser: argparse.ArgumentParser, top: bool) -> None:
    # below the top level the default is SUPPRESS, so a subparser that did
    # not see --debug leaves the top level's value alone
    parser.add_argument("--debug", action="store_true",
                        default=False if top else argparse.SUPPRESS,
                        help="show tracebacks and debug logs (anywhere on the line)")


def _subparsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    out: list[argparse.ArgumentParser] = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):  # aliases map to one parser
                out += [sub, *_subparsers(sub)]
    return out


def _command_of(argv: Sequence[str]) -> str | None:
    """The subcommand named on the line: the first word that is not an
    option (the top level has no option that takes a value)."""
    for arg in argv:
        if arg == "--":
            return None
        if not arg.startswith("-"):
            return arg
    return None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser: every subcommand listed, only `command`'s module imported
    and registered in full (raises what that import raises)."""
    parser = argparse.ArgumentParser(
        prog="rotorlink",
        description="Host tools for the rotorlink interface board (and its emulator).",
        epilog="`rotorlink COMMAND --help` describes one command. Global options "
               "(--debug) may also follow the command.",
    )
    parser.add_argument("--version", action=_VersionAction,
                        help="print the package, firmware and protocol versions and exit")
    _add_global_options(parser, top=True)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    chosen = _lookup(command)
    for c in SUBCOMMANDS:
        if c.name in sub.choices:
            continue  # registered by its module together with another command
        if chosen is not None and c.module == chosen.module:
            # the import statement's machinery (not importlib.import_module), so
            # that `python -X importtime` reports the module itself too
            __import__(c.module, fromlist=["register"]).register(sub)
            if c.name in sub.choices:
                continue
        # listed only: this command is not the one being run
        sub.add_parser(c.name, help=c.help, add_help=False)
    for p in _subparsers(parser):
        if not any("--debug" in a.option_strings for a in p._actions):
            _add_global_options(p, top=False)
    return parser


def _error(message: str) -> int:
    print(f"rotorlink: error: {message}", file=sys.stderr)
    return 1


def _debug_requested(argv: Sequence[str]) -> bool:
    return "--debug" in argv[: argv.index("--")] if "--" in argv else "--debug" in argv


def _run(argv: list[str], interrupts: _Interrupts) -> int:
    from rotorlink.extras import missing_extra

    command = _command_of(argv)
    debug = _debug_requested(argv)  # before parsing: a failed import shows its traceback too
    try:
        parser = build_parser(command)
    except Exception as exc:  # the command's own module did not import
        if debug:
            import traceback

            traceback.print_exc()
        if interrupts.count:
            # a Ctrl-C inside an import can surface as another error (3.11 wraps
            # one raised in a class body's __set_name__ in a RuntimeError)
            return interrupts.report()
        extra = missing_extra(exc, command) if isinstance(exc, ModuleNotFoundError) else None
        if extra is not None:
            return _error(str(extra))
        chosen = _lookup(command)
        module = chosen.module if chosen else "its module"
        return _error(f"`rotorlink {command}` is unavailable: {module} failed to import "
                      f"({type(exc).__name__}: {exc})")
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    import logging

    logging.basicConfig(level=logging.DEBUG if args.debug else logging.WARNING,
                        format="%(name)s: %(levelname)s: %(message)s")
    try:
        rc = int(args.func(args) or 0)
    except RotorlinkError as exc:
        if args.debug:
            import traceback

            traceback.print_exc()
        if interrupts.count:
            return interrupts.report()  # what failed did so because of the Ctrl-C
        return _error(str(exc))
    except ModuleNotFoundError as exc:  # a subcommand's lazy import of an extra
        extra = missing_extra(exc, args.command)
        if extra is None:
            raise
        if args.debug:
            import traceback

            traceback.print_exc()
        return _error(str(extra))
    if interrupts.count and rc == 0:
        # the command took the Ctrl-C as its way to stop (monitor, log): still
        # the exit status of an interrupted program
        return interrupts.report()
    return rc


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `rotorlink` console script and `python -m rotorlink`
    (argv None: the program's own arguments). As the program it keeps its
    SIGINT handler to the end, so a Ctrl-C while the interpreter shuts down
    is quiet too; called with an explicit `argv` from Python, it puts the
    caller's handler back when it returns."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    interrupts = _Interrupts()
    interrupts.install()
    try:
        rc = _run(args_list, interrupts)
    except KeyboardInterrupt:
        rc = interrupts.report()
    except BrokenPipeError:
        # stdout closed by the reader (`rotorlink decode ... | head`): quietly
        # point stdout at /dev/null so the interpreter's final flush does not fail
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        rc = 1
    except Exception:
        if not interrupts.count:
            raise  # a bug: its traceback
        rc = interrupts.report()  # an error the Ctrl-C caused mid-way: still one line
    finally:
        if argv is not None:
            interrupts.restore()
    if argv is None and interrupts.count:
        _exit_after_interrupt(rc)
    return rc


def _exit_after_interrupt(rc: int) -> NoReturn:
    """Ends the program with `rc` once a Ctrl-C has been handled. CPython
    marks a KeyboardInterrupt that left an `exec()` of a string (as
    dataclasses, namedtuple and other imports run) as unhandled even when
    the program caught it later, and then kills itself with SIGINT at exit
    instead of returning the exit status: seen as -2, not 130, by a parent
    process in about one interrupt in five during imports. So exit here,
    after what the interpreter's own exit would do that matters (atexit
    handlers: logging, temporary files; flushing stdout and stderr)."""
    import atexit

    with contextlib.suppress(BaseException):
        atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(BaseException):
            stream.flush()
    os._exit(rc)


if __name__ == "__main__":
    sys.exit(main())
