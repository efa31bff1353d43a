"""The forwarder's C IMU path (``_fastmav.c``, ``make forward-ext``, built
before the tests) gives what the Python reference gives, bit for bit: the
attitude filter's state and estimates on random samples, and the translator's
SCALED_IMU, HIGHRES_IMU and ATTITUDE bytes, sequence numbers and heading, with
and without rate limits."""

from __future__ import annotations

import random
import struct
from collections.abc import Callable

import pytest
from pymavlink.dialects.v20 import common as mavlink
from rotorlink.board import Sample
from rotorlink.forward import _fastmav
from rotorlink.forward import mavlink as fmav
from rotorlink.forward.attitude import Mahony, PyMahony
from rotorlink.forward.mavlink import MavlinkTranslator
from rotorlink.protocol.codec import decode_frame, encode_frame

G = 9.80665
STATE = ("q0", "q1", "q2", "q3", "bx", "by", "bz", "samples", "t_us")


def test_the_c_helper_is_what_the_forwarder_uses() -> None:
    assert Mahony is _fastmav.Mahony
    assert fmav._FAST_IMU is _fastmav.imu
    assert MavlinkTranslator()._fast_imu is _fastmav.imu
    # signing is the Python path's (SHA-256 over each message)
    assert MavlinkTranslator(signing_key=bytes(32))._fast_imu is None


def _samples(rng: random.Random, n: int) -> list[tuple[int, float, float, float, float, float,
                                                        float]]:
    """Board samples of a tumbling, vibrating, sometimes free-falling IMU, with
    link gaps, a duplicate and a backwards time stamp among them."""
    out = []
    t = rng.randrange(0, 1 << 40)
    for _ in range(n):
        r = rng.random()
        t += 1000 if r < 0.9 else rng.choice((0, -500, 150_000, 2_000_000, 1))
        scale = 0.0 if rng.random() < 0.03 else rng.uniform(0.3, 1.8)  # free fall, manoeuvres
        out.append((t, rng.gauss(0, 2) * scale, rng.gauss(0, 2) * scale,
                    -G * scale + rng.gauss(0, 0.5), rng.gauss(0, 0.8), rng.gauss(0, 0.8),
                    rng.gauss(0, 0.8)))
    return out


@pytest.mark.parametrize(("kp", "ki"), [(2.0, 0.05), (0.0, 0.0), (8.0, 1.0)])
def test_c_filter_matches_the_reference_bit_for_bit(kp: float, ki: float) -> None:
    rng = random.Random(int(kp * 10 + ki * 100))
    c, py = _fastmav.Mahony(kp=kp, ki=ki), PyMahony(kp=kp, ki=ki)
    assert c.t_us is None and py.t_us is None
    for k, s in enumerate(_samples(rng, 20_000)):
        c.update(*s)
        py.update(*s)
        if k % 97 == 0:
            assert [getattr(c, a) for a in STATE] == [getattr(py, a) for a in STATE], k
            assert c.euler() == py.euler()
            assert c.rates(0.1, -0.2, 0.3) == py.rates(0.1, -0.2, 0.3)
    assert [getattr(c, a) for a in STATE] == [getattr(py, a) for a in STATE]
    c.reset()
    py.reset()
    assert [getattr(c, a) for a in STATE] == [getattr(py, a) for a in STATE]
    # a first sample that is not at rest leaves the start level, in both
    c.update(0, 0.0, 0.0, -3 * G, 0.0, 0.0, 0.0)
    py.update(0, 0.0, 0.0, -3 * G, 0.0, 0.0, 0.0)
    assert (c.q0, c.q1) == (py.q0, py.q1) == (1.0, 0.0)


def test_c_filter_defaults_are_the_references() -> None:
    from rotorlink.forward.attitude import DEFAULT_KI, DEFAULT_KP

    m = _fastmav.Mahony()
    assert (m.kp, m.ki) == (DEFAULT_KP, DEFAULT_KI) == (PyMahony().kp, PyMahony().ki)


def test_c_filter_rejects_bad_arguments_with_a_clear_error() -> None:
    m = _fastmav.Mahony()
    with pytest.raises(TypeError, match="update"):
        m.update(0, 1.0)
    with pytest.raises(TypeError):
        m.update("0", 0.0, 0.0, -G, 0.0, 0.0, 0.0)
    with pytest.raises(TypeError):
        _fastmav.imu(PyMahony(), *([0] * 14))  # the C path takes its own filter only
    # a negative board time is refused as the Python path's struct.pack refuses it
    with pytest.raises(OverflowError):
        _fastmav.imu(m, 2, 1, 0, 1, 1, 0, -1, 0, 0, 0, 0, 0, 0, 0)


def _imu_samples(rng: random.Random, n: int, batch: bool) -> list[Sample]:
    """IMU (or IMU_BATCH) messages of random raw values, the extremes included
    (they saturate SCALED_IMU's int16 fields), decoded as the Board decodes them."""
    out = []
    t = rng.randrange(0, 1 << 32)

    def raw() -> int:
        if rng.random() < 0.05:
            return rng.choice((-32768, 32767, 0))
        return max(-32768, min(32767, int(rng.gauss(0, 3000))))

    for i in range(n):
        t += 1000 if not batch else 8000
        if batch:
            fields = {"t0_us": t & 0xFFFFFFFF, "dt_us": 1000, "temp": raw(),
                      "accel": [raw() for _ in range(24)], "gyro": [raw() for _ in range(24)]}
            name = "IMU_BATCH"
        else:
            fields = {"t_us": t & 0xFFFFFFFF, "accel": [raw(), raw(), max(-32768, raw() - 2048)],
                      "gyro": [raw(), raw(), raw()], "temp": raw()}
            name = "IMU"
        msg = decode_frame(encode_frame(name, i & 0xFF, **fields))
        assert not isinstance(msg, Exception)
        out.append(Sample(msg, t, 0))
    return out


@pytest.mark.parametrize("imu", ["SCALED_IMU", "HIGHRES_IMU"])
@pytest.mark.parametrize("batch", [False, True])
def test_c_translation_matches_the_python_bytes(imu: str, batch: bool) -> None:
    rng = random.Random(f"{imu}{batch}")
    c = MavlinkTranslator(system_id=42, imu=imu)
    py = MavlinkTranslator(system_id=42, imu=imu)
    py.attitude = PyMahony()
    py._fast_imu = None
    assert c._fast_imu is not None
    # every stream, or a rate limit's turn: an IMU message or an ATTITUDE left out
    flip = random.Random(3)
    turns: list[tuple[bool, bool]] = [(flip.random() < 0.7, flip.random() < 0.7)
                                      for _ in range(5000)]
    for k, s in enumerate(_imu_samples(rng, 600, batch)):
        take_imu, take_att = turns[k % len(turns)]

        def want(name: str, a: bool = take_imu, b: bool = take_att) -> bool:
            return a if name == imu else b

        got = c.translate(s, want, 0)
        ref = py.translate(s, want, 0)
        assert got == ref, k
        assert c.mav.seq == py.mav.seq and c._yaw_cdeg == py._yaw_cdeg
    assert [getattr(c.attitude, a) for a in STATE] == [getattr(py.attitude, a) for a in STATE]
    # and pymavlink reads what the C wrote
    parser = mavlink.MAVLink(None)
    last = c.translate(_imu_samples(rng, 1, False)[0], lambda n: True, 0)
    names = [m.get_type() for m in parser.parse_buffer(b"".join(b for _, b in last)) or []]
    assert names == [imu, "ATTITUDE"]


def test_c_translation_saturates_and_rounds_as_python() -> None:
    """The int16 fields of SCALED_IMU: half to even, then clamped."""
    c = MavlinkTranslator()
    want: Callable[[str], bool] = lambda name: name == "SCALED_IMU"  # noqa: E731
    acc_mg = fmav._ACC_MG
    # a raw accel whose mG value is closest to .5 (Python's round: to even)
    raw = min(range(1, 20000), key=lambda r: abs((r * acc_mg) % 1.0 - 0.5))
    msg = decode_frame(encode_frame("IMU", 0, t_us=5, accel=[raw, 32767, -32768],
                                    gyro=[0, 0, 0], temp=0))
    assert not isinstance(msg, Exception)
    (_, frame), = c.translate(Sample(msg, 5, 0), want, 0)
    payload = frame[10:-2] + bytes(24 - (len(frame) - 12))
    xacc, yacc, zacc = struct.unpack_from("<hhh", payload, 4)
    assert xacc == round(raw * acc_mg)
    assert (yacc, zacc) == (fmav._clamp16(32767 * acc_mg), fmav._clamp16(-32768 * acc_mg))
