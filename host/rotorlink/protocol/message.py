"""The base class of every typed message (the classes live in ``messages.py``)."""

from __future__ import annotations

import math
import struct
from typing import Any, ClassVar, Literal, Self, overload

from rotorlink.protocol.catalogue import FieldSpec, MessageSpec
from rotorlink.protocol.errors import (
    FieldCountError,
    FieldRangeError,
    FieldTypeError,
    MissingFieldError,
    SequenceError,
    UnexpectedFieldError,
)

__all__ = ["ArrayFieldName", "Message", "ScalarFieldName", "check_fields"]

# The catalogue's field names by shape, so that ``scaled()`` has a precise
# type for a literal name (``ax, ay, az = msg.scaled("accel")``). No name is an
# array in one message and a scalar in another; tests/typing/test_scaled_types.py
# checks both lists against the catalogue, so a new field cannot be missed.
ArrayFieldName = Literal[
    "accel", "channels", "gyro", "passthrough", "pulse_us", "raw", "rpm", "value"
]

ScalarFieldName = Literal[
    "arm_state", "armed", "battery_mv", "board_id", "board_serial", "board_time_us", "build_id",
    "capabilities", "catalogue_hash", "channel", "clamped_mask", "consumed", "count",
    "crc_errors", "current", "day", "decode_errors", "detail", "disarmed_us", "distance",
    "dt_us", "error", "failsafe", "failsafe_events", "failsafe_ms", "failsafe_us", "fix_type",
    "flags", "frames_ok", "fw_major", "fw_minor", "fw_patch", "gps_errors", "group", "h_acc",
    "height", "hmsl", "hold_ms", "host_time_ns", "hour", "image_state", "imu_errors", "itow_ms",
    "kind", "lat", "load_permille", "loadcell_errors", "lon", "loop_max_us", "magic", "mask",
    "max_us", "min_us", "minute", "mode", "month", "msg_id", "neutral_us", "num_sv", "odr_hz",
    "output_source", "outputs_clamped", "outputs_rejected", "pdop", "platform", "proto_version",
    "protocol", "pulses_per_rev", "quality", "range_errors", "rate_group", "rate_hz",
    "rc_errors", "required_sensors", "reset_cause", "rx_overruns", "s_acc", "samples", "scale",
    "second", "sensors_healthy", "sensors_present", "seq", "seq_gaps", "session_open",
    "severity", "signal", "source", "stale", "status", "t0_us", "t_us", "takeover",
    "takeover_channel", "takeover_threshold_us", "temp", "tx_dropped", "uptime_ms", "v_acc",
    "valid", "vel_d", "vel_e", "vel_n", "voltage", "year"
]

_F32 = struct.Struct("<f")


class Message(tuple[Any, ...]):
    """One decoded (or to-be-encoded) message: immutable, compact, fast to build.

    A message is a tuple ``(seq, msg_id, v0, v1, ...)`` holding the raw values in
    wire order (arrays flattened, a bytes tail as one ``bytes``); use the typed
    attributes, :meth:`to_dict`, :meth:`field` and :meth:`scaled`, not the
    positions. ``.seq`` is the frame's sequence number, ``.name`` and
    ``.msg_id`` the message's catalogue name and id.
    """

    # No __new__ or __init__ on purpose: ``cls(values)`` is the fastest way to build one.
    __slots__ = ()
    name: ClassVar[str] = ""
    msg_id: ClassVar[int] = -1
    spec: ClassVar[MessageSpec]

    @property
    def seq(self) -> int:
        """The frame's sequence number (0..255)."""
        return int(self[0])

    @classmethod
    def create(cls, seq: int = 0, /, **fields: Any) -> Self:
        """Build a message from raw field values, checked as :class:`Encoder` checks them."""
        if not isinstance(seq, int) or not 0 <= seq <= 255:
            raise SequenceError(f"{cls.name}: seq {seq!r} is not an integer in 0..255")
        values = check_fields(cls.spec, fields)
        return cls((seq, cls.msg_id, *values))

    def field(self, name: str) -> Any:
        """The raw value of a field by its catalogue name (a tuple for an array)."""
        f = self.spec.by_name.get(name)
        if f is None:
            raise UnexpectedFieldError(self.name, name, "no such field (has: "
                                       + ", ".join(self.spec.by_name) + ")")
        return self[f.index:f.index + f.count] if f.is_array else self[f.index]

    def to_dict(self) -> dict[str, Any]:
        """Raw field values by catalogue name (arrays as tuples, a tail as bytes)."""
        return {f.name: (self[f.index:f.index + f.count] if f.is_array else self[f.index])
                for f in self.spec.fields}

    @overload
    def scaled(self, name: ArrayFieldName) -> tuple[float, ...]: ...
    @overload
    def scaled(self, name: ScalarFieldName) -> float: ...
    @overload
    def scaled(self, name: str) -> float | tuple[float, ...]: ...

    def scaled(self, name: str) -> float | tuple[float, ...]:
        """A field's engineering value, ``raw * scale + offset`` in its unit: a
        float, or a tuple of floats for an array field (``accel``, ``gyro``,
        ...). With a literal name the type checker knows which; with a name
        known only at run time it is the union."""
        f = self.spec.by_name.get(name)
        if f is None or f.is_tail:
            why = "a bytes tail has no engineering value" if f else "no such field"
            raise UnexpectedFieldError(self.name, name, why)
        s, o = f.scale, f.offset
        if f.is_array:
            return tuple(v * s + o for v in self[f.index:f.index + f.count])
        return float(self[f.index] * s + o)

    def __repr__(self) -> str:
        body = ", ".join(f"{k}={v!r}" for k, v in self.to_dict().items())
        return f"{self.name}(seq={self[0]}{', ' if body else ''}{body})"

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (tuple(self),))


def _check_scalar(msg: str, f: FieldSpec, label: str, v: Any) -> Any:
    if f.is_float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise FieldTypeError(msg, label, f"{v!r} is not a number (f32)")
        v = float(v)
        if math.isfinite(v) and not f.lo <= v <= f.hi:
            raise FieldRangeError(msg, label, f"{v!r} is too large for f32")
        return _F32.unpack(_F32.pack(v))[0]
    if isinstance(v, bool) or not isinstance(v, int):
        raise FieldTypeError(msg, label, f"{v!r} is not an integer ({f.scalar})")
    if not f.lo <= v <= f.hi:
        raise FieldRangeError(msg, label,
                              f"{v} out of range for {f.scalar} ({int(f.lo)}..{int(f.hi)})")
    return v


def check_fields(spec: MessageSpec, fields: dict[str, Any]) -> list[Any]:
    """Check raw field values against the spec; return them flattened in wire order."""
    msg = spec.name
    if len(fields) != len(spec.fields) or any(k not in spec.by_name for k in fields):
        for k in fields:
            if k not in spec.by_name:
                raise UnexpectedFieldError(
                    msg, k, "no such field (has: " + (", ".join(spec.by_name) or "none") + ")")
        for f in spec.fields:
            if f.name not in fields:
                raise MissingFieldError(msg, f.name, f"missing value ({f.type})")
    out: list[Any] = []
    for f in spec.fields:
        v = fields[f.name]
        if f.is_tail:
            if isinstance(v, str) or not isinstance(v, bytes | bytearray | memoryview):
                raise FieldTypeError(msg, f.name, f"{type(v).__name__} is not bytes")
            v = bytes(v)
            if len(v) > f.count:
                raise FieldRangeError(msg, f.name, f"{len(v)} bytes, at most {f.count} allowed")
            out.append(v)
        elif f.is_array:
            if (isinstance(v, str | bytes) and f.scalar != "u8") or not hasattr(v, "__len__"):
                raise FieldTypeError(msg, f.name, f"{v!r} is not a sequence of {f.count} values")
            vals = list(v)
            if len(vals) != f.count:
                raise FieldCountError(msg, f.name, f"{len(vals)} values, {f.count} expected")
            out.extend(_check_scalar(msg, f, f"{f.name}[{i}]", x) for i, x in enumerate(vals))
        else:
            out.append(_check_scalar(msg, f, f.name, v))
    return out
