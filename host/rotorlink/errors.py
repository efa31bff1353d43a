"""The rotorlink exception tree: every error the package raises on purpose
derives from RotorlinkError, so a CLI can turn any of them into one line.

Host-side errors (transports, the Board client, the CLI) live here; the
protocol codec's own errors live in `rotorlink.protocol.errors` (among them
`CatalogueMismatch`, raised by the handshake) and the feature
packages define theirs in their own modules, all deriving from RotorlinkError.

    RotorlinkError
    ├── InvalidArgument              a bad value from the caller (also ValueError)
    ├── TransportError               anything about the link itself
    │   ├── UnknownScheme            a URL whose scheme no transport handles
    │   ├── BadUrl                   a URL that cannot be parsed for its scheme
    │   ├── NoSuchPort               the port/device/endpoint does not exist
    │   ├── PortPermissionDenied     the OS refused to open it (dialout group)
    │   ├── PortBusy                 another process holds the port
    │   ├── NotASerialPort           the path exists but is no serial device
    │   ├── TransportClosed          used after close()
    │   └── LinkLost                 the link died mid-session (USB unplugged)
    └── BoardError                   anything about the board's behaviour
        ├── NoBoardAnswer            nothing (or garbage) answered HELLO_REQ
        ├── NotConnected             no session yet (info, clock before the handshake)
        ├── BoardLost                the board stopped talking mid-session
        │   └── BoardReset           the board rebooted on its own (watchdog, brown-out)
        ├── CommandTimeout           no ACK/NACK within the timeout
        └── CommandRefused           NACK; one subclass per nack_error
"""

from __future__ import annotations


class RotorlinkError(Exception):
    """Root of every error rotorlink raises on purpose."""


class InvalidArgument(RotorlinkError, ValueError):
    """A caller's value the library refuses before anything is sent (a
    channel out of range, an unknown enum name); also a ValueError."""


# ---------------------------------------------------------------- transport


class TransportError(RotorlinkError):
    """A link could not be opened, or failed while in use."""


class UnknownScheme(TransportError):
    """No transport is registered for the URL's scheme."""


class BadUrl(TransportError):
    """The URL's scheme is known but the rest of it is malformed."""


class NoSuchPort(TransportError):
    """The named port, device or network endpoint does not exist."""


class PortPermissionDenied(TransportError):
    """The operating system refused access to the port."""


class PortBusy(TransportError):
    """Another process has the port open exclusively."""


class NotASerialPort(TransportError):
    """The path exists but is not a terminal device."""


class TransportClosed(TransportError):
    """The transport was used after it was closed."""


class LinkLost(TransportError):
    """The link failed mid-session: device unplugged, peer closed, I/O error."""


# -------------------------------------------------------------------- board


class BoardError(RotorlinkError):
    """The board (or whatever answers on the link) misbehaved."""


class NoBoardAnswer(BoardError):
    """Nothing answered HELLO_REQ with a valid HELLO within the timeout."""


class NotConnected(BoardError):
    """Something that needs an open session was asked before the handshake."""


class BoardLost(BoardError):
    """The board stopped answering, or its link died, during a session."""


class BoardReset(BoardLost):
    """The board reset mid-session without being asked (watchdog, brown-out,
    reset pin): the session and every setting made in it are gone.

    `cause` is the board's reset_cause name (WATCHDOG, BROWNOUT, ...),
    `cause_code` its value, `seen_by` how the host noticed (the boot HELLO,
    or a STATUS whose uptime went back or whose session flag cleared), and
    `reopened` True when the Board re-opened the session itself
    (`reopen_on_reset=True`): configure the board again and go on."""

    def __init__(self, url: str, cause: str, cause_code: int, seen_by: str,
                 reopened: bool = False) -> None:
        self.url = url
        self.cause = cause
        self.cause_code = cause_code
        self.seen_by = seen_by
        self.reopened = reopened
        then = ("the session was re-opened: configure the board again" if reopened else
                "the session is closed (connect again, or pass reopen_on_reset=True)")
        super().__init__(f"the board on {url} reset mid-session (reset cause {cause}, seen "
                         f"in {seen_by}); its settings are back to defaults and it is "
                         f"disarmed; {then}")


class CommandTimeout(BoardError):
    """A command got neither ACK nor NACK in time."""

    def __init__(self, command: str, seq: int, timeout: float) -> None:
        self.command = command
        self.seq = seq
        self.timeout = timeout
        super().__init__(
            f"{command} (seq {seq}) got no ACK or NACK within {timeout * 1000:.0f} ms"
        )


class CommandRefused(BoardError):
    """The board answered a command with NACK.

    `error` and `detail` are the NACK's raw values, `error_name` and
    `detail_name` their names (detail is a refuse_reason for REFUSED_SAFETY,
    else the offending field index)."""

    def __init__(
        self, command: str, seq: int, error: int, error_name: str, detail: int, detail_name: str
    ) -> None:
        self.command = command
        self.seq = seq
        self.error = error
        self.error_name = error_name
        self.detail = detail
        self.detail_name = detail_name
        super().__init__(
            f"board refused {command} (seq {seq}): NACK {error_name} ({error}), "
            f"detail {detail_name} ({detail})"
        )


class UnknownMessageNack(CommandRefused):
    """NACK UNKNOWN_MESSAGE: the board does not know the message id."""


class BadLengthNack(CommandRefused):
    """NACK BAD_LENGTH: the payload length is wrong for the id."""


class OutOfRange(CommandRefused):
    """NACK OUT_OF_RANGE: a field value is outside what the board accepts."""


class NotArmed(CommandRefused):
    """NACK NOT_ARMED: the command needs an armed board."""


class RefusedSafety(CommandRefused):
    """NACK REFUSED_SAFETY: a safety rule forbids it; detail says which."""


class Busy(CommandRefused):
    """NACK BUSY: the board is doing something that excludes this command."""


class NoSession(CommandRefused):
    """NACK NO_SESSION: no matching HELLO_REQ opened a session yet."""


class BadMagic(CommandRefused):
    """NACK BAD_MAGIC: ARM or REBOOT carried the wrong magic."""


class Unsupported(CommandRefused):
    """NACK UNSUPPORTED: this board cannot do that."""


NACK_EXCEPTIONS: dict[str, type[CommandRefused]] = {
    "UNKNOWN_MESSAGE": UnknownMessageNack,
    "BAD_LENGTH": BadLengthNack,
    "OUT_OF_RANGE": OutOfRange,
    "NOT_ARMED": NotArmed,
    "REFUSED_SAFETY": RefusedSafety,
    "BUSY": Busy,
    "NO_SESSION": NoSession,
    "BAD_MAGIC": BadMagic,
    "UNSUPPORTED": Unsupported,
}
