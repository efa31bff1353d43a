"""Options and set-up shared by every suite.

Hardware tests are opt-in, never required: `pytest -m hardware --hardware
/dev/ttyUSB0` runs them against a real board; without the option they skip.

The emulator library is built once, here, before any test runs (and before
any pytest-xdist worker starts: workers skip this): a first build takes a
minute or more, which inside a test would count against that test's
timeout, and two processes building into the shared build/ at once race.
`sim.launch()` still runs `make sim-lib` once per process, then a no-op.
"""

from __future__ import annotations

import signal
import sys

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--hardware",
        metavar="URL",
        default=None,
        help="run the hardware-marked tests against the board at URL (e.g. /dev/ttyUSB0)",
    )


def _default_sigint_for_children() -> None:
    """A suite started as a background job of a non-interactive shell
    (`make test &`, a CI script) inherits SIGINT ignored, and every child
    it starts inherits that across exec: a test that presses Ctrl-C on a
    flasher or a bench run would then see the child ignore it (the flasher
    ran on into a cut line and failed its 0x7F sync). rotorlink keeps an
    inherited SIG_IGN, as a program run with `&` should; the tests model a
    user at a terminal, so the suite restores the default first."""
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_configure(config: pytest.Config) -> None:
    _default_sigint_for_children()
    if hasattr(config, "workerinput"):  # an xdist worker: the controller built it
        return
    if config.option.collectonly or config.option.help:
        return
    try:
        from rotorlink.sim.lib import build
    except ImportError as exc:  # the emulator tests will say so; the others still run
        print(f"conftest: the emulator package does not import ({exc})", file=sys.stderr)
        return
    try:
        build(quiet=True, strict=True)
    except Exception as exc:  # a broken build fails the emulator tests, not the collection
        print(f"conftest: building the emulator library failed: {exc}", file=sys.stderr)


MAKE_GROUP = "make"
"""Tests that run `make` on the shared build/ (the firmware, its self-test
image, the protocol extension): one xdist worker runs them all, one after the
other, since two makes writing the same objects at once would race."""


LONGEST_FILES = (
    "tests/packaging/test_packaging.py",
    "tests/fly/test_flight.py",
    "tests/bench_runner/test_fit.py",
    "tests/forward/test_view.py",
    "tests/flash/test_flash_pty.py",
)
"""The files that take longest (minutes each, measured with --durations): they
start first, so that two workers do not end with one of them alone on one."""


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """`make test` runs the suite on two pytest-xdist workers with
    `--dist loadgroup`. Each test file is one group (its module-scoped
    emulators start once, as in a serial run) unless it names its group; the
    longest files go first (a stable sort: the order within a file stays)."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))

    def rank(item: pytest.Item) -> int:
        path = item.nodeid.split("::", 1)[0]
        return LONGEST_FILES.index(path) if path in LONGEST_FILES else len(LONGEST_FILES)

    items.sort(key=rank)
