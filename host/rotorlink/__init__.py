"""rotorlink: host tooling for the rotorlink interface board."""

from rotorlink.errors import RotorlinkError

__all__ = ["RotorlinkError"]
__version__ = "0.1.0"
