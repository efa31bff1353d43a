"""The export package's exception (a RotorlinkError)."""

from __future__ import annotations

from rotorlink.errors import RotorlinkError


class ExportError(RotorlinkError):
    """A log cannot be converted, or the converted file cannot be written."""


__all__ = ["ExportError"]
