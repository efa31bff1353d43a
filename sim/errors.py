"""Errors of the board emulator; all derive from rotorlink's root."""

from rotorlink.errors import RotorlinkError


class SimError(RotorlinkError):
    """Root of every error the emulator raises on purpose."""


class BuildError(SimError):
    """The emulator library could not be built or loaded."""


class ParamsError(SimError):
    """A parameter file is malformed: the message names file, line and key."""


class ScenarioError(SimError):
    """A scenario file or a --fault spec is malformed."""


class LinkError(SimError):
    """A link endpoint could not be opened (port in use, no pty, CAN bus)."""


class ControlError(SimError):
    """The control channel refused a request or the emulator went away."""
