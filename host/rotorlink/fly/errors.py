"""The flight package's errors, all under `FlyError` (a `RotorlinkError`).

    FlyError
    ├── MissionError        a mission file that fails validation (names file and line)
    ├── ConfigError         a mixer/controller configuration that fails validation
    ├── ControllerError     a controller that cannot be loaded
    └── FlightAborted       a flight that ended early (the log says why)
"""

from __future__ import annotations

from rotorlink.errors import RotorlinkError


class FlyError(RotorlinkError):
    """Root of the flight package's errors."""


class MissionError(FlyError):
    """A mission that cannot be flown; the message names the file and the line."""


class ConfigError(FlyError):
    """A mixer or controller configuration that fails validation."""


class ControllerError(FlyError):
    """A controller spec that does not name a loadable controller."""


class FlightAborted(FlyError):
    """The flight ended before the mission completed. `reason` is the event
    kind (gps_lost, link_lost, controller_error, board_failsafe, ...)."""

    def __init__(self, reason: str, message: str) -> None:
        self.reason = reason
        super().__init__(message)
