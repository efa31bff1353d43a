"""The message catalogue as typed specs, read from the generated ``_catalogue.py``.

Everything the codecs need about a message (its struct layouts, numpy dtype,
value ranges, scaling) is derived here once, from the data that
``protocol/gen.py`` generates from ``protocol/catalogue.toml``.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from rotorlink.protocol._catalogue import CATALOGUE, CATALOGUE_HASH, PROTOCOL_VERSION
from rotorlink.protocol.errors import UnknownMessageError

__all__ = [
    "CATALOGUE_HASH",
    "ENUMS",
    "MAX_PAYLOAD",
    "MESSAGES",
    "MESSAGES_BY_ID",
    "PROTOCOL_VERSION",
    "FieldSpec",
    "MessageSpec",
    "message_spec",
]

MAX_PAYLOAD: int = int(CATALOGUE["protocol"]["max_payload"])

_STRUCT_CHAR = {"u8": "B", "i8": "b", "u16": "H", "i16": "h", "u32": "I", "i32": "i",
                "u64": "Q", "i64": "q", "f32": "f"}
_SIZES = {"u8": 1, "i8": 1, "u16": 2, "i16": 2, "u32": 4, "i32": 4, "u64": 8, "i64": 8,
          "f32": 4}
_NP = {"u8": "u1", "i8": "i1", "u16": "<u2", "i16": "<i2", "u32": "<u4", "i32": "<i4",
       "u64": "<u8", "i64": "<i8", "f32": "<f4"}
_ARRAY = re.compile(r"^(u8|i8|u16|i16|u32|i32|u64|i64|f32)\[(\d+)\]$")
_TAIL = re.compile(r"^bytes\[<=(\d+)\]$")

#: Attribute names a message class keeps for itself; a field with one of these
#: names is exposed as an attribute with a trailing underscore (``ACK.seq_``).
RESERVED_ATTRS = frozenset({"name", "msg_id", "seq", "spec", "to_dict", "scaled", "field",
                            "fields", "create", "count", "index"})


@dataclass(frozen=True)
class FieldSpec:
    """One field of a message."""

    name: str
    type: str
    scalar: str          # u8 .. f32 (u8 for a bytes tail)
    count: int           # 1 for a scalar, N for an array, the maximum length for a tail
    is_array: bool
    is_tail: bool
    scale: float
    offset: float
    unit: str
    enum: str | None
    doc: str
    attr: str            # attribute name on the message class
    index: int           # position of its first value in the message tuple
    lo: int | float      # value range of one element: exact ints, or -/+ f32 max
    hi: int | float

    @property
    def is_float(self) -> bool:
        return self.scalar == "f32"

    @property
    def size(self) -> int:
        """Bytes on the wire (the maximum for a tail)."""
        return _SIZES[self.scalar] * self.count


@dataclass(frozen=True)
class MessageSpec:
    """One catalogue message, with its derived wire layouts."""

    name: str
    msg_id: int
    direction: str
    reply: str | None
    rate_hz: float | None
    doc: str
    fields: tuple[FieldSpec, ...]
    fixed_size: int      # payload bytes without the tail
    max_tail: int        # 0 when the message has no bytes tail
    payload_struct: struct.Struct = field(repr=False)  # fixed part of the payload
    frame_struct: struct.Struct = field(repr=False)    # seq, id, fixed part, (CRC skipped)
    by_name: Mapping[str, FieldSpec] = field(repr=False)

    @property
    def has_tail(self) -> bool:
        return self.max_tail > 0 or any(f.is_tail for f in self.fields)

    @property
    def tail(self) -> FieldSpec | None:
        return self.fields[-1] if self.fields and self.fields[-1].is_tail else None

    @property
    def frame_size(self) -> int:
        """Unencoded frame bytes (seq, id, payload, CRC) without a tail."""
        return self.fixed_size + 6

    def payload_dtype(self) -> np.dtype[Any]:
        """numpy dtype of the fixed part of the payload, packed little-endian."""
        items: list[tuple[str, str] | tuple[str, str, tuple[int]]] = []
        for f in self.fields:
            if f.is_tail:
                continue
            if f.is_array:
                items.append((f.name, _NP[f.scalar], (f.count,)))
            else:
                items.append((f.name, _NP[f.scalar]))
        return np.dtype(items)


def _int_range(scalar: str) -> tuple[int, int]:
    bits = _SIZES[scalar] * 8
    if scalar.startswith("u"):
        return 0, (1 << bits) - 1
    return -(1 << (bits - 1)), (1 << (bits - 1)) - 1


_F32_MAX = float(np.finfo(np.float32).max)


def _build(raw: dict[str, Any]) -> MessageSpec:
    fields: list[FieldSpec] = []
    fmt = ""
    index = 2                     # the message tuple starts with seq, id
    fixed = 0
    max_tail = 0
    for fd in raw["fields"]:
        t = fd["type"]
        m_arr = _ARRAY.match(t)
        m_tail = _TAIL.match(t)
        if t in _STRUCT_CHAR:
            scalar, count, is_array, is_tail = t, 1, False, False
        elif m_arr:
            scalar, count, is_array, is_tail = m_arr.group(1), int(m_arr.group(2)), True, False
        elif m_tail:
            scalar, count, is_array, is_tail = "u8", int(m_tail.group(1)), False, True
        else:  # gen.py validated the catalogue; this guards a hand-edited _catalogue.py
            raise UnknownMessageError(f"{raw['name']}.{fd['name']}: unknown type {t!r}")
        lo: int | float
        hi: int | float
        if scalar == "f32":
            lo, hi = -_F32_MAX, _F32_MAX
        else:
            lo, hi = _int_range(scalar)
        name = fd["name"]
        attr = name + "_" if name in RESERVED_ATTRS else name
        fields.append(FieldSpec(
            name=name, type=t, scalar=scalar, count=count, is_array=is_array, is_tail=is_tail,
            scale=float(fd.get("scale", 1.0)), offset=float(fd.get("offset", 0.0)),
            unit=str(fd.get("unit", "")), enum=fd.get("enum"), doc=str(fd.get("doc", "")),
            attr=attr, index=index, lo=lo, hi=hi))
        if is_tail:
            max_tail = count
            index += 1
        else:
            fmt += (str(count) if count > 1 else "") + _STRUCT_CHAR[scalar]
            fixed += _SIZES[scalar] * count
            index += count
    return MessageSpec(
        name=raw["name"], msg_id=int(raw["id"]), direction=raw["direction"],
        reply=raw.get("reply"), rate_hz=raw.get("rate_hz"), doc=str(raw.get("doc", "")),
        fields=tuple(fields), fixed_size=fixed, max_tail=max_tail,
        payload_struct=struct.Struct("<" + fmt),
        frame_struct=struct.Struct("<BB" + fmt + ("" if max_tail else "4x")),
        by_name=MappingProxyType({f.name: f for f in fields}))


#: Every message, by name, in catalogue order.
MESSAGES: Mapping[str, MessageSpec] = MappingProxyType(
    {m["name"]: _build(m) for m in CATALOGUE["message"]})
#: Every message, by id.
MESSAGES_BY_ID: Mapping[int, MessageSpec] = MappingProxyType(
    {s.msg_id: s for s in MESSAGES.values()})
#: Every enum: name -> {member: value} (doc strings removed).
ENUMS: Mapping[str, Mapping[str, int]] = MappingProxyType({
    name: MappingProxyType({k: int(v) for k, v in members.items() if k != "doc"})
    for name, members in CATALOGUE.get("enum", {}).items()})


def message_spec(key: str | int) -> MessageSpec:
    """The spec of a message by name or id; :class:`UnknownMessageError` if there is none."""
    try:
        return MESSAGES[key] if isinstance(key, str) else MESSAGES_BY_ID[key]
    except KeyError:
        what = repr(key) if isinstance(key, str) else f"id {key:#04x}"
        raise UnknownMessageError(
            f"no message {what} in catalogue {CATALOGUE_HASH:#010x} "
            f"(known: {', '.join(MESSAGES)})") from None
