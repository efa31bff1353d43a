"""The transport base class and the registry of URL schemes.

A transport moves bytes between the host and a board. It knows nothing of
frames except one rule the Board client keeps: every `write()` carries one or
more whole encoded frames, so datagram transports (UDP) can send each write
as one datagram and segmenting transports (CAN) can cut it into CAN frames.

Template method, as python-can's `BusABC.recv()` / `_recv_internal()`:
the public `read()`, `write()` and `close()` here do the state checks, the
locking, the byte counters and the translation of backend exceptions into
`LinkLost`; a backend overrides only `_read_chunk()`, `_write_chunk()` and
`_close()`, and lists its backend exception types in `_link_errors`;
`_in_waiting()` and `_reset_input()` have defaults a backend may improve.
"""

from __future__ import annotations

import contextlib
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import ClassVar

from rotorlink.errors import LinkLost, TransportClosed, UnknownScheme

DEFAULT_READ_TIMEOUT = 0.05
"""Seconds a `read()` may block when nothing arrives."""


class Transport(ABC):
    """A byte link to one board, opened from a URL.

    `read()` blocks at most `read_timeout` seconds and returns b"" when
    nothing arrived; it raises `LinkLost` when the link died and
    `TransportClosed` after `close()`. `write()` is thread-safe. `read()` is
    meant for a single reader thread."""

    schemes: ClassVar[tuple[str, ...]] = ()
    """URL schemes this class handles ("" for bare device paths)."""

    aligned: ClassVar[bool] = False
    """True when the first bytes read always start a frame (datagrams); a
    byte stream may start mid-frame, so a receiver skips to the first 0x00."""

    def __init__(self, url: str, read_timeout: float = DEFAULT_READ_TIMEOUT) -> None:
        self.url = url
        self.read_timeout = read_timeout
        self.bytes_in = 0
        self.bytes_out = 0
        self._closed = False
        self._link_errors: tuple[type[BaseException], ...] = (OSError,)
        """Backend exceptions that mean the link died; backends extend it."""
        self._write_lock = threading.Lock()

    # ------------------------------------------------------------- public

    @property
    def is_open(self) -> bool:
        return not self._closed

    def read(self) -> bytes:
        """Bytes that arrived, waiting up to `read_timeout`; b"" if none."""
        if self._closed:
            raise TransportClosed(f"{self.url}: read after close")
        try:
            data = self._read_chunk()
        except self._link_errors as exc:
            if self._closed:
                raise TransportClosed(f"{self.url}: closed while reading") from exc
            raise LinkLost(f"{self.url}: link lost while reading: {exc}") from exc
        self.bytes_in += len(data)
        return data

    def write(self, data: bytes) -> None:
        """Send `data`, one or more whole encoded frames."""
        if not data:
            return
        with self._write_lock:
            if self._closed:
                raise TransportClosed(f"{self.url}: write after close")
            try:
                self._write_chunk(data)
            except self._link_errors as exc:
                raise LinkLost(f"{self.url}: link lost while writing: {exc}") from exc
            self.bytes_out += len(data)

    def in_waiting(self) -> int:
        """Bytes (or datagrams) received by the OS and not read yet; 0 when
        nothing waits or the backend cannot tell. A deadline uses it: while
        bytes wait unread, the reply may be among them, so no time passes."""
        if self._closed:
            return 0
        try:
            return self._in_waiting()
        except self._link_errors:
            return 0

    def reset_input(self) -> None:
        """Discard what the OS has received and nobody has read yet (a
        handshake does this: a busy line's backlog belongs to nobody)."""
        if self._closed:
            return
        with contextlib.suppress(*self._link_errors):
            self._reset_input()

    def close(self) -> None:
        """Release the port. Idempotent; never raises for a dead link."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(*self._link_errors):
            self._close()

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "open" if self.is_open else "closed"
        return f"<{type(self).__name__} {self.url} {state}>"

    # ------------------------------------------------------------ backend

    @abstractmethod
    def _read_chunk(self) -> bytes:
        """Block up to `read_timeout` for bytes; return what arrived."""

    @abstractmethod
    def _write_chunk(self, data: bytes) -> None:
        """Send all of `data` (called with the write lock held)."""

    @abstractmethod
    def _close(self) -> None:
        """Release the backend's resources."""

    def _in_waiting(self) -> int:
        """Backend: bytes received and unread (override where the OS can say)."""
        return 0

    def _reset_input(self) -> None:
        """Backend: drop received, unread bytes (default: read them away)."""
        for _ in range(64):
            if not self._in_waiting():
                return
            self._read_chunk()


TransportFactory = Callable[..., Transport]

_REGISTRY: dict[str, type[Transport]] = {}
_FALLBACKS: list[Callable[[str], type[Transport] | None]] = []


def register_transport(cls: type[Transport]) -> type[Transport]:
    """Class decorator: handle every scheme in `cls.schemes`."""
    for scheme in cls.schemes:
        _REGISTRY[scheme] = cls
    return cls


def register_fallback(resolver: Callable[[str], type[Transport] | None]) -> None:
    """Add a resolver consulted for schemes not in the registry (pyserial's
    own URL handlers are found this way)."""
    _FALLBACKS.append(resolver)


def scheme_of(url: str) -> str:
    """The URL's scheme, or "" for a bare device path (`/dev/ttyUSB0`, `COM3`)."""
    head, sep, _ = url.partition("://")
    return head.lower() if sep else ""


def transport_class(url: str) -> type[Transport]:
    """The transport class that handles `url`, or UnknownScheme."""
    scheme = scheme_of(url)
    cls = _REGISTRY.get(scheme)
    if cls is not None:
        return cls
    for resolver in _FALLBACKS:
        found = resolver(scheme)
        if found is not None:
            return found
    raise UnknownScheme(
        f"unknown transport scheme {scheme!r} in {url!r}; known: {', '.join(known_schemes())}"
    )


def known_schemes() -> list[str]:
    """Registered schemes, as `scheme://`, plus the bare device path form."""
    names = [f"{s}://" for s in sorted(_REGISTRY) if s]
    return ["a device path (/dev/ttyUSB0, COM3)", *names]
