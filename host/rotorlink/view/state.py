"""What the viewer knows: time series decoded from raw or MAVLink datagrams.

`ViewState.feed(datagram, t_s, source)` takes one UDP datagram as the
forwarder sends it. A datagram starting with 0xFD or 0xFE is MAVLink (2 or
1): no raw frame can start with those, since its COBS code byte is at most
0xF7 for a 246-byte frame. Anything else is decoded as our frames
(protocol/SPEC.md section 5). Both feed the same series, in SI units
(angles in degrees for display), keyed by host receive time in seconds.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from rotorlink.board import enum_name
from rotorlink.forward.attitude import Mahony
from rotorlink.protocol.codec import DecodeError, StreamDecoder

EARTH_RADIUS_M = 6378137.0
"""WGS-84 semi-major axis: local east/north from lat/lon (small areas)."""
HISTORY = 20000
"""Points kept per series."""

SERIES = (
    "roll", "pitch", "yaw", "p", "q", "r", "ax", "ay", "az", "alt_sonar", "alt_gps",
    "north", "east", "thrust", "torque", "rpm0", "rpm1", "voltage", "current",
    *(f"out{i}" for i in range(8)),
)


@dataclass
class LinkStats:
    datagrams: int = 0
    bytes: int = 0
    messages: int = 0
    lost: int = 0
    errors: int = 0
    formats: set[str] = field(default_factory=set)
    sources: set[str] = field(default_factory=set)
    first_s: float | None = None
    last_s: float | None = None

    @property
    def loss_percent(self) -> float:
        total = self.messages + self.lost
        return 100.0 * self.lost / total if total else 0.0


class ViewState:
    """Series and link statistics, thread-safe (fed by the receive thread,
    read by the renderer)."""

    def __init__(self, history: int = HISTORY) -> None:
        self.lock = threading.Lock()
        self.series: dict[str, deque[tuple[float, float]]] = {
            name: deque(maxlen=history) for name in SERIES}
        self.link = LinkStats()
        self.status: dict[str, Any] = {}
        self._raw: dict[str, StreamDecoder] = {}
        self._mav: dict[str, mavlink.MAVLink] = {}
        self._mav_seq: dict[tuple[str, int, int], int] = {}
        self._raw_gaps: dict[str, int] = {}
        self._att: dict[str, Mahony] = {}
        self._origin: tuple[float, float, float] | None = None
        self._home_alt: float | None = None
        self._rate_marks: deque[tuple[float, int]] = deque(maxlen=64)

    def _add(self, name: str, t: float, v: float) -> None:
        self.series[name].append((t, v))

    def feed(self, data: bytes, t_s: float, source: str = "") -> None:
        with self.lock:
            lk = self.link
            lk.datagrams += 1
            lk.bytes += len(data)
            lk.sources.add(source)
            if lk.first_s is None:
                lk.first_s = t_s
            lk.last_s = t_s
            if data[:1] in (b"\xfd", b"\xfe"):
                lk.formats.add("mavlink")
                self._feed_mavlink(data, t_s, source)
            else:
                lk.formats.add("raw")
                self._feed_raw(data, t_s, source)
            self._rate_marks.append((t_s, lk.messages))

    def message_rate(self) -> float:
        """Messages per second over the last marks."""
        with self.lock:
            if len(self._rate_marks) < 2:
                return 0.0
            (t0, n0), (t1, n1) = self._rate_marks[0], self._rate_marks[-1]
            return (n1 - n0) / (t1 - t0) if t1 > t0 else 0.0

    # ---------------------------------------------------------------- raw

    def _feed_raw(self, data: bytes, t: float, source: str) -> None:
        dec = self._raw.get(source)
        if dec is None:
            dec = self._raw[source] = StreamDecoder()
            self._raw_gaps[source] = 0
        for ev in dec.feed(data if data.endswith(b"\x00") else data + b"\x00"):
            if isinstance(ev, DecodeError):
                self.link.errors += 1
                continue
            self.link.messages += 1
            self._raw_message(ev, t, source)
        gaps = dec.seq_gaps
        self.link.lost += gaps - self._raw_gaps[source]
        self._raw_gaps[source] = gaps

    def _raw_message(self, m: Any, t: float, source: str) -> None:
        name = m.name
        if name == "IMU":
            a = m.scaled("accel")
            g = m.scaled("gyro")
            assert isinstance(a, tuple) and isinstance(g, tuple)
            self._imu(source, m.t_us, a, g, t)
        elif name == "IMU_BATCH":
            a = m.scaled("accel")
            g = m.scaled("gyro")
            assert isinstance(a, tuple) and isinstance(g, tuple)
            for k in range(8):
                self._imu(source, m.t0_us + k * m.dt_us, a[3 * k:3 * k + 3],
                          g[3 * k:3 * k + 3], t)
        elif name == "RANGE":
            if m.field("status") == 0:
                self._add("alt_sonar", t, float(m.scaled("distance")))
        elif name == "GPS":
            if m.field("fix_type") >= 2:
                self._position(m.lat * 1e-7, m.lon * 1e-7, m.hmsl * 1e-3, t)
        elif name == "OUTPUTS":
            for i, p in enumerate(m.pulse_us):
                self._add(f"out{i}", t, float(p))
        elif name == "LOADCELL":
            self._add("thrust", t, float(m.value[0]))
            self._add("torque", t, float(m.value[1]))
        elif name == "RPM":
            self._add("rpm0", t, float(m.rpm[0]))
            self._add("rpm1", t, float(m.rpm[1]))
        elif name == "POWER":
            self._add("voltage", t, m.voltage * 1e-3)
            self._add("current", t, m.current * 1e-2)
        elif name == "STATUS":
            self.status = {
                "armed": m.arm_state == 1,
                "failsafe": enum_name("failsafe_state", m.failsafe),
                "load_percent": m.load_permille / 10.0,
            }

    def _imu(self, source: str, t_us: int, a: tuple[float, ...], g: tuple[float, ...],
             t: float) -> None:
        att = self._att.get(source)
        if att is None:
            att = self._att[source] = Mahony()
        # board time wraps at 2^32 µs: the filter only needs differences
        last = att.t_us
        if last is not None:
            t_us = last + ((t_us - last) & 0xFFFFFFFF)
        att.update(t_us, a[0], a[1], a[2], g[0], g[1], g[2])
        roll, pitch, yaw = att.euler()
        self._add("roll", t, math.degrees(roll))
        self._add("pitch", t, math.degrees(pitch))
        self._add("yaw", t, math.degrees(yaw))
        p, q, r = att.rates(g[0], g[1], g[2])
        self._add("p", t, math.degrees(p))
        self._add("q", t, math.degrees(q))
        self._add("r", t, math.degrees(r))
        self._add("ax", t, a[0])
        self._add("ay", t, a[1])
        self._add("az", t, a[2])

    def _position(self, lat: float, lon: float, alt: float, t: float) -> None:
        if self._origin is None:
            self._origin = (lat, lon, alt)
        lat0, lon0, alt0 = self._origin
        north = math.radians(lat - lat0) * EARTH_RADIUS_M
        east = math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
        self._add("north", t, north)
        self._add("east", t, east)
        self._add("alt_gps", t, alt - alt0)

    # ------------------------------------------------------------ mavlink

    def _feed_mavlink(self, data: bytes, t: float, source: str) -> None:
        mav = self._mav.get(source)
        if mav is None:
            mav = self._mav[source] = mavlink.MAVLink(None)
            mav.robust_parsing = True
        try:
            msgs = mav.parse_buffer(data) or []
        except mavlink.MAVError:
            self.link.errors += 1
            return
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA":
                self.link.errors += 1
                continue
            self.link.messages += 1
            key = (source, m.get_srcSystem(), m.get_srcComponent())
            seq = m.get_seq()
            expected = self._mav_seq.get(key)
            if expected is not None:
                self.link.lost += (seq - expected) & 0xFF
            self._mav_seq[key] = (seq + 1) & 0xFF
            self._mav_message(kind, m, t)

    def _mav_message(self, kind: str, m: Any, t: float) -> None:
        if kind == "ATTITUDE":
            for name, v in (("roll", m.roll), ("pitch", m.pitch), ("yaw", m.yaw),
                            ("p", m.rollspeed), ("q", m.pitchspeed), ("r", m.yawspeed)):
                self._add(name, t, math.degrees(v))
        elif kind == "SCALED_IMU":
            k = 9.80665e-3
            self._add("ax", t, m.xacc * k)
            self._add("ay", t, m.yacc * k)
            self._add("az", t, m.zacc * k)
        elif kind == "HIGHRES_IMU":
            self._add("ax", t, m.xacc)
            self._add("ay", t, m.yacc)
            self._add("az", t, m.zacc)
        elif kind == "DISTANCE_SENSOR":
            if m.min_distance <= m.current_distance <= m.max_distance:
                self._add("alt_sonar", t, m.current_distance / 100.0)
        elif kind == "GLOBAL_POSITION_INT":
            self._position(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, t)
        elif kind == "SERVO_OUTPUT_RAW":
            for i in range(8):
                self._add(f"out{i}", t, float(getattr(m, f"servo{i + 1}_raw")))
        elif kind == "NAMED_VALUE_FLOAT":
            name = m.name.rstrip("\x00") if isinstance(m.name, str) else m.name.decode()
            if name in ("thrust", "torque", "rpm0", "rpm1"):
                self._add(name, t, float(m.value))
        elif kind == "SYS_STATUS":
            if m.voltage_battery != 0xFFFF:
                self._add("voltage", t, m.voltage_battery * 1e-3)
            if m.current_battery >= 0:
                self._add("current", t, m.current_battery * 1e-2)
            self.status["load_percent"] = m.load / 10.0
        elif kind == "HEARTBEAT":
            self.status["armed"] = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.status["failsafe"] = "FAILSAFE" if m.system_status == \
                mavlink.MAV_STATE_CRITICAL else "NONE"

    def snapshot(self) -> tuple[dict[str, list[tuple[float, float]]], LinkStats, dict[str, Any]]:
        with self.lock:
            return ({k: list(v) for k, v in self.series.items()},
                    LinkStats(**{**self.link.__dict__,
                                 "formats": set(self.link.formats),
                                 "sources": set(self.link.sources)}),
                    dict(self.status))
