"""Errors of :mod:`rotorlink.protocol`: every one derives from :class:`ProtocolError`.

Decoding never raises for bad bytes on the wire: a receiver reports those as
:class:`rotorlink.protocol.DecodeError` events. The exceptions below are for
mistakes of the caller (encoding a value that does not fit, asking for a
message that does not exist), a mismatched catalogue, and unreadable log files.
"""

from __future__ import annotations

from rotorlink.errors import RotorlinkError


class ProtocolError(RotorlinkError):
    """Root of every error of the protocol package."""


class UnknownMessageError(ProtocolError):
    """A message name or id that is not in the catalogue."""


class FieldError(ProtocolError):
    """A field value that cannot be encoded; the message names message and field."""

    def __init__(self, message: str, field: str, reason: str) -> None:
        super().__init__(f"{message}.{field}: {reason}")
        self.message_name = message
        self.field = field
        self.reason = reason


class FieldRangeError(FieldError):
    """An integer outside its type's range, a float too large for f32, a tail too long."""


class FieldTypeError(FieldError):
    """A value of the wrong Python type (a float for an integer field, a str for bytes)."""


class FieldCountError(FieldError):
    """An array field given with the wrong number of elements."""


class MissingFieldError(FieldError):
    """A field of the message was not given."""


class UnexpectedFieldError(FieldError):
    """A field name that the message does not have."""


class SequenceError(ProtocolError):
    """A frame sequence number outside 0..255."""


class CatalogueMismatch(ProtocolError):
    """The peer speaks another protocol version or catalogue; the message names both."""

    def __init__(self, ours_version: int, ours_hash: int, theirs_version: int,
                 theirs_hash: int) -> None:
        super().__init__(
            f"catalogue mismatch: this host speaks protocol {ours_version} catalogue "
            f"{ours_hash:#010x}, the board speaks protocol {theirs_version} catalogue "
            f"{theirs_hash:#010x}; update the firmware or the host tools so both match")
        self.ours_version = ours_version
        self.ours_hash = ours_hash
        self.theirs_version = theirs_version
        self.theirs_hash = theirs_hash


class LogFormatError(ProtocolError):
    """A file that is not a rotorlink log, or one of an unsupported log format version."""


class LogWriteError(ProtocolError):
    """Writing a log failed (full disk, closed file); records written before stay valid."""
