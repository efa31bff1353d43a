"""Board telemetry as MAVLink 2 (pymavlink's `common` dialect).

`MavlinkTranslator.translate(sample)` turns one board message into the
MAVLink messages it feeds, each packed once (`(name, bytes)` pairs), so
the forwarder sends the same bytes to every destination:

| board message | MAVLink |
|---|---|
| STATUS (+ POWER) | SYS_STATUS; its state feeds HEARTBEAT |
| (a 1 Hz timer) | HEARTBEAT (MAV_TYPE_COAXIAL): `heartbeat()` |
| IMU, IMU_BATCH | SCALED_IMU or HIGHRES_IMU, ATTITUDE (Mahony estimate) |
| GPS | GPS_RAW_INT, GLOBAL_POSITION_INT |
| RANGE | DISTANCE_SENSOR (ultrasound, facing down) |
| OUTPUTS | SERVO_OUTPUT_RAW |
| RC_INPUT | RC_CHANNELS |
| LOADCELL, RPM | NAMED_VALUE_FLOAT thrust, torque, rpm0, rpm1 |
| TEXT | STATUSTEXT |

Units follow the MAVLink message definitions (common.xml): mG and
mrad/s for SCALED_IMU, cdegC, mV, cA, cm, cm/s, cdeg, degE7, mm.

Every message, COMMAND_ACK included (`command_ack()`), is packed on one
`MAVLink` object, so the sequence number a ground station sees has no gaps.
Every message is packed by `FastPack` from pymavlink's own definition of it
(the same bytes as pymavlink's `*_encode(...).pack()`, which the tests
compare for every message type, at a fraction of its cost: no message
object per message; a read's slowest translation is what its IMU sample
waits for before the read's datagram leaves).
With a `signing_key`, every message is signed (MAVLink 2 signing, link id
0, timestamps that never go backwards and never lag this PC's clock): a
ground station that set up signing drops unsigned messages.

GPS_RAW_INT.eph is HDOP x 100 by its definition. The board's GPS message has
one dilution field, `pdop`: PDOP from a u-blox NAV-PVT (which carries no
HDOP), HDOP from the NMEA fallback (GGA carries no PDOP). So eph is that
value for NMEA solutions and UINT16_MAX ("unknown", as common.xml says) for
UBX ones; PDOP is never passed off as HDOP (PDOP >= HDOP, often by 1.5x).
The horizontal accuracy itself is in h_acc (mm) for UBX solutions.
"""

from __future__ import annotations

import hashlib
import math
import re
import struct
from collections.abc import Callable
from typing import Any

from fastcrc import crc16
from pymavlink.dialects.v20 import common as mavlink

from rotorlink.board import Sample
from rotorlink.forward import attitude as _attitude
from rotorlink.forward.attitude import Mahony
from rotorlink.forward.auth import mavlink_now
from rotorlink.protocol.catalogue import ENUMS, message_spec

G = 9.80665
UINT16_MAX = 0xFFFF
HEARTBEAT_PERIOD_NS = 1_000_000_000
"""MAVLink microservice "Heartbeat": 1 Hz."""

SONAR_MIN_CM = 20
SONAR_MAX_CM = 765
"""MaxBotix MB1240 range, 20 to 765 cm (MB1240 datasheet, "Range")."""

_IMU = message_spec("IMU")
_ACC_SCALE = _IMU.by_name["accel"].scale
_GYRO_SCALE = _IMU.by_name["gyro"].scale
_TEMP_SCALE = _IMU.by_name["temp"].scale
_TEMP_OFFSET = _IMU.by_name["temp"].offset
_ACC_MG = _ACC_SCALE / G * 1000.0
_GYRO_MRAD = _GYRO_SCALE * 1000.0

_SENSOR = ENUMS["sensor_bit"]
_SENSOR_TO_MAV = {
    "IMU": mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
    "GPS": mavlink.MAV_SYS_STATUS_SENSOR_GPS,
    "RANGE": mavlink.MAV_SYS_STATUS_SENSOR_LASER_POSITION,
    "RC": mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER,
    "POWER": mavlink.MAV_SYS_STATUS_SENSOR_BATTERY,
    "RPM": mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS,
}
_FIX = ENUMS["fix_type"]
_FIX_TO_MAV = {
    _FIX["NO_FIX"]: mavlink.GPS_FIX_TYPE_NO_FIX,
    _FIX["DEAD_RECKONING"]: mavlink.GPS_FIX_TYPE_NO_FIX,
    _FIX["FIX_2D"]: mavlink.GPS_FIX_TYPE_2D_FIX,
    _FIX["FIX_3D"]: mavlink.GPS_FIX_TYPE_3D_FIX,
    _FIX["GNSS_DR"]: mavlink.GPS_FIX_TYPE_3D_FIX,
    _FIX["TIME_ONLY"]: mavlink.GPS_FIX_TYPE_NO_FIX,
}
_RANGE_OK = ENUMS["range_status"]["OK"]
_RC_NONE = ENUMS["rc_signal"]["NONE"]
_ARMED = ENUMS["arm_state"]["ARMED"]
_FAILSAFE_NONE = ENUMS["failsafe_state"]["NONE"]
_GPS_NMEA = ENUMS["gps_source"]["NMEA"]
_SIGN_HEAD = struct.Struct("<BQ")
_ZERO8 = (0,) * 8
MAVLINK_VERSION = 3
"""HEARTBEAT.mavlink_version: 3 (MAVLink 1.0 and later, as pymavlink writes)."""

IMU_FORMATS = ("SCALED_IMU", "HIGHRES_IMU")
HIGHRES_FIELDS = 0b111111 | 0x1000
"""HIGHRES_IMU.fields_updated: accelerometer and gyro axes, temperature
(HIGHRES_IMU_UPDATED_XACC..ZGYRO, _TEMPERATURE)."""
STREAMS = (
    "HEARTBEAT", "SYS_STATUS", "SCALED_IMU", "HIGHRES_IMU", "ATTITUDE", "GPS_RAW_INT",
    "GLOBAL_POSITION_INT", "DISTANCE_SENSOR", "SERVO_OUTPUT_RAW", "RC_CHANNELS",
    "NAMED_VALUE_FLOAT", "STATUSTEXT",
)
"""The MAVLink messages the forwarder emits (names for rate limits)."""


def _sensor_mask(bits: int) -> int:
    """SYS_STATUS's MAV_SYS_STATUS_SENSOR bits of the board's sensor bits
    (memoised: a board's sensor bits take a few values over a run)."""
    mask = _MASKS.get(bits)
    if mask is None:
        mask = 0
        for name, mav in _SENSOR_TO_MAV.items():
            if bits >> _SENSOR[name] & 1:
                mask |= mav
        if len(_MASKS) < 4096:
            _MASKS[bits] = mask
    return mask


_MASKS: dict[int, int] = {}


def _clamp16(v: float) -> int:
    i = round(v)
    return -32768 if i < -32768 else 32767 if i > 32767 else i


Packed = list[tuple[str, bytes]]

_IMU_KIND = {"SCALED_IMU": 1, "HIGHRES_IMU": 2}
"""The message codes of _fastmav.imu (0: no IMU message)."""
_FAST_FORMATS = {
    mavlink.MAVLink_scaled_imu_message: "<Ihhhhhhhhhh",
    mavlink.MAVLink_highres_imu_message: "<Q13fHB",
    mavlink.MAVLink_attitude_message: "<I6f",
}
"""The payload layouts _fastmav.c writes: its path is taken only if
pymavlink's definitions are these."""


def _expand(fmt: str) -> str:
    """A struct format with its repeat counts written out ("<I2f" -> "<Iff")."""
    return re.sub(r"(\d+)(\D)", lambda m: m[2] * int(m[1]), fmt)


def _load_fast_imu() -> Callable[..., tuple[bytes | None, bytes | None, int, int]] | None:
    """The C IMU path (_fastmav.imu), set up from pymavlink's definitions, or
    None (not built, or a pymavlink whose layouts it does not know)."""
    if Mahony is _attitude.PyMahony:
        return None
    try:
        from rotorlink.forward import _fastmav
    except ImportError:
        return None
    if any(_expand(cls.unpacker.format) != _expand(fmt) for cls, fmt in _FAST_FORMATS.items()):
        return None
    scaled, highres, att = ((cls.id, cls.crc_extra) for cls in _FAST_FORMATS)
    _fastmav.setup(
        scaled, highres, att,
        (_ACC_MG, _GYRO_MRAD, _ACC_SCALE, _GYRO_SCALE, _TEMP_SCALE, _TEMP_OFFSET),
        HIGHRES_FIELDS)
    imu: Callable[..., tuple[bytes | None, bytes | None, int, int]] = _fastmav.imu
    return imu


_FAST_IMU = _load_fast_imu()


class FastPack:
    """MAVLink 2 packing of one message type from pymavlink's own definition
    of it (id, CRC_EXTRA, wire order and format, arrays flattened), without
    building a message object: the same bytes pymavlink's `pack()` writes
    (the tests compare them), in a third of the time or less. Header,
    payload with trailing zeros stripped, CRC-16/MCRF4XX (MAVLink's X.25)
    over everything after the magic byte plus CRC_EXTRA."""

    __slots__ = ("_crc_extra", "_id3", "_mav", "_payload", "fields")

    def __init__(self, cls: type[mavlink.MAVLink_message], mav: mavlink.MAVLink) -> None:
        self.fields: list[str] = list(cls.ordered_fieldnames)
        self._payload: struct.Struct = cls.unpacker  # arrays flattened (e.g. "4f", "10s")
        mid = cls.id
        self._id3 = bytes((mid & 0xFF, mid >> 8 & 0xFF, mid >> 16 & 0xFF))
        self._crc_extra = bytes((cls.crc_extra,))
        self._mav = mav

    def pack(self, *wire_values: Any) -> bytes:
        """Values in pymavlink's wire order (`ordered_fieldnames`, an array's
        elements in place, a char array as bytes); signed as
        pymavlink signs when the MAVLink object's signing is on."""
        payload = self._payload.pack(*wire_values).rstrip(b"\x00") or b"\x00"
        mav = self._mav
        sg = mav.signing
        signed = sg.sign_outgoing
        body = bytes((len(payload), 1 if signed else 0, 0, mav.seq, mav.srcSystem,
                      mav.srcComponent)) + self._id3 + payload
        mav.seq = (mav.seq + 1) & 0xFF
        crc = crc16.mcrf4xx(body + self._crc_extra)
        frame = b"\xfd" + body + _CRC.pack(crc)
        if not signed:
            return frame
        # pymavlink's sign_packet: link id and 48-bit timestamp, then the
        # first 6 bytes of SHA-256(key + everything before the signature)
        frame += _SIGN_HEAD.pack(sg.link_id, sg.timestamp)[:7]
        sg.timestamp += 1
        return frame + hashlib.sha256(sg.secret_key + frame).digest()[:6]


_CRC = struct.Struct("<H")


class MavlinkTranslator:
    """Board samples in, packed MAVLink 2 messages out (see module docstring).

    `want(name) -> bool` is asked before a message is built, so a stream no
    destination takes right now costs nothing (the attitude filter still runs
    on every IMU sample)."""

    def __init__(self, system_id: int = 1, component_id: int = mavlink.MAV_COMP_ID_AUTOPILOT1,
                 imu: str = "SCALED_IMU", signing_key: bytes | None = None) -> None:
        if imu not in IMU_FORMATS:
            raise ValueError(f"imu must be one of {IMU_FORMATS}, got {imu!r}")
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        if signing_key is not None:
            sg = self.mav.signing
            sg.secret_key = signing_key
            sg.sign_outgoing = True
            sg.link_id = 0
            sg.timestamp = mavlink_now()
        self.imu = imu
        self.attitude = Mahony()
        self._fast_imu = _FAST_IMU if signing_key is None else None
        """The C IMU path (unsigned output only), or None: the Python one."""
        self._imu_kind = _IMU_KIND[imu]
        self._battery: tuple[int, int] | None = None
        self._state: tuple[int, int, int] | None = None
        """From the latest STATUS: HEARTBEAT's base_mode, custom_mode, system_status."""
        self._home_hmsl_mm: int | None = None
        self._yaw_cdeg = UINT16_MAX
        self._now_ns = 0
        mav = self.mav
        self._fast_scaled = FastPack(mavlink.MAVLink_scaled_imu_message, mav).pack
        self._fast_highres = FastPack(mavlink.MAVLink_highres_imu_message, mav).pack
        self._fast_attitude = FastPack(mavlink.MAVLink_attitude_message, mav).pack
        self._fast_heartbeat = FastPack(mavlink.MAVLink_heartbeat_message, mav).pack
        self._fast_sys_status = FastPack(mavlink.MAVLink_sys_status_message, mav).pack
        self._fast_gps_raw = FastPack(mavlink.MAVLink_gps_raw_int_message, mav).pack
        self._fast_global_pos = FastPack(mavlink.MAVLink_global_position_int_message, mav).pack
        self._fast_distance = FastPack(mavlink.MAVLink_distance_sensor_message, mav).pack
        self._fast_servo = FastPack(mavlink.MAVLink_servo_output_raw_message, mav).pack
        self._fast_rc = FastPack(mavlink.MAVLink_rc_channels_message, mav).pack
        self._fast_named = FastPack(mavlink.MAVLink_named_value_float_message, mav).pack
        self._fast_statustext = FastPack(mavlink.MAVLink_statustext_message, mav).pack
        self._fast_command_ack = FastPack(mavlink.MAVLink_command_ack_message, mav).pack
        self._handlers: dict[str, Callable[[Sample, Callable[[str], bool], Packed], None]] = {
            "STATUS": self._status,
            "POWER": self._power,
            "IMU": self._imu,
            "IMU_BATCH": self._imu_batch,
            "GPS": self._gps,
            "RANGE": self._range,
            "OUTPUTS": self._outputs,
            "RC_INPUT": self._rc,
            "LOADCELL": self._loadcell,
            "RPM": self._rpm,
            "TEXT": self._text,
        }

    def reset(self) -> None:
        """The board reset: its clock and the estimate start again."""
        self.attitude.reset()
        self._home_hmsl_mm = None

    def begin(self) -> None:
        """Before a batch: a signing timestamp never lags this PC's clock (a
        receiver accepts a new link only within a minute of its own clock)."""
        sg = self.mav.signing
        if sg.sign_outgoing:
            now = mavlink_now()
            if now > sg.timestamp:
                sg.timestamp = now

    def translate(self, sample: Sample, want: Callable[[str], bool], now_ns: int) -> Packed:
        out: Packed = []
        self.translate_into(sample, want, now_ns, out)
        return out

    def translate_into(self, sample: Sample, want: Callable[[str], bool], now_ns: int,
                       out: Packed) -> None:
        """`translate`, appending to `out` (one list for a whole batch)."""
        handler = self._handlers.get(sample.msg.name)
        if handler is not None:
            self._now_ns = now_ns
            handler(sample, want, out)

    def heartbeat(self) -> bytes:
        """One HEARTBEAT (the forwarder sends it at 1 Hz from a timer) with the
        state of the latest STATUS; MAV_STATE_BOOT before the first one."""
        self.begin()
        if self._state is None:
            base, custom, state = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, \
                mavlink.MAV_STATE_BOOT
        else:
            base, custom, state = self._state
        # wire order: custom_mode, type, autopilot, base_mode, system_status, mavlink_version
        return self._fast_heartbeat(custom, mavlink.MAV_TYPE_COAXIAL,
                                    mavlink.MAV_AUTOPILOT_GENERIC, base, state, MAVLINK_VERSION)

    def command_ack(self, command: int, result: int, target_system: int,
                    target_component: int) -> bytes:
        """A COMMAND_ACK addressed to the command's sender, on the shared sequence."""
        self.begin()
        # wire order: command, result, progress, result_param2, target_system, target_component
        return self._fast_command_ack(command, result, 0, 0, target_system, target_component)

    @staticmethod
    def _ms(sample: Sample) -> int:
        t = sample.t_board_us or 0
        return (t // 1000) & 0xFFFFFFFF

    # -------------------------------------------------------------- handlers

    def _status(self, s: Sample, want: Callable[[str], bool], out: Packed) -> None:
        m: Any = s.msg
        armed = m.arm_state == _ARMED
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if m.failsafe != _FAILSAFE_NONE:
            state = mavlink.MAV_STATE_CRITICAL
        else:
            state = mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY
        self._state = (base, m.output_source, state)
        if want("SYS_STATUS"):
            present = _sensor_mask(m.sensors_present)
            healthy = _sensor_mask(m.sensors_healthy)
            if self._battery is not None:
                mv, ca = self._battery
            else:
                mv, ca = m.battery_mv or UINT16_MAX, -1
            errors = (m.crc_errors + m.decode_errors) & 0xFFFF
            # wire order: sensors present, enabled, health, load, voltage, current,
            # drop_rate_comm, errors_comm, errors_count1..4, battery_remaining (-1:
            # unknown), the three extended sensor masks
            out.append(("SYS_STATUS", self._fast_sys_status(
                present, present, healthy, min(m.load_permille, 1000), mv, ca,
                0, errors, m.imu_errors, m.gps_errors,
                m.range_errors, m.rc_errors, -1, 0, 0, 0)))

    def _power(self, s: Sample, want: Callable[[str], bool], out: Packed) -> None:
        m: Any = s.msg
        cur = m.current  # 0.01 A: the cA SYS_STATUS wants
        self._battery = (min(m.voltage, UINT16_MAX - 1), cur)

    def _imu(self, s: Sample, want: Callable[[str], bool], out: Packed) -> None:
        m: Any = s.msg
        ax, ay, az = m.accel
        gx, gy, gz = m.gyro
        self._imu_one(self._ms(s), s.t_board_us or 0, ax, ay, az, gx, gy, gz, m.temp, want, out)

    def _imu_batch(self, s: Sample, want: Callable[[str], bool], out: Packed) -> None:
        m: Any = s.msg
        t0 = s.t_board_us or 0
        dt = m.dt_us
        acc, gyr = m.accel, m.gyro
        for k in range(8):
            t = t0 + k * dt
            i = 3 * k
            self._imu_one((t // 1000) & 0xFFFFFFFF, t, acc[i], acc[i + 1], acc[i + 2],
                          gyr[i], gyr[i + 1], gyr[i + 2], m.temp, want, out)

    def _imu_one(self, t_ms: int, t_us: int, ax: int, ay: int, az: int, gx: int, gy: int,
                 gz: int, temp: int, want: Callable[[str], bool], out: Packed) -> None:
        imu = self.imu
        fast = self._fast_imu
        if fast is not None:
            # the same messages, bytes and filter state as the code below (tests compare)
            mav = self.mav
            fi, fa, yaw, mav.seq = fast(
                self.attitude, self._imu_kind if want(imu) else 0, want("ATTITUDE"), mav.seq,
                mav.srcSystem, mav.srcComponent, t_ms, t_us, ax, ay, az, gx, gy, gz, temp)
            if fi is not None:
                out.append((imu, fi))
            if fa is not None:
                self._yaw_cdeg = yaw
                out.append(("ATTITUDE", fa))
            return
        if want(imu):
            if imu == "SCALED_IMU":
                out.append((imu, self._fast_scaled(
                    t_ms, _clamp16(ax * _ACC_MG), _clamp16(ay * _ACC_MG), _clamp16(az * _ACC_MG),
                    _clamp16(gx * _GYRO_MRAD), _clamp16(gy * _GYRO_MRAD),
                    _clamp16(gz * _GYRO_MRAD), 0, 0, 0,
                    _clamp16((temp * _TEMP_SCALE + _TEMP_OFFSET) * 100.0))))
            else:
                # wire order: time_usec, 13 floats, fields_updated, id
                out.append((imu, self._fast_highres(
                    t_us, ax * _ACC_SCALE, ay * _ACC_SCALE, az * _ACC_SCALE,
                    gx * _GYRO_SCALE, gy * _GYRO_SCALE, gz * _GYRO_SCALE, 0.0, 0.0, 0.0,
                    0.0, 0.0, 0.0, temp * _TEMP_SCALE + _TEMP_OFFSET, HIGHRES_FIELDS, 0)))
        att = self.attitude
        fgx, fgy, fgz = gx * _GYRO_SCALE, gy * _GYRO_SCALE, gz * _GYRO_SCALE
        att.update(t_us, ax * _ACC_SCALE, ay * _ACC_SCALE, az * _ACC_SCALE, fgx, fgy, fgz)
        if want("ATTITUDE"):
            roll, pitch, yaw = att.euler()
            p, q, r = att.rates(fgx, fgy, fgz)
            self._yaw_cdeg = int(math.degrees(yaw) * 100.0) % 36000
            out.append(("ATTITUDE", self._fast_attitude(t_ms, roll, pitch, yaw, p, q, r)))

    def _gps(self, s: Sample, want: Callable[[str], bool], out: Packed) -> None:
        m: Any = s.msg
        fix = _FIX_TO_MAV.get(m.fix_type, mavlink.GPS_FIX_TYPE_NO_FIX)
        vn, ve, vd = m.vel_n, m.vel_e, m.vel_d
        speed_mm = math.hypot(vn, ve)
        cog = int(math.degrees(math.atan2(ve, vn)) * 100.0) % 36000 if speed_mm > 0 else UINT16_MAX
        if want("GPS_RAW_INT"):
            # eph is HDOP: the NMEA fallback's `pdop` holds HDOP, NAV-PVT's is PDOP
            # (unknown HDOP: UINT16_MAX); see the module docstring
            eph = min(m.pdop, UINT16_MAX - 1) if m.source == _GPS_NMEA else UINT16_MAX
            # wire order: time_usec, lat, lon, alt, eph, epv, vel, cog, fix_type,
            # satellites_visible, alt_ellipsoid, h_acc, v_acc, vel_acc, hdg_acc, yaw
            out.append(("GPS_RAW_INT", self._fast_gps_raw(
                s.t_board_us or 0, m.lat, m.lon, m.hmsl, eph, UINT16_MAX,
                min(int(speed_mm / 10.0), UINT16_MAX - 1), cog, fix, m.num_sv,
                m.height, min(m.h_acc, 0xFFFFFFFF), m.v_acc, m.s_acc, 0, 0)))
        if fix >= mavlink.GPS_FIX_TYPE_3D_FIX and self._home_hmsl_mm is None:
            self._home_hmsl_mm = m.hmsl
        if want("GLOBAL_POSITION_INT"):
            rel = m.hmsl - self._home_hmsl_mm if self._home_hmsl_mm is not None else 0
            out.append(("GLOBAL_POSITION_INT", self._fast_global_pos(  # wire = declared order
                self._ms(s), m.lat, m.lon, m.hmsl, rel, _clamp16(vn / 10.0),
                _clamp16(ve / 10.0), _clamp16(vd / 10.0), self._yaw_cdeg)))

    def _range(self, s: Sample, want: Callable[[str], bool], out: Packed) -> None:
        if not want("DISTANCE_SENSOR"):
            return
        m: Any = s.msg
        if m.status == _RANGE_OK:
            cm = min(round(m.distance / 10.0), UINT16_MAX - 1)
        else:
            cm = SONAR_MAX_CM + 1  # MAVLink: max_distance + 1 means out of range
        # wire = declared order: ..., id, orientation, covariance (255: unknown),
        # horizontal_fov, vertical_fov, quaternion[4] (0: unused), signal_quality
        out.append(("DISTANCE_SENSOR", self._fast_distance(
            self._ms(s), SONAR_MIN_CM, SONAR_MAX_CM, cm,
            mavlink.MAV_DISTANCE_SENSOR_ULTRASOUND, 0, mavlink.MAV_SENSOR_ROTATION_PITCH_270,
            255, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, min(m.quality, 100))))

    def _outputs(self, s: Sample, want: Callable[[str], bool], out: Packed) -> None:
        if want("SERVO_OUTPUT_RAW"):
            m: Any = s.msg
            p = m.pulse_us
            # wire order: time_usec, servo1..8_raw, port, servo9..16_raw (unused: 0)
            out.append(("SERVO_OUTPUT_RAW", self._fast_servo(
                (s.t_board_us or 0) & 0xFFFFFFFF, *p, 0, *_ZERO8)))

    def _rc(self, s: Sample, want: Callable[[str], bool], out: Packed) -> None:
        if want("RC_CHANNELS"):
            m: Any = s.msg
            count = min(m.field("count"), 16)  # m.count is the tuple's method
            ch = [m.channels[i] if i < count else UINT16_MAX for i in range(16)]
            rssi = 0 if m.signal == _RC_NONE else 255
            # wire order: time_boot_ms, chan1..18_raw, chancount, rssi
            out.append(("RC_CHANNELS", self._fast_rc(
                self._ms(s), *ch, UINT16_MAX, UINT16_MAX, count, rssi)))

    def _loadcell(self, s: Sample, want: Callable[[str], bool], out: Packed) -> None:
        if want("NAMED_VALUE_FLOAT"):
            m: Any = s.msg
            v = m.value
            t = self._ms(s)
            enc = self._fast_named  # wire order: time_boot_ms, value, name
            out.append(("NAMED_VALUE_FLOAT", enc(t, v[0], b"thrust")))
            out.append(("NAMED_VALUE_FLOAT", enc(t, v[1], b"torque")))

    def _rpm(self, s: Sample, want: Callable[[str], bool], out: Packed) -> None:
        if want("NAMED_VALUE_FLOAT"):
            m: Any = s.msg
            r = m.rpm
            t = self._ms(s)
            enc = self._fast_named  # wire order: time_boot_ms, value, name
            out.append(("NAMED_VALUE_FLOAT", enc(t, r[0], b"rpm0")))
            out.append(("NAMED_VALUE_FLOAT", enc(t, r[1], b"rpm1")))

    def _text(self, s: Sample, want: Callable[[str], bool], out: Packed) -> None:
        if want("STATUSTEXT"):
            m: Any = s.msg
            text = bytes(m.text)[:50]
            sev = min(max(m.severity, 0), 7)  # syslog numbering, as MAV_SEVERITY
            # wire order: severity, text[50], id, chunk_seq
            out.append(("STATUSTEXT", self._fast_statustext(sev, text, 0, 0)))
