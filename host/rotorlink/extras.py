"""The optional parts of the install, and the error that names the one missing.

The core install (protocol, transports, Board, CLI, emulator, forwarder,
flasher) needs no scientific stack. The bench fits need scipy, and every
plot needs matplotlib: they come with the extras ``rotorlink[bench]``,
``rotorlink[fly]``, ``rotorlink[view]``; MCAP, Parquet and the live Foxglove
feed need ``rotorlink[export]``; all at once: ``rotorlink[full]``.

    >>> from rotorlink.extras import require
    >>> stats = require("scipy.stats", "bench")   # doctest: +SKIP

raises :class:`MissingExtra` (a RotorlinkError, so the CLI prints it as one
line) instead of a ModuleNotFoundError when scipy is not installed.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from rotorlink.errors import RotorlinkError

#: The extras of pyproject.toml and the modules each brings.
EXTRAS: dict[str, tuple[str, ...]] = {
    "bench": ("scipy", "matplotlib"),
    "fly": ("matplotlib",),
    "view": ("matplotlib",),
    "export": ("mcap", "pyarrow", "foxglove"),
}
#: The extra each subcommand's optional imports come from.
COMMAND_EXTRA = {"bench": "bench", "fly": "fly", "view": "view", "decode": "export",
                 "forward": "export", "log": "export"}


class MissingExtra(RotorlinkError):
    """An optional dependency is not installed; the message names the extra."""

    def __init__(self, module: str, extra: str, what: str = "this") -> None:
        self.module, self.extra = module, extra
        super().__init__(f"{what} needs {module}, which is not installed: "
                         f"pip install 'rotorlink[{extra}]'")


def extra_for(module: str, command: str | None = None) -> str | None:
    """The extra that installs `module` (a dotted name), preferring the
    command's own; None when no extra brings it (then it is a real bug)."""
    top = module.partition(".")[0]
    own = COMMAND_EXTRA.get(command or "")
    if own is not None and top in EXTRAS[own]:
        return own
    if any(top in mods for mods in EXTRAS.values()):
        return "full"
    return None


def missing_extra(exc: ModuleNotFoundError, command: str | None = None) -> MissingExtra | None:
    """The MissingExtra an import failure means, or None if it is not one."""
    name = exc.name or ""
    extra = extra_for(name, command)
    if extra is None:
        return None
    what = f"`rotorlink {command}`" if command else "this"
    return MissingExtra(name.partition(".")[0], extra, what)


def require(module: str, extra: str) -> ModuleType:
    """Imports `module`, or raises MissingExtra naming `extra`."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name and module.startswith(exc.name):
            raise MissingExtra(exc.name.partition(".")[0], extra) from None
        raise
