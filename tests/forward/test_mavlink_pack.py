"""The fast MAVLink 2 packer writes exactly the bytes pymavlink writes
(signed too), the translator's HEARTBEAT, COMMAND_ACK and GPS_RAW_INT.eph,
and the attitude filter's numbers."""

from __future__ import annotations

import math
import random

import pytest
from pymavlink.dialects.v20 import common as mavlink
from rotorlink.board import Sample
from rotorlink.forward.attitude import Mahony
from rotorlink.forward.mavlink import UINT16_MAX, FastPack, MavlinkTranslator
from rotorlink.protocol.catalogue import ENUMS, message_spec
from rotorlink.protocol.codec import DecodeError, decode_frame, encode_frame


def _value(rng: random.Random, ftype: str) -> float:
    if rng.random() < 0.3:
        return 0
    if ftype == "float":
        return rng.uniform(-1e4, 1e4)
    bits = int("".join(c for c in ftype if c.isdigit()))
    if ftype.startswith("uint"):
        return rng.randrange(0, 1 << bits)
    return rng.randrange(-(1 << (bits - 1)), 1 << (bits - 1))


def _pack_both(cls: type[mavlink.MAVLink_message], rng: random.Random, fp: FastPack,
               ref: mavlink.MAVLink) -> bytes:
    """One message of random values packed by FastPack and by pymavlink (on
    ``ref``, whose sequence number is then stepped as FastPack steps its own):
    the bytes must be the same; returns them."""
    vals = {f: _value(rng, t) for f, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)}
    want = cls(**vals).pack(ref)
    ref.seq = (ref.seq + 1) & 0xFF
    got = fp.pack(*(vals[f] for f in cls.ordered_fieldnames))
    assert got == want
    return got


@pytest.mark.parametrize("cls", [mavlink.MAVLink_scaled_imu_message,
                                 mavlink.MAVLink_highres_imu_message,
                                 mavlink.MAVLink_attitude_message,
                                 mavlink.MAVLink_heartbeat_message,
                                 mavlink.MAVLink_sys_status_message,
                                 mavlink.MAVLink_gps_raw_int_message,
                                 mavlink.MAVLink_servo_output_raw_message,
                                 mavlink.MAVLink_rc_channels_message,
                                 mavlink.MAVLink_command_ack_message])
def test_fast_pack_is_byte_identical(cls: type[mavlink.MAVLink_message]) -> None:
    rng = random.Random(cls.id)
    ours = mavlink.MAVLink(None, srcSystem=7, srcComponent=3)
    ref = mavlink.MAVLink(None, srcSystem=7, srcComponent=3)
    fp = FastPack(cls, ours)
    for _ in range(2000):
        got = _pack_both(cls, rng, fp, ref)
    assert ours.seq == ref.seq
    # and pymavlink reads it back
    parser = mavlink.MAVLink(None)
    msg = parser.parse_buffer(got)
    assert msg and msg[0].get_type() == cls.msgname


G = 9.80665


@pytest.mark.parametrize(("roll", "pitch"), [(0.0, 0.0), (0.3, 0.0), (0.0, -0.5), (-0.7, 0.4)])
def test_mahony_static_tilt(roll: float, pitch: float) -> None:
    # FRD specific force of a board at rest with this attitude
    a = (G * math.sin(pitch), -G * math.sin(roll) * math.cos(pitch),
         -G * math.cos(roll) * math.cos(pitch))
    m = Mahony()
    m.update(0, 0.0, 0.0, -G, 0.0, 0.0, 0.0)  # starts level, converges on the tilt
    for i in range(1, 5000):
        m.update(i * 1000, *a, 0.0, 0.0, 0.0)
    r, p, y = m.euler()
    assert abs(r - roll) < 0.01 and abs(p - pitch) < 0.01
    # yaw is unobservable from gravity: the pull onto a combined tilt leaves some
    assert abs(y) < 0.2


def test_mahony_integrates_the_gyro_and_learns_its_bias() -> None:
    m = Mahony(kp=0.0, ki=0.0)
    for i in range(1001):  # 0.5 rad/s about z for 1 s: yaw 0.5 rad
        m.update(i * 1000, 0.0, 0.0, -G, 0.0, 0.0, 0.5)
    assert abs(m.euler()[2] - 0.5) < 1e-3
    m = Mahony()
    for i in range(60_000):  # a 0.02 rad/s x bias at rest, one minute
        m.update(i * 1000, 0.0, 0.0, -G, 0.02, 0.0, 0.0)
    assert abs(m.euler()[0]) < 0.005
    assert abs(m.rates(0.02, 0.0, 0.0)[0]) < 0.3 * 0.02  # most of the bias learnt


def test_mahony_skips_gaps() -> None:
    m = Mahony()
    m.update(0, 0.0, 0.0, -G, 0.0, 0.0, 0.0)
    m.update(1_000_000, 0.0, 0.0, -G, 0.0, 0.0, 10.0)  # a 1 s gap: not integrated
    assert abs(m.euler()[2]) < 1e-9


@pytest.mark.parametrize("cls", [mavlink.MAVLink_scaled_imu_message,
                                 mavlink.MAVLink_attitude_message,
                                 mavlink.MAVLink_gps_raw_int_message,
                                 mavlink.MAVLink_rc_channels_message])
def test_fast_pack_signs_as_pymavlink_does(cls: type[mavlink.MAVLink_message]) -> None:
    key = bytes(range(32))
    rng = random.Random(7)
    ours = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    ref = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    for m in (ours, ref):
        m.signing.secret_key = key
        m.signing.sign_outgoing = True
        m.signing.link_id = 3
        m.signing.timestamp = 123_456_789
    fp = FastPack(cls, ours)
    check = mavlink.MAVLink(None)
    check.signing.secret_key = key  # a receiver that set up signing: rejects bad signatures
    for _ in range(200):
        got = _pack_both(cls, rng, fp, ref)
        (msg,) = check.parse_buffer(got) or []
        assert msg.get_type() == cls.msgname
    assert ours.signing.timestamp == ref.signing.timestamp == 123_456_789 + 200
    assert check.signing.goodsig_count == 200


def _sample(name: str, **fields: object) -> Sample:
    spec = message_spec(name)
    values = {f.name: (0,) * f.count if f.is_array else (b"" if f.is_tail else 0)
              for f in spec.fields}
    values.update(fields)
    msg = decode_frame(encode_frame(name, 0, **values))
    assert not isinstance(msg, DecodeError)
    return Sample(msg, 1_000_000, 0)


def _one(packed: list[tuple[str, bytes]], name: str) -> object:
    parser = mavlink.MAVLink(None)
    (msg,) = [m for n, b in packed if n == name for m in parser.parse_buffer(b) or []]
    return msg


def test_gps_eph_is_hdop_or_unknown() -> None:
    """GPS_RAW_INT.eph is HDOP x 100 (common.xml): the NMEA fallback's value is
    HDOP; a NAV-PVT's is PDOP, so HDOP is unknown (UINT16_MAX)."""
    tr = MavlinkTranslator()
    src = ENUMS["gps_source"]
    fix = {"fix_type": ENUMS["fix_type"]["FIX_3D"], "num_sv": 9, "lat": 473977418,
           "lon": 85455938, "hmsl": 500000, "h_acc": 1200}
    ubx = _one(tr.translate(_sample("GPS", source=src["UBX"], pdop=130, **fix),
                            lambda _n: True, 0), "GPS_RAW_INT")
    nmea = _one(tr.translate(_sample("GPS", source=src["NMEA"], pdop=90, **fix),
                             lambda _n: True, 0), "GPS_RAW_INT")
    assert ubx.eph == UINT16_MAX and ubx.h_acc == 1200  # type: ignore[attr-defined]
    assert nmea.eph == 90  # type: ignore[attr-defined]
    assert ubx.epv == nmea.epv == UINT16_MAX  # type: ignore[attr-defined]


def test_heartbeat_needs_no_status_and_shares_the_sequence() -> None:
    tr = MavlinkTranslator(system_id=9)
    parser = mavlink.MAVLink(None)
    hb0 = parser.parse_buffer(tr.heartbeat())[0]
    assert hb0.system_status == mavlink.MAV_STATE_BOOT and hb0.type == mavlink.MAV_TYPE_COAXIAL
    st = _sample("STATUS", arm_state=ENUMS["arm_state"]["ARMED"], output_source=2)
    packed = tr.translate(st, lambda _n: True, 0)
    assert [n for n, _ in packed] == ["SYS_STATUS"]  # STATUS itself sends no HEARTBEAT
    hb1 = parser.parse_buffer(tr.heartbeat())[0]
    assert hb1.system_status == mavlink.MAV_STATE_ACTIVE and hb1.custom_mode == 2
    assert hb1.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    ack = parser.parse_buffer(tr.command_ack(mavlink.MAV_CMD_DO_SET_SERVO,
                                             mavlink.MAV_RESULT_ACCEPTED, 255, 190))[0]
    assert (ack.target_system, ack.target_component) == (255, 190)
    sys_status = parser.parse_buffer(packed[0][1])[0]
    assert [m.get_seq() for m in (hb0, sys_status, hb1, ack)] == [0, 1, 2, 3]
    assert {m.get_srcSystem() for m in (hb0, sys_status, hb1, ack)} == {9}


HANDLED = ["STATUS", "POWER", "IMU", "IMU_BATCH", "GPS", "RANGE", "OUTPUTS", "RC_INPUT",
           "LOADCELL", "RPM", "TEXT"]


def _random_sample(rng: random.Random, name: str) -> Sample:
    """A message of `name` with random raw values anywhere in each field's range."""
    values: dict[str, object] = {}
    for f in message_spec(name).fields:
        def one(f: object = f) -> float:
            if f.is_float:  # type: ignore[attr-defined]
                return rng.choice([0.0, rng.uniform(-1e4, 1e4)])
            lo, hi = int(f.lo), int(f.hi)  # type: ignore[attr-defined]
            return rng.choice([0, lo, hi, rng.randint(lo, hi), rng.randint(0, min(hi, 3000))])
        if f.is_tail:
            values[f.name] = bytes(rng.randrange(32, 127) for _ in range(rng.randrange(60)))
        elif f.is_array:
            values[f.name] = tuple(one() for _ in range(f.count))
        else:
            values[f.name] = one()
    msg = decode_frame(encode_frame(name, rng.randrange(256), **values))
    assert not isinstance(msg, DecodeError)
    return Sample(msg, rng.randrange(1 << 40), 0)


def test_every_translated_message_is_what_pymavlink_packs() -> None:
    """Every message type the translator emits (all through FastPack) is, byte
    for byte, what pymavlink's own pack() writes for the values it carries:
    parsed by pymavlink (CRC checked) and packed again by pymavlink with the
    same sequence number and ids, the bytes are the same. Values no MAVLink
    field can hold raise (the forwarder counts them as translate_errors)."""
    rng = random.Random(15)
    tr = MavlinkTranslator(system_id=4, imu="HIGHRES_IMU")
    parser = mavlink.MAVLink(None)
    seen: dict[str, int] = {}
    raised = 0
    for i in range(6000):
        name = HANDLED[i % len(HANDLED)]
        sample = _random_sample(rng, name)
        try:
            packed = tr.translate(sample, lambda _n: True, i)
        except Exception:
            raised += 1
            continue
        packed += [("HEARTBEAT", tr.heartbeat())] if i % 50 == 0 else []
        packed += [("COMMAND_ACK", tr.command_ack(400, 4, 255, 190))] if i % 70 == 0 else []
        for kind, data in packed:
            (msg,) = parser.parse_buffer(data) or []
            assert msg.get_type() == kind
            ref = mavlink.MAVLink(None, srcSystem=4, srcComponent=msg.get_srcComponent())
            ref.seq = msg.get_seq()
            assert bytes(msg.pack(ref)) == data, kind
            seen[kind] = seen.get(kind, 0) + 1
    assert set(seen) == {"SYS_STATUS", "HIGHRES_IMU", "ATTITUDE", "GPS_RAW_INT",
                         "GLOBAL_POSITION_INT", "DISTANCE_SENSOR", "SERVO_OUTPUT_RAW",
                         "RC_CHANNELS", "NAMED_VALUE_FLOAT", "STATUSTEXT", "HEARTBEAT",
                         "COMMAND_ACK"}
    assert raised < 6000 // 5  # random values out of a MAVLink field's range


def test_translated_fields_by_name() -> None:
    """The values land in the fields they belong to (FastPack takes wire order,
    which differs from the declared order in several of these messages)."""
    tr = MavlinkTranslator(imu="SCALED_IMU")
    out = lambda s: tr.translate(s, lambda _n: True, 0)  # noqa: E731
    t_ms = 1_000_000 // 1000
    srv = _one(out(_sample("OUTPUTS", pulse_us=(1100, 1200, 1300, 1400, 1500, 1600, 1700,
                                                 1800))), "SERVO_OUTPUT_RAW")
    assert [getattr(srv, f"servo{i}_raw") for i in range(1, 17)] == \
        [1100, 1200, 1300, 1400, 1500, 1600, 1700, 1800] + [0] * 8
    assert (srv.port, srv.time_usec) == (0, 1_000_000)  # type: ignore[attr-defined]
    rc = _one(out(_sample("RC_INPUT", count=5, channels=tuple(range(1001, 1017)),
                          signal=ENUMS["rc_signal"]["OK"])), "RC_CHANNELS")
    assert rc.chancount == 5 and rc.rssi == 255  # type: ignore[attr-defined]
    assert [getattr(rc, f"chan{i}_raw") for i in range(1, 19)] == \
        [1001, 1002, 1003, 1004, 1005] + [UINT16_MAX] * 13
    nv = [m for _, b in out(_sample("RPM", rpm=(4321, 1234)))
          for m in mavlink.MAVLink(None).parse_buffer(b) or []]
    assert [(m.name, m.value, m.time_boot_ms) for m in nv] == \
        [("rpm0", 4321.0, t_ms), ("rpm1", 1234.0, t_ms)]
    gps = out(_sample("GPS", fix_type=ENUMS["fix_type"]["FIX_3D"], num_sv=11, lat=473977418,
                      lon=85455938, hmsl=500000, height=548000, h_acc=1200, v_acc=1800,
                      s_acc=300, vel_n=3000, vel_e=4000, vel_d=-100))
    raw = _one(gps, "GPS_RAW_INT")
    assert (raw.time_usec, raw.fix_type, raw.lat, raw.lon, raw.alt,  # type: ignore[attr-defined]
            raw.satellites_visible, raw.alt_ellipsoid, raw.h_acc, raw.v_acc,
            raw.vel_acc, raw.vel, raw.cog) == (1_000_000, mavlink.GPS_FIX_TYPE_3D_FIX,
                                               473977418, 85455938, 500000, 11, 548000, 1200,
                                               1800, 300, 500, 5313)
    pos = _one(gps, "GLOBAL_POSITION_INT")
    assert (pos.lat, pos.lon, pos.alt, pos.relative_alt,  # type: ignore[attr-defined]
            pos.vx, pos.vy, pos.vz) == (473977418, 85455938, 500000, 0, 300, 400, -10)
    ds = _one(out(_sample("RANGE", distance=1234, quality=77,
                          status=ENUMS["range_status"]["OK"])), "DISTANCE_SENSOR")
    assert (ds.current_distance, ds.min_distance, ds.max_distance,  # type: ignore[attr-defined]
            ds.orientation, ds.covariance, ds.signal_quality, list(ds.quaternion)) == \
        (123, 20, 765, mavlink.MAV_SENSOR_ROTATION_PITCH_270, 255, 77, [0.0] * 4)
    st = _one(out(_sample("STATUS", load_permille=420, battery_mv=11800, crc_errors=2,
                          decode_errors=3, imu_errors=4, gps_errors=5, range_errors=6,
                          rc_errors=7)), "SYS_STATUS")
    assert (st.load, st.voltage_battery, st.current_battery,  # type: ignore[attr-defined]
            st.battery_remaining, st.drop_rate_comm, st.errors_comm, st.errors_count1,
            st.errors_count2, st.errors_count3, st.errors_count4) == \
        (420, 11800, -1, -1, 0, 5, 4, 5, 6, 7)
    txt = _one(out(_sample("TEXT", severity=4, text=b"motor hot")), "STATUSTEXT")
    assert (txt.severity, txt.text) == (4, "motor hot")  # type: ignore[attr-defined]
    hb = mavlink.MAVLink(None).parse_buffer(tr.heartbeat())[0]
    assert (hb.type, hb.autopilot, hb.mavlink_version) == (
        mavlink.MAV_TYPE_COAXIAL, mavlink.MAV_AUTOPILOT_GENERIC, 3)
