"""The fast MAVLink 2 packer writes exactly the bytes pymavlink writes,
and the attitude filter's numbers."""

from __future__ import annotations

import math
import random

import pytest
from pymavlink.dialects.v20 import common as mavlink
from rotorlink.forward.attitude import Mahony
from rotorlink.forward.mavlink import FastPack


def _value(rng: random.Random, ftype: str) -> float:
    if rng.random() < 0.3:
        return 0
    if ftype == "float":
        return rng.uniform(-1e4, 1e4)
    bits = int("".join(c for c in ftype if c.isdigit()))
    if ftype.startswith("uint"):
        return rng.randrange(0, 1 << bits)
    return rng.randrange(-(1 << (bits - 1)), 1 << (bits - 1))


@pytest.mark.parametrize("cls", [mavlink.MAVLink_scaled_imu_message,
                                 mavlink.MAVLink_highres_imu_message,
                                 mavlink.MAVLink_attitude_message])
def test_fast_pack_is_byte_identical(cls: type[mavlink.MAVLink_message]) -> None:
    rng = random.Random(cls.id)
    ours = mavlink.MAVLink(None, srcSystem=7, srcComponent=3)
    ref = mavlink.MAVLink(None, srcSystem=7, srcComponent=3)
    fp = FastPack(cls, ours)
    for _ in range(2000):
        vals = {f: _value(rng, t) for f, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)}
        want = cls(**vals).pack(ref)
        ref.seq = (ref.seq + 1) & 0xFF
        got = fp.pack(*(vals[f] for f in cls.ordered_fieldnames))
        assert got == want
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
