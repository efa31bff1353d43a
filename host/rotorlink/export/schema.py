"""JSON Schemas of the board's messages, generated from the catalogue, and
the conversion of one decoded message to the JSON object they describe.

Every numeric field is in SI (``raw * scale + offset`` in the catalogue's
unit, named in the field's description); arrays stay arrays; an enum field
holds its raw value and a sibling ``<name>_name`` holds the catalogue name;
a bytes tail (TEXT) is text. ``t_board_us`` is the board time of the sample
(unwrapped to 64 bits by the caller), ``seq`` the frame's sequence number.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from rotorlink.board import ClockSync, fit_clock
from rotorlink.protocol.catalogue import ENUMS, MESSAGES, MessageSpec, message_spec
from rotorlink.protocol.codec import DecodeError, StreamDecoder
from rotorlink.protocol.message import Message

#: The field that carries a message's board time, for messages that have one.
TIME_FIELDS = ("t_us", "t0_us")


def time_field(spec: MessageSpec) -> str | None:
    """The name of the board-time field of a message, or None."""
    return next((t for t in TIME_FIELDS if t in spec.by_name), None)


def _describe(unit: str, doc: str) -> str:
    parts = [p for p in (f"unit: {unit}" if unit else "", doc) if p]
    return "; ".join(parts) or "raw value (no unit)"


def json_schema(name: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of one board-to-host message as JSON."""
    spec = message_spec(name)
    props: dict[str, Any] = {
        "seq": {"type": "integer", "minimum": 0, "maximum": 255,
                "description": "frame sequence number (u8, wraps)"},
    }
    required = ["seq"]
    if time_field(spec) is not None:
        props["t_board_us"] = {"type": "integer",
                               "description": "unit: us; board time of the sample, unwrapped "
                                              "to 64 bits"}
        required.append("t_board_us")
    for f in spec.fields:
        if f.is_tail:
            props[f.name] = {"type": "string", "description": _describe("", f.doc)}
            required.append(f.name)
            continue
        integral = not f.is_float and f.scale == 1.0 and f.offset == 0.0
        item: dict[str, Any] = {"type": "integer" if integral else "number"}
        desc = _describe(f.unit, f.doc)
        if f.enum:
            names = ENUMS[f.enum]
            item["description"] = (f"{desc}; enum {f.enum}: "
                                   + ", ".join(f"{v}={k}" for k, v in names.items()))
        else:
            item["description"] = desc
        if f.is_array:
            props[f.name] = {"type": "array", "items": item, "minItems": f.count,
                             "maxItems": f.count, "description": item["description"]}
        else:
            props[f.name] = item
        required.append(f.name)
        if f.enum and not f.is_array:
            props[f.name + "_name"] = {"type": "string",
                                       "description": f"the {f.enum} name of {f.name}"}
            required.append(f.name + "_name")
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"rotorlink.{name}",
        "description": spec.doc,
        "type": "object",
        "properties": props,
        "required": required,
        "additionalProperties": False,
    }


def schema_bytes(name: str) -> bytes:
    return json.dumps(json_schema(name), separators=(",", ":")).encode()


@dataclass(frozen=True)
class _Conv:
    key: str
    index: int
    count: int
    scale: float
    offset: float
    is_array: bool
    is_tail: bool
    integral: bool
    enum_names: dict[int, str] | None


def _converters(spec: MessageSpec) -> tuple[_Conv, ...]:
    out = []
    for f in spec.fields:
        integral = not f.is_float and f.scale == 1.0 and f.offset == 0.0
        names = {v: k for k, v in ENUMS[f.enum].items()} if f.enum and not f.is_array else None
        out.append(_Conv(f.name, f.index, f.count, f.scale, f.offset, f.is_array, f.is_tail,
                         integral, names))
    return tuple(out)


_CONVERTERS: dict[str, tuple[_Conv, ...]] = {n: _converters(message_spec(n)) for n in MESSAGES}


def message_object(msg: tuple[Any, ...], name: str, t_board_us: int | None) -> dict[str, Any]:
    """One decoded message (a ``rotorlink.protocol.Message``) as its schema's JSON object."""
    obj: dict[str, Any] = {"seq": int(msg[0])}
    if t_board_us is not None:
        obj["t_board_us"] = t_board_us
    for c in _CONVERTERS[name]:
        if c.is_tail:
            obj[c.key] = bytes(msg[c.index]).decode("utf-8", "replace")
        elif c.is_array:
            vals = msg[c.index:c.index + c.count]
            obj[c.key] = list(vals) if c.integral else [v * c.scale + c.offset for v in vals]
        else:
            v = msg[c.index]
            obj[c.key] = v if c.integral else v * c.scale + c.offset
            if c.enum_names is not None:
                obj[c.key + "_name"] = c.enum_names.get(v, str(v))
    return obj


_WRAP = 1 << 32
_HALF = 1 << 31
#: TIMESYNC rounds the clock fit keeps (the newest).
SYNC_POINTS = 64


@dataclass(frozen=True)
class Record:
    """One decoded message ready to publish."""

    name: str
    msg: Message
    obj: dict[str, Any]
    """The message as its schema's JSON object."""
    log_ns: int
    """Host receive time of the read that completed the frame."""
    publish_ns: int
    """Board time mapped onto the host clock (the log time until the first TIMESYNC)."""


class MessageStream:
    """Link bytes in, :class:`Record` out: decodes, unwraps board time to 64 bits
    (anchored by TIMESYNC) and maps it onto the host clock with the TIMESYNC round
    trips seen so far (:func:`rotorlink.board.fit_clock`, as the Board does)."""

    def __init__(self) -> None:
        self._decoder = StreamDecoder()
        self._last_t32: int | None = None
        self._last_t64 = 0
        self._sync: list[tuple[int, int, int]] = []
        self._clock: ClockSync | None = None
        self.decode_errors = 0
        """Frames the decoder rejected (counted, never published)."""

    def _unwrap(self, t32: int) -> int:
        if self._last_t32 is None:
            t64 = t32
        else:
            delta = (t32 - self._last_t32) % _WRAP
            if delta >= _HALF:
                delta -= _WRAP
            t64 = self._last_t64 + delta
        if self._last_t32 is None or t64 > self._last_t64:
            self._last_t32, self._last_t64 = t32, t64
        return t64

    def _on_timesync(self, msg: Message, t_ns: int) -> None:
        board_us = int(msg.field("board_time_us"))
        sent = int(msg.field("host_time_ns"))
        self._last_t32, self._last_t64 = board_us % _WRAP, board_us
        if 0 < sent <= t_ns:
            self._sync.append((sent, t_ns, board_us))
            del self._sync[:-SYNC_POINTS]
            self._clock = fit_clock(self._sync)

    def feed(self, data: bytes, t_ns: int) -> Iterator[Record]:
        """The messages completed by one read from the link (host receive time ``t_ns``)."""
        for ev in self._decoder.feed(data):
            if isinstance(ev, DecodeError):
                self.decode_errors += 1
                continue
            name = ev.name
            if name == "TIMESYNC":
                self._on_timesync(ev, t_ns)
            tf = _TIME_FIELD.get(name)
            t_board = self._unwrap(int(ev[tf])) if tf is not None else None
            pub = t_ns
            if self._clock is not None and t_board is not None:
                pub = max(0, self._clock.to_host_ns(t_board))
            yield Record(name, ev, message_object(ev, name, t_board), t_ns, pub)


_TIME_FIELD: dict[str, int] = {
    n: message_spec(n).by_name[tf].index
    for n in MESSAGES if (tf := time_field(message_spec(n))) is not None
}

__all__ = ["TIME_FIELDS", "MessageStream", "Record", "json_schema", "message_object",
           "schema_bytes", "time_field"]
