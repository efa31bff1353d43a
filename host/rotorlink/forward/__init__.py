"""Telemetry to a second PC: the UDP forwarder (raw frames or MAVLink 2).

    import rotorlink
    from rotorlink import forward

    with rotorlink.connect(url) as board, forward.attach(
            board, ["192.168.1.20:14550"], fmt="mavlink", rates=["ATTITUDE=50"]) as fwd:
        ...                              # telemetry flows while the block runs
        print(fwd.stats())

- `attach(board, destinations, fmt="raw"|"mavlink", **options) -> Forwarder`
  (`options`: `rates`, `bind`, `system_id`, `imu`, `allow_commands`, `key`,
  `allow_arm`, `window_s`, `sndbuf`, `on_event`); `Forwarder.attach(board)`
  moves it to another Board (after a reconnect); `close()`.
- Destinations are `HOST:PORT[,STREAM=HZ,...]`: per-destination rate
  limits by stream (catalogue names for raw, MAVLink names for mavlink).
- For the other long-running commands: `add_forward_args(parser)` adds
  `--forward HOST:PORT` (repeatable) and `--forward-format`, and
  `with forward_from_args(board, args):` forwards while the block runs
  (does nothing without `--forward`).
- `serve(url, forwarder, duration=...)`: what `rotorlink forward` runs
  (reconnects a lost board, re-opens the session after a reset).
- Commands from the network: only with `allow_commands=True` and a `key`
  (`auth.load_key(path)`); see `rotorlink.forward.auth` for the formats.
"""

from rotorlink.forward.args import add_forward_args, forward_from_args
from rotorlink.forward.attitude import Mahony
from rotorlink.forward.auth import load_key, seal_raw, write_key
from rotorlink.forward.core import FORMATS, Forwarder, ForwarderStats, attach, streams_of
from rotorlink.forward.dest import DestinationSpec, parse_destination
from rotorlink.forward.errors import BadDestination, BadRateSpec, ForwardError, KeyFileError
from rotorlink.forward.service import format_stats, serve

__all__ = [
    "FORMATS",
    "BadDestination",
    "BadRateSpec",
    "DestinationSpec",
    "ForwardError",
    "Forwarder",
    "ForwarderStats",
    "KeyFileError",
    "Mahony",
    "add_forward_args",
    "attach",
    "format_stats",
    "forward_from_args",
    "load_key",
    "parse_destination",
    "seal_raw",
    "serve",
    "streams_of",
    "write_key",
]
