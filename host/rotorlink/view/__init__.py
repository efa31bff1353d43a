"""The live viewer for a second PC: `rotorlink view --listen [ADDR:]PORT`.

`Listener(address)` binds a UDP socket and feeds a `ViewState` (raw frames
or MAVLink, told apart per datagram); `render_png(state, path)` draws it
headless, `show(state)` in a window. It never sends anything.
"""

from rotorlink.view.listen import Listener, parse_listen
from rotorlink.view.plot import draw, render_png, show
from rotorlink.view.state import LinkStats, ViewState

__all__ = ["LinkStats", "Listener", "ViewState", "draw", "parse_listen", "render_png", "show"]
