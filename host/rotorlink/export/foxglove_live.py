"""A live Foxglove WebSocket feed of the board's telemetry (the
``foxglove.websocket.v1`` protocol, served by the Foxglove SDK).

Foxglove on a second PC connects to ``ws://ADDR:PORT`` and sees the same
channels as an MCAP recording (:mod:`rotorlink.export.mcapfile`): one per
message type with its catalogue JSON Schema, SI values, and GPS fixes as
``foxglove.LocationFix``. Message timestamps are the board time mapped onto
the host clock. The feed is one-way: the server advertises no client
publishing, parameters or services, so nothing received commands the board.
It binds 127.0.0.1 unless told otherwise, as the UDP destinations do.
"""

from __future__ import annotations

import json
import threading
from typing import Any

from rotorlink.protocol.catalogue import MESSAGES, message_spec

from .errors import ExportError
from .mcapfile import GPS_FIX_TOPIC, LOCATION_FIX_SCHEMA, TOPIC_PREFIX, location_fix
from .schema import MessageStream, schema_bytes

DEFAULT_PORT = 8765
#: Messages queued per client before the oldest is dropped (about 3 s of every stream at
#: its default rate): a stalled viewer loses old data, it never holds the board's link.
DEFAULT_BACKLOG = 4096


class _Listener:
    """The SDK's server callbacks: only subscriptions are of interest (nothing a client
    sends is acted on: the feed advertises no capability that takes input)."""

    def __init__(self, feed: FoxgloveFeed) -> None:
        self._feed = feed

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._feed._on_subscribe(client.id, channel.id, True)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        self._feed._on_subscribe(client.id, channel.id, False)


def parse_address(spec: str) -> tuple[str, int]:
    """``foxglove://ADDR:PORT``, ``ADDR:PORT`` or ``:PORT`` (127.0.0.1) -> (host, port)."""
    rest = spec.removeprefix("foxglove://")
    host, sep, port = rest.rpartition(":")
    if not sep:
        host, port = rest, str(DEFAULT_PORT)
    host = host.strip("[]") or "127.0.0.1"
    try:
        p = int(port)
    except ValueError:
        raise ExportError(f"{spec!r}: the port must be a number (foxglove://ADDR:PORT)") from None
    if not 0 <= p <= 65535:
        raise ExportError(f"{spec!r}: port {p} is outside 0..65535")
    return host, p


class FoxgloveFeed:
    """Serves decoded telemetry to Foxglove clients; ``feed(data, t_ns)`` takes each read
    from the link, ``close()`` stops the server. Port 0 picks a free port (see ``port``)."""

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 name: str = "rotorlink", backlog: int = DEFAULT_BACKLOG) -> None:
        import foxglove

        self._fg = foxglove
        self._context = foxglove.Context()
        self._lock = threading.Lock()
        self._subscribed: dict[int, set[int]] = {}  # client id -> channel ids
        try:
            self._server = foxglove.start_server(name=name, host=host, port=port,
                                                 capabilities=[], context=self._context,
                                                 server_listener=_Listener(self),
                                                 message_backlog_size=backlog)
        except Exception as e:  # the SDK raises its own error types for bind failures
            raise ExportError(f"cannot serve Foxglove on {host}:{port}: {e}") from e
        self.host = host
        self._stream = MessageStream()
        self._channels: dict[str, Any] = {}
        self.messages = 0
        """Messages published so far (to every connected client)."""
        # every telemetry channel from the start, so a client sees them all at once
        for spec in MESSAGES.values():
            if spec.direction == "board_to_host":
                self._message_channel(spec.name)

    def _on_subscribe(self, client_id: int, channel_id: int, on: bool) -> None:
        with self._lock:
            chans = self._subscribed.setdefault(client_id, set())
            if on:
                chans.add(channel_id)
            else:
                chans.discard(channel_id)
                if not chans:
                    del self._subscribed[client_id]

    @property
    def subscriptions(self) -> dict[str, int]:
        """Subscribed clients per topic, as the server has taken them."""
        with self._lock:
            ids = [c for chans in self._subscribed.values() for c in chans]
        topics = {ch.id(): t for t, ch in self._channels.items()}
        out: dict[str, int] = {}
        for cid in ids:
            if cid in topics:
                out[topics[cid]] = out.get(topics[cid], 0) + 1
        return out

    @property
    def port(self) -> int:
        return int(self._server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _channel(self, topic: str, schema_name: str, schema: bytes,
                 metadata: dict[str, str] | None = None) -> Any:
        ch = self._channels.get(topic)
        if ch is None:
            ch = self._channels[topic] = self._fg.Channel(
                topic, schema=self._fg.Schema(name=schema_name, encoding="jsonschema",
                                              data=schema),
                message_encoding="json", context=self._context, metadata=metadata)
        return ch

    def _message_channel(self, name: str) -> Any:
        return self._channel(TOPIC_PREFIX + name, f"rotorlink.{name}", schema_bytes(name),
                             {"msg_id": str(message_spec(name).msg_id)})

    def feed(self, data: bytes, t_ns: int) -> None:
        """Decode one read from the link and publish its messages."""
        for r in self._stream.feed(data, t_ns):
            self._message_channel(r.name).log(json.dumps(r.obj).encode(), log_time=r.publish_ns)
            self.messages += 1
            fix = location_fix(r)
            if fix is not None:
                self._channel(GPS_FIX_TOPIC, "foxglove.LocationFix",
                              json.dumps(LOCATION_FIX_SCHEMA).encode()).log(
                    json.dumps(fix).encode(), log_time=r.publish_ns)

    def close(self) -> None:
        self._server.stop()

    def __enter__(self) -> FoxgloveFeed:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["DEFAULT_BACKLOG", "DEFAULT_PORT", "FoxgloveFeed", "parse_address"]
