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
                                 mavlink.MAVLink_attitude_message])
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
                                 mavlink.MAVLink_attitude_message])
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
