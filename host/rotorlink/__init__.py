"""rotorlink: host tooling for the rotorlink interface board.

    import rotorlink
    with rotorlink.connect("socket://127.0.0.1:40123") as board:
        ...

`connect` and `Board` are in `rotorlink.board` (API in its docstring);
transports by URL in `rotorlink.transport`; the exception tree in
`rotorlink.errors`. They are imported on first use, so `import rotorlink`
stays cheap and has no side effects.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from rotorlink.errors import RotorlinkError

if TYPE_CHECKING:
    from rotorlink.board import Board, BoardInfo, ClockSync, Sample, Subscription, connect

__all__ = [
    "Board",
    "BoardInfo",
    "ClockSync",
    "RotorlinkError",
    "Sample",
    "Subscription",
    "connect",
]
__version__ = "0.1.0"

_LAZY = {"Board", "BoardInfo", "ClockSync", "Sample", "Subscription", "connect"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from rotorlink import board

        return getattr(board, name)
    raise AttributeError(f"module 'rotorlink' has no attribute {name!r}")
