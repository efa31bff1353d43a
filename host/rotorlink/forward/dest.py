"""Destinations: `HOST:PORT[,STREAM=HZ,...]` specs, and one connected,
non-blocking UDP socket per destination.

A connected socket is what lets the kernel report an ICMP port unreachable
back to us (as ECONNREFUSED on a later send): the forwarder counts it and
keeps sending, so a viewer that starts late simply starts receiving. A full
socket buffer (EAGAIN / ENOBUFS) drops that datagram and counts it; a send
never blocks the caller.
"""

from __future__ import annotations

import errno
import socket
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from rotorlink.forward.errors import BadDestination, BadRateSpec

MAX_DATAGRAM = 1452
"""Payload bytes of one datagram: a 1500-byte Ethernet MTU less the IPv6
(40 bytes, RFC 8200) and UDP (8, RFC 768) headers, so no batch is
fragmented to an IPv6 destination either (IPv4's 20-byte header would
allow 1472)."""

_DROP_ERRNOS = (errno.EAGAIN, errno.EWOULDBLOCK, errno.ENOBUFS)
_DOWN_ERRNOS = (errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH, errno.EHOSTDOWN)


def split_host_port(text: str, what: str = "destination", default_host: str | None = None
                    ) -> tuple[str, int]:
    """`HOST:PORT`, `[IPv6]:PORT`, or (with `default_host`) a bare `PORT`."""
    spec = text.strip()
    host: str | None
    if spec.startswith("["):
        end = spec.find("]")
        if end < 0 or spec[end + 1 : end + 2] != ":":
            raise BadDestination(f"{what} {text!r}: expected [IPV6]:PORT")
        host, port_text = spec[1:end], spec[end + 2 :]
    elif ":" in spec:
        host, port_text = spec.rsplit(":", 1)
    elif default_host is not None:
        host, port_text = default_host, spec
    else:
        raise BadDestination(f"{what} {text!r}: expected HOST:PORT")
    if not host:
        if default_host is None:
            raise BadDestination(f"{what} {text!r}: the host is empty")
        host = default_host
    if not port_text.isdigit():
        raise BadDestination(f"{what} {text!r}: port {port_text!r} is not a number")
    port = int(port_text)
    if not 0 < port < 65536:
        raise BadDestination(f"{what} {text!r}: port {port} is outside 1..65535")
    return host, port


def parse_rates(items: Iterable[str], known: Iterable[str], what: str) -> dict[str, float]:
    """`STREAM=HZ` items (HZ > 0, or 0 to turn a stream off) for the names in `known`."""
    names = set(known)
    rates: dict[str, float] = {}
    for item in items:
        name, sep, hz_text = item.partition("=")
        name = name.strip().upper()
        if not sep or not name:
            raise BadRateSpec(f"{what}: rate limit {item!r} is not STREAM=HZ")
        if name not in names:
            raise BadRateSpec(
                f"{what}: {name!r} is not a stream of this format; streams: "
                + ", ".join(sorted(names))
            )
        try:
            hz = float(hz_text)
        except ValueError:
            raise BadRateSpec(f"{what}: rate {hz_text!r} of {name} is not a number") from None
        if not hz >= 0.0 or hz == float("inf"):
            raise BadRateSpec(f"{what}: rate of {name} must be >= 0 Hz, got {hz_text}")
        rates[name] = hz
    return rates


@dataclass(frozen=True)
class DestinationSpec:
    """Where to send, and the per-stream rate limits (Hz; 0 = never) for it."""

    host: str
    port: int
    rates: Mapping[str, float] = field(default_factory=dict)

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{host}:{self.port}"


def parse_destination(text: str, streams: Iterable[str] = ()) -> DestinationSpec:
    """`HOST:PORT[,STREAM=HZ,...]`: a destination and its own rate limits."""
    head, *rate_items = text.split(",")
    host, port = split_host_port(head)
    rates = parse_rates(rate_items, streams, f"destination {text!r}") if rate_items else {}
    return DestinationSpec(host, port, rates)


BURST_S = 0.1
"""How far behind its schedule a rate limit may fall and still catch up: a
host that was starved for up to this long reads the frames of that time in
one go, and a limited stream still gets its rate over them (a token bucket
BURST_S deep). A longer pause banks no more credit than that."""


class RateLimiter:
    """At most `hz` events a second on average, without drift: the next slot
    advances by 1/hz per event; it may lag the clock by at most BURST_S (or
    one interval, if longer), so a reader that was starved for a few tens of
    ms still passes the rate over them, and over any span T at most
    hz * (T + BURST_S) + 1 events pass."""

    __slots__ = ("interval_ns", "lag_ns", "next_ns")

    def __init__(self, hz: float) -> None:
        self.interval_ns = int(1e9 / hz) if hz > 0 else -1
        self.lag_ns = max(self.interval_ns, int(BURST_S * 1e9))
        self.next_ns = 0

    def ready(self, now_ns: int) -> bool:
        """Would `allow(now_ns)` pass (without taking the slot)?"""
        return self.interval_ns >= 0 and now_ns >= self.next_ns

    def allow(self, now_ns: int) -> bool:
        if self.interval_ns < 0:
            return False
        if now_ns < self.next_ns:
            return False
        nxt = self.next_ns + self.interval_ns
        floor = now_ns - self.lag_ns + self.interval_ns
        self.next_ns = nxt if nxt > floor else floor
        return True


@dataclass
class DestinationCounters:
    datagrams: int = 0
    """Datagrams that left."""
    bytes: int = 0
    not_sent: int = 0
    """Sends that failed, for any of the reasons below."""
    unreachable: int = 0
    """ICMP unreachable reports (on a send or on the receive side)."""
    dropped_full: int = 0
    send_errors: int = 0
    rate_limited: int = 0


class Destination:
    """One connected UDP socket to one destination, with its counters."""

    def __init__(self, spec: DestinationSpec, bind: tuple[str, int] | None = None,
                 sndbuf: int | None = None) -> None:
        self.spec = spec
        self.counters = DestinationCounters()
        try:
            infos = socket.getaddrinfo(spec.host, spec.port, type=socket.SOCK_DGRAM)
        except socket.gaierror as exc:
            raise BadDestination(f"cannot resolve {spec.host!r} ({spec}): {exc.strerror}") from None
        family, _, _, _, addr = infos[0]
        self.address: tuple[str, int] = (str(addr[0]), int(addr[1]))
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            if sndbuf is not None:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, sndbuf)
            if bind is not None:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                if hasattr(socket, "SO_REUSEPORT"):
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
                sock.bind(bind)
            sock.connect(addr)
        except OSError as exc:
            sock.close()
            where = f" from {bind[0]}:{bind[1]}" if bind else ""
            raise BadDestination(f"cannot send to {spec}{where}: {exc.strerror}") from None
        sock.setblocking(False)
        self.sock = sock
        self.local_address: tuple[str, int] = sock.getsockname()[:2]
        self.limits: dict[str, RateLimiter] = {}

    def set_rates(self, defaults: Mapping[str, float]) -> None:
        """Rate limiters from the format's defaults overridden by this destination's."""
        merged = {**defaults, **self.spec.rates}
        self.limits = {name: RateLimiter(hz) for name, hz in merged.items()}

    def allow(self, stream: str, now_ns: int) -> bool:
        lim = self.limits.get(stream)
        if lim is None or lim.allow(now_ns):
            return True
        self.counters.rate_limited += 1
        return False

    def send(self, data: bytes) -> bool:
        """Send one datagram without blocking; False (and counted) if it did not leave."""
        c = self.counters
        try:
            self.sock.send(data)
        except OSError as exc:
            c.not_sent += 1
            if exc.errno in _DOWN_ERRNOS:
                c.unreachable += 1
            elif exc.errno in _DROP_ERRNOS:
                c.dropped_full += 1
            else:
                c.send_errors += 1
            return False
        c.datagrams += 1
        c.bytes += len(data)
        return True

    def close(self) -> None:
        self.sock.close()


def open_destinations(specs: Sequence[DestinationSpec], bind: tuple[str, int] | None = None,
                      sndbuf: int | None = None) -> list[Destination]:
    """One Destination per spec; none left open if one fails."""
    if not specs:
        raise BadDestination("no destination: give at least one HOST:PORT")
    out: list[Destination] = []
    try:
        for spec in specs:
            out.append(Destination(spec, bind, sndbuf))
    except BaseException:
        for d in out:
            d.close()
        raise
    return out


