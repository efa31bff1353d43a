"""Commands from the network: never without --allow-commands and a valid,
fresh, unreplayed signature; the board (a real emulator) is the judge."""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import Any

import pytest
import rotorlink
from fwd_helpers import UdpListener, run_cli
from pymavlink.dialects.v20 import common as mavlink
from rotorlink import forward
from rotorlink.board import Board
from rotorlink.forward.auth import (
    MavlinkVerifier,
    RawVerifier,
    load_key,
    mavlink_now,
    seal_raw,
    write_key,
)
from rotorlink.protocol import Encoder

SERVO = 2  # a servo channel: the board takes it while disarmed


def servo_frames(enc: Encoder, pulse: int) -> bytes:
    pulses = [0] * 8
    pulses[SERVO] = pulse
    return enc.encode("SET_OUTPUTS", mask=1 << SERVO, pulse_us=pulses)


SENDS = 25


def applied(p: list[int]) -> bool:
    """The commanded pulse reached the board and held while commands kept coming
    (how soon the first one lands depends on the machine's load)."""
    if 1700 not in p:
        return False
    tail = p[p.index(1700):]
    return len(tail) >= 5 and set(tail[:-2]) == {1700}


def outputs_during(board: Board, send: Any) -> list[int]:
    """Call `send()` SENDS times at 50 Hz; the SERVO pulse of every OUTPUTS meanwhile."""
    sub = board.subscribe("OUTPUTS", maxlen=10000)
    for _ in range(SENDS):
        send()
        time.sleep(0.02)
    time.sleep(0.05)
    pulses = [s.msg.field("pulse_us")[SERVO] for s in sub.drain()]
    sub.close()
    return pulses


@pytest.fixture
def key(tmp_path: Path) -> bytes:
    return write_key(tmp_path / "key")


def test_raw_commands(coaxial: Any, key: bytes) -> None:
    gcs = UdpListener()
    enc = Encoder()
    try:
        with rotorlink.connect(coaxial.url) as board, forward.attach(
                board, [gcs.addr], "raw", allow_commands=True, key=key) as fwd:
            to = fwd.destinations[0].local_address
            counter = [100]

            def sealed(frames: bytes, k: bytes = key, ts: int | None = None) -> bytes:
                counter[0] += 1
                return seal_raw(k, frames, counter[0], ts)

            # 1. unauthenticated: plain frames
            p = outputs_during(board, lambda: gcs.send_to(to, servo_frames(enc, 1700)))
            assert p and set(p) == {1500}
            # 2. signed with another key
            other = bytes(32)
            p = outputs_during(board, lambda: gcs.send_to(
                to, sealed(servo_frames(enc, 1700), other)))
            assert set(p) == {1500}
            # 3. stale: ten seconds old
            p = outputs_during(board, lambda: gcs.send_to(
                to, sealed(servo_frames(enc, 1700), ts=time.time_ns() // 1000 - 10_000_000)))
            assert set(p) == {1500}
            # 4. authenticated: reaches the board
            good = sealed(servo_frames(enc, 1700))
            p = outputs_during(board, lambda: gcs.send_to(to, sealed(servo_frames(enc, 1700))))
            assert applied(p), (p, fwd.stats())
            time.sleep(0.6)  # link-loss failsafe: back to neutral
            # 5. replayed: an accepted datagram sent again and again
            p = outputs_during(board, lambda: gcs.send_to(to, good))
            assert set(p) == {1500}, p
            # 6. ARM without --allow-arm: refused, the board stays disarmed
            arm = enc.encode("SET_OUTPUTS", mask=3, pulse_us=[1000] * 8) + enc.encode(
                "ARM", magic=0x214D5241)
            gcs.send_to(to, sealed(arm))
            # 7. malformed: garbage inside a valid signature, a truncated datagram
            gcs.send_to(to, sealed(b"\x07garbage\x00"))
            gcs.send_to(to, b"RLC1" + bytes(10))
            time.sleep(0.3)
            assert board.status is not None and board.status.field("arm_state") == 0
            st = fwd.stats()
    finally:
        gcs.close()
    auth = st.auth
    assert auth["unsigned"] == SENDS
    assert auth["bad_signature"] == SENDS
    assert auth["stale"] == SENDS
    assert auth["replayed"] == SENDS
    assert auth["malformed"] == 1
    assert auth["accepted"] == SENDS + 2
    assert st.inbound["refused"] == 1  # the ARM
    assert st.inbound["by_name"]["SET_OUTPUTS"] == SENDS + 1
    assert "ARM" not in st.inbound["by_name"]
    assert st.inbound["malformed"] == 1


def test_raw_arm_needs_its_own_flag(coaxial: Any, key: bytes) -> None:
    gcs = UdpListener()
    enc = Encoder()
    try:
        with rotorlink.connect(coaxial.url) as board, forward.attach(
                board, [gcs.addr], "raw", allow_commands=True, key=key, allow_arm=True) as fwd:
            to = fwd.destinations[0].local_address
            sub = board.subscribe("STATUS")
            time.sleep(0.5)  # the IMU is healthy (CONFIG_ARMING's default) after boot
            arm = enc.encode("SET_OUTPUTS", mask=3, pulse_us=[1000] * 8) + enc.encode(
                "ARM", magic=0x214D5241)
            gcs.send_to(to, seal_raw(key, arm, 1))
            time.sleep(0.2)
            armed = [s.msg.field("arm_state") for s in sub.drain()]
            assert 1 in armed, armed
            gcs.send_to(to, seal_raw(key, enc.encode("DISARM"), 2))
            time.sleep(0.2)
            assert board.status is not None and board.status.field("arm_state") == 0
            assert fwd.stats().inbound["by_name"] == {"SET_OUTPUTS": 1, "ARM": 1, "DISARM": 1}
    finally:
        gcs.close()


def test_commands_off_by_default(coaxial: Any, key: bytes) -> None:
    gcs = UdpListener()
    enc = Encoder()
    try:
        with rotorlink.connect(coaxial.url) as board, forward.attach(
                board, [gcs.addr], "raw") as fwd:
            to = fwd.destinations[0].local_address
            n = [0]

            def send() -> None:
                n[0] += 1
                gcs.send_to(to, seal_raw(key, servo_frames(enc, 1700), n[0]))

            p = outputs_during(board, send)
            assert set(p) == {1500}
            st = fwd.stats()
    finally:
        gcs.close()
    assert st.inbound["ignored"] == st.inbound["datagrams"] == n[0] == SENDS
    assert st.inbound["forwarded"] == 0


def signed_mav(key: bytes, system: int = 255, ts: int | None = None) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=mavlink.MAV_COMP_ID_MISSIONPLANNER)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 1
    mav.signing.timestamp = mavlink_now() if ts is None else ts
    return mav


def set_servo(mav: mavlink.MAVLink, pulse: int) -> bytes:
    msg = mav.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_SERVO, 0, SERVO + 1, pulse,
                                  0, 0, 0, 0, 0)
    data = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) & 0xFF
    return data


def test_mavlink_commands(coaxial: Any, key: bytes) -> None:
    gcs = UdpListener()
    try:
        with rotorlink.connect(coaxial.url) as board, forward.attach(
                board, [gcs.addr], "mavlink", allow_commands=True, key=key) as fwd:
            to = fwd.destinations[0].local_address
            plain = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
            p = outputs_during(board, lambda: gcs.send_to(to, set_servo(plain, 1700)))
            assert set(p) == {1500}
            wrong = signed_mav(bytes(range(32)))
            p = outputs_during(board, lambda: gcs.send_to(to, set_servo(wrong, 1700)))
            assert set(p) == {1500}
            stale = signed_mav(key, ts=mavlink_now() - 1_000_000)  # 10 s old
            p = outputs_during(board, lambda: gcs.send_to(to, set_servo(stale, 1700)))
            assert set(p) == {1500}
            good = signed_mav(key)
            last = [b""]

            def send_good() -> None:
                good.signing.timestamp = max(good.signing.timestamp, mavlink_now())
                last[0] = set_servo(good, 1700)
                gcs.send_to(to, last[0])

            p = outputs_during(board, send_good)
            assert applied(p), (p, fwd.stats())
            time.sleep(0.6)
            p = outputs_during(board, lambda: gcs.send_to(to, last[0]))
            assert set(p) == {1500}
            # arming is refused without allow_arm, and answered with COMMAND_ACK DENIED
            arm = good.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                           0, 0, 0, 0, 0, 0)
            gcs.send_to(to, bytes(arm.pack(good)))
            good.seq += 1
            # an unknown message (signed), then one pymavlink cannot parse, then junk
            req = good.param_request_list_encode(1, 1)
            gcs.send_to(to, bytes(req.pack(good)))
            unknown_id = bytearray(set_servo(good, 1500))
            unknown_id[7:10] = b"\xff\xff\x00"
            gcs.send_to(to, bytes(unknown_id))
            gcs.send_to(to, b"\xfd\x09garbage")
            time.sleep(0.3)
            assert board.status is not None and board.status.field("arm_state") == 0
            st = fwd.stats()
    finally:
        gcs.close()
    auth = st.auth
    assert auth["unsigned"] == SENDS and auth["bad_signature"] == SENDS
    assert auth["stale"] == SENDS and auth["replayed"] == SENDS
    assert st.inbound["by_name"]["SET_OUTPUTS"] == SENDS
    assert st.inbound["refused"] == 1
    assert st.inbound["unknown_messages"] == 2
    assert st.inbound["malformed"] == 1
    acks = [m for m in _parse(gcs.datagrams) if m.get_type() == "COMMAND_ACK"]
    results = {(a.command, a.result) for a in acks}
    assert (mavlink.MAV_CMD_DO_SET_SERVO, mavlink.MAV_RESULT_ACCEPTED) in results
    assert (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_DENIED) in results


def _parse(datagrams: list[bytes]) -> list[Any]:
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    out: list[Any] = []
    for d in datagrams:
        out.extend(m for m in mav.parse_buffer(d) or [] if m.get_type() != "BAD_DATA")
    return out


def test_verifiers_directly(key: bytes) -> None:
    v = RawVerifier(key, window_s=1.0)
    now = 1_700_000_000_000_000
    d = seal_raw(key, b"\x01\x00", 5, now)
    assert v.verify(d, now) == b"\x01\x00"
    assert v.verify(d, now) is None and v.counters.replayed == 1
    assert v.verify(seal_raw(key, b"", 4, now), now) is None and v.counters.replayed == 2
    assert v.verify(seal_raw(key, b"", 6, now - 2_000_000), now) is None
    assert v.counters.stale == 1
    assert v.verify(seal_raw(key, b"", 7, now + 2_000_000), now) is None
    assert v.counters.stale == 2
    tampered = bytearray(seal_raw(key, b"\x01\x02", 8, now))
    tampered[-40] ^= 1
    assert v.verify(bytes(tampered), now) is None and v.counters.bad_signature == 1
    assert v.verify(seal_raw(key, b"", 8, now), now) == b""
    mv = MavlinkVerifier(key)
    mav = signed_mav(key)
    buf = set_servo(mav, 1600)
    assert mv.verify(buf) and not mv.verify(buf) and mv.counters.replayed == 1
    assert not mv.verify(buf[:-1] + bytes([buf[-1] ^ 1]))
    assert mv.counters.bad_signature == 1
    assert not mv.verify(struct.pack("<B", 0xFE) + bytes(20)) and mv.counters.unsigned == 1


def test_key_file_forms(tmp_path: Path) -> None:
    hexkey = tmp_path / "hex"
    k = write_key(hexkey)
    assert load_key(hexkey) == k and len(k) == 32
    phrase = tmp_path / "phrase"
    phrase.write_text("correct horse battery staple\n")
    phrase.chmod(0o600)
    import hashlib

    assert load_key(phrase) == hashlib.sha256(b"correct horse battery staple").digest()


def test_cli_commands_need_key_and_flags(tmp_path: Path) -> None:
    key = tmp_path / "k"
    write_key(key)
    r = run_cli(["forward", "socket://127.0.0.1:9", "--to", "127.0.0.1:5000", "--key", str(key)])
    assert r.returncode == 1 and "--key is only used with --allow-commands" in r.stderr
