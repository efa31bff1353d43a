"""Errors of the forwarder and the viewer (all derive from RotorlinkError).

    ForwardError
    ├── BadDestination     a --to / --forward / --listen / --bind spec that cannot be used
    ├── BadRateSpec        a STREAM=HZ rate limit that names no stream or no rate
    └── KeyFileError       a --key file that is missing, empty, too open or malformed
"""

from __future__ import annotations

from rotorlink.errors import RotorlinkError


class ForwardError(RotorlinkError):
    """Root of the forwarder's and viewer's errors."""


class BadDestination(ForwardError):
    """A HOST:PORT spec that cannot be parsed, resolved or bound."""


class BadRateSpec(ForwardError):
    """A per-stream rate limit that cannot be used."""


class KeyFileError(ForwardError):
    """The shared key for network commands cannot be loaded."""
