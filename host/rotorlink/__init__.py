"""rotorlink: host tooling for the rotorlink interface board.

    import rotorlink
    with rotorlink.connect("socket://127.0.0.1:40123") as board:
        ...
        with rotorlink.record(board, "run.rlog"):    # the byte stream, in the background
            ...

`connect` and `Board` are in `rotorlink.board` (API in its docstring);
`record` in `rotorlink.recording`; transports by URL in
`rotorlink.transport`; the exception tree in `rotorlink.errors`; the codec
and `decode_log` in `rotorlink.protocol`; the emulator in `rotorlink.sim`.
They are imported on first use, so `import rotorlink` stays cheap and has
no side effects.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from rotorlink.errors import RotorlinkError

if TYPE_CHECKING:
    from rotorlink.board import Board, BoardInfo, ClockSync, Sample, Subscription, connect
    from rotorlink.recording import Recording, record

__all__ = [
    "FIRMWARE_VERSION",
    "Board",
    "BoardInfo",
    "ClockSync",
    "Recording",
    "RotorlinkError",
    "Sample",
    "Subscription",
    "__version__",
    "connect",
    "record",
]

#: The package's version (pyproject.toml reads it from here).
__version__ = "0.1.0"
#: The firmware release this package was made with and for: the same number
#: as the firmware's own (board/core/core_cfg.h, mk/stm32.mk), which a board
#: reports in HELLO (`rotorlink info`); tests/packaging/test_version.py holds
#: them equal.
FIRMWARE_VERSION = "0.1.0"

_LAZY = {
    "Board": "rotorlink.board",
    "BoardInfo": "rotorlink.board",
    "ClockSync": "rotorlink.board",
    "Sample": "rotorlink.board",
    "Subscription": "rotorlink.board",
    "connect": "rotorlink.board",
    "Recording": "rotorlink.recording",
    "record": "rotorlink.recording",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is not None:
        import importlib

        return getattr(importlib.import_module(module), name)
    raise AttributeError(f"module 'rotorlink' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
