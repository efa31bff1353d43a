"""Commands from the network: never without --allow-commands and a valid,
fresh, unreplayed signature; the board (a real emulator) is the judge.

No assertion here depends on how fast the machine is: each phase waits
until the forwarder has handled every datagram it was sent, and until the
board has reported its outputs after that (fwd_helpers.wait_until, whose
guard only names a hang)."""

from __future__ import annotations

import itertools
import socket
import struct
import time
from pathlib import Path
from typing import Any

import pytest
import rotorlink
from fwd_helpers import UdpListener, free_udp_port, run_cli, wait_until
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink
from rotorlink import forward
from rotorlink.board import Board
from rotorlink.forward.auth import (
    NEW_LINK_WINDOW_S,
    MavlinkVerifier,
    RawVerifier,
    load_key,
    mavlink_now,
    seal_raw,
    write_key,
)
from rotorlink.protocol import Encoder

SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)  # Linux socket(7)
SERVO = 2  # a servo channel: the board takes it while disarmed


def servo_frames(enc: Encoder, pulse: int) -> bytes:
    pulses = [0] * 8
    pulses[SERVO] = pulse
    return enc.encode("SET_OUTPUTS", mask=1 << SERVO, pulse_us=pulses)


SENDS = 25
AFTER = 3
"""OUTPUTS reports waited for after a phase's last command was handled."""


def outputs_during(board: Board, fwd: forward.Forwarder, send: Any) -> list[int]:
    """Call `send()` SENDS times at about 50 Hz; the SERVO pulse of every
    OUTPUTS from then until AFTER reports after the forwarder handled the
    last datagram (so every command had its chance to reach the board)."""
    sub = board.subscribe("OUTPUTS", maxlen=100000)
    first = fwd.inbound.datagrams
    for _ in range(SENDS):
        send()
        time.sleep(0.02)
    wait_until(lambda: fwd.inbound.datagrams >= first + SENDS, "the forwarder reads each datagram")
    samples = sub.drain()
    for _ in range(AFTER):
        s = sub.get(timeout=60.0)
        assert s is not None, "the board stopped reporting OUTPUTS"
        samples.append(s)
    samples += sub.drain()
    sub.close()
    return [s.msg.field("pulse_us")[SERVO] for s in samples]


def wait_for_pulse(board: Board, pulse: int) -> None:
    """Until an OUTPUTS shows `pulse` on SERVO (the link-loss hold expiring, in
    board time: a loaded host only makes this take longer)."""
    with board.subscribe("OUTPUTS", maxlen=100000) as sub:
        wait_until(lambda: any(s.msg.field("pulse_us")[SERVO] == pulse for s in sub.drain()),
                   f"SERVO back at {pulse}")


def wait_for_status(board: Board, what: str, cond: Any) -> None:
    """Until a STATUS satisfies `cond(msg)`."""
    with board.subscribe("STATUS", maxlen=100000) as sub:
        wait_until(lambda: any(cond(s.msg) for s in sub.drain()), what)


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
            p = outputs_during(board, fwd, lambda: gcs.send_to(to, servo_frames(enc, 1700)))
            assert p and set(p) == {1500}
            # 2. signed with another key
            other = bytes(32)
            p = outputs_during(board, fwd, lambda: gcs.send_to(
                to, sealed(servo_frames(enc, 1700), other)))
            assert set(p) == {1500}
            # 3. stale: ten seconds old
            p = outputs_during(board, fwd, lambda: gcs.send_to(
                to, sealed(servo_frames(enc, 1700), ts=time.time_ns() // 1000 - 10_000_000)))
            assert set(p) == {1500}
            # 4. authenticated: reaches the board
            good = sealed(servo_frames(enc, 1700))
            p = outputs_during(board, fwd, lambda: gcs.send_to(
                to, sealed(servo_frames(enc, 1700))))
            assert 1700 in p, (p, fwd.stats())
            wait_for_pulse(board, 1500)  # link-loss hold over: back to neutral
            # 5. replayed: an accepted datagram sent again and again
            p = outputs_during(board, fwd, lambda: gcs.send_to(to, good))
            assert set(p) == {1500}, p
            # 6. ARM without --allow-arm: refused, the board stays disarmed
            arm = enc.encode("SET_OUTPUTS", mask=3, pulse_us=[1000] * 8) + enc.encode(
                "ARM", magic=0x214D5241)
            gcs.send_to(to, sealed(arm))
            # 7. malformed: garbage inside a valid signature, a truncated datagram
            gcs.send_to(to, sealed(b"\x07garbage\x00"))
            gcs.send_to(to, b"RLC1" + bytes(10))
            wait_until(lambda: fwd.inbound.datagrams == 5 * SENDS + 3, "the last datagrams read")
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
            # ARM needs a healthy IMU (CONFIG_ARMING's default): wait for it, however long
            wait_for_status(board, "a healthy IMU", lambda m: m.field("sensors_healthy") & 1)
            arm = enc.encode("SET_OUTPUTS", mask=3, pulse_us=[1000] * 8) + enc.encode(
                "ARM", magic=0x214D5241)
            gcs.send_to(to, seal_raw(key, arm, 1))
            wait_for_status(board, "the board armed", lambda m: m.field("arm_state") == 1)
            gcs.send_to(to, seal_raw(key, enc.encode("DISARM"), 2))
            wait_for_status(board, "the board disarmed", lambda m: m.field("arm_state") == 0)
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

            p = outputs_during(board, fwd, send)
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
            p = outputs_during(board, fwd, lambda: gcs.send_to(to, set_servo(plain, 1700)))
            assert set(p) == {1500}
            wrong = signed_mav(bytes(range(32)))
            p = outputs_during(board, fwd, lambda: gcs.send_to(to, set_servo(wrong, 1700)))
            assert set(p) == {1500}
            # a new link more than a minute behind this PC's clock
            stale = signed_mav(key, ts=mavlink_now() - 7_000_000)  # 70 s old
            p = outputs_during(board, fwd, lambda: gcs.send_to(to, set_servo(stale, 1700)))
            assert set(p) == {1500}
            good = signed_mav(key)
            last = [b""]

            def send_good() -> None:
                last[0] = set_servo(good, 1700)
                gcs.send_to(to, last[0])

            p = outputs_during(board, fwd, send_good)
            assert 1700 in p, (p, fwd.stats())
            wait_for_pulse(board, 1500)
            p = outputs_during(board, fwd, lambda: gcs.send_to(to, last[0]))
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
            wait_until(lambda: fwd.inbound.datagrams == 5 * SENDS + 4, "the last datagrams read")
            wait_until(lambda: len([m for m in _parse(gcs.datagrams)
                                    if m.get_type() == "COMMAND_ACK"]) == SENDS + 1,
                       "a COMMAND_ACK for each accepted command")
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
    assert all((a.target_system, a.target_component) == (255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
               for a in acks)
    results = {(a.command, a.result) for a in acks}
    assert (mavlink.MAV_CMD_DO_SET_SERVO, mavlink.MAV_RESULT_ACCEPTED) in results
    assert (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_DENIED) in results


def _parse(datagrams: list[bytes], key: bytes | None = None) -> list[Any]:
    """Every MAVLink message in `datagrams`; with `key`, parsed as a ground
    station that set up signing does (an unsigned or badly signed message
    is BAD_DATA and left out)."""
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    if key is not None:
        mav.signing.secret_key = key
    out: list[Any] = []
    for d in datagrams:
        out.extend(m for m in mav.parse_buffer(d) or [] if m.get_type() != "BAD_DATA")
    return out


def test_pymavlink_signer_for_longer_than_two_seconds(coaxial: Any, key: bytes,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """A ground station that signs with pymavlink's own `setup_signing` (as
    MAVProxy does): its timestamp starts at its clock and then advances one
    unit (10 us) per message, so after a few seconds of commands it lags this
    PC's clock by seconds. Every command is accepted and answered, in order,
    on the telemetry's own sequence, signed so that the station accepts it."""
    port = free_udp_port()
    monkeypatch.setenv("MAVLINK20", "1")  # what MAVProxy sets: signing needs MAVLink 2
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common",
                                     source_system=255,
                                     source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER)
    gcs.setup_signing(key, sign_outgoing=True, link_id=7)
    start_ts = gcs.mav.signing.timestamp
    # the station's receive side: a parser of its own that checks every
    # signature (pymavlink's, with no unsigned callback) but leaves the
    # sender's timestamp alone, so it lags as a one-way command link's would
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True
    rx.signing.secret_key = key
    got: list[Any] = []
    # a test process on a loaded machine may not read for a while: a deep
    # buffer, and the kernel's count of what it still dropped (SO_RXQ_OVFL),
    # so a gap is blamed on the forwarder only if the socket lost nothing
    gcs.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    gcs.port.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
    dropped = [0]

    def pump() -> None:
        if not gcs.clients:  # pymavlink's udpin learns where to send from what it receives
            data = gcs.recv()
            if data:
                got.extend(rx.parse_buffer(data) or [])
            return
        while True:
            try:
                data, anc, _, _ = gcs.port.recvmsg(65535, socket.CMSG_SPACE(4))
            except BlockingIOError:
                return
            for level, kind, value in anc:
                if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL:
                    dropped[0] = struct.unpack("=I", value[:4])[0]
            got.extend(rx.parse_buffer(data) or [])

    def acks() -> list[Any]:
        pump()
        return [m for m in got if m.get_type() == "COMMAND_ACK"]

    sent = 0
    try:
        with rotorlink.connect(coaxial.url) as board, forward.attach(
                board, [f"127.0.0.1:{port}"], "mavlink", allow_commands=True, key=key) as fwd:
            wait_until(lambda: (pump(), bool(got))[1], "telemetry at the station")
            outputs = board.subscribe("OUTPUTS", maxlen=100000)
            t0 = time.monotonic()
            # at least 3 s of the station's time (the old 2 s window's failure),
            # each command waiting for its own ACK: the count, not the pace, is checked
            while sent < 20 or time.monotonic() - t0 < 3.0:
                gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_SERVO, 0, SERVO + 1,
                                          1700, 0, 0, 0, 0, 0)
                sent += 1
                n = sent
                wait_until(lambda n=n: len(acks()) == n, f"the ACK of command {n}")
            lag = mavlink_now() - gcs.mav.signing.timestamp
            pulses = [s.msg.field("pulse_us")[SERVO] for s in outputs.drain()]
            # a command, its replay, then a fresh command: the fresh one's ACK
            # means the replay was handled (one socket, read in order)
            last = bytes(gcs.mav.command_long_encode(
                1, 1, mavlink.MAV_CMD_DO_SET_SERVO, 0, SERVO + 1, 1700, 0, 0, 0, 0, 0
            ).pack(gcs.mav))
            gcs.mav.seq = (gcs.mav.seq + 1) & 0xFF
            gcs.write(last)
            gcs.write(last)
            gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_SERVO, 0, SERVO + 1,
                                      1700, 0, 0, 0, 0, 0)
            wait_until(lambda: len(acks()) == sent + 2, "the ACK after the replay")
            st = fwd.stats()
            heartbeats = fwd.heartbeats
    finally:
        gcs.close()
    # the station's signing time fell seconds behind: a 2 s window would refuse it
    assert gcs.mav.signing.timestamp - start_ts == sent + 2
    assert lag > 250_000, lag
    assert st.auth["accepted"] == sent + 2
    assert st.auth["replayed"] == 1
    assert st.auth["stale"] == st.auth["bad_signature"] == st.auth["unsigned"] == 0
    assert st.inbound["by_name"]["SET_OUTPUTS"] == sent + 2
    assert 1700 in pulses
    ack_msgs = [m for m in got if m.get_type() == "COMMAND_ACK"]
    assert len(ack_msgs) == sent + 2
    assert all(a.result == mavlink.MAV_RESULT_ACCEPTED and a.target_system == 255
               and a.target_component == mavlink.MAV_COMP_ID_MISSIONPLANNER for a in ack_msgs)
    # everything the station got is signed with the key and from the board's system
    assert not [m for m in got if m.get_type() == "BAD_DATA"]
    assert rx.signing.goodsig_count == len(got) and rx.signing.badsig_count == 0
    assert {m.get_srcSystem() for m in got} == {1}
    # one sequence: telemetry, HEARTBEATs and ACKs, no gap
    seqs = [m.get_seq() for m in got]
    gaps = [(a, b) for a, b in itertools.pairwise(seqs) if (b - a) & 0xFF != 1]
    assert len(gaps) <= dropped[0], (gaps[:5], dropped[0], st)
    assert heartbeats >= 3 and sum(m.get_type() == "HEARTBEAT" for m in got) == heartbeats


def test_mavlink_signing_rules(key: bytes) -> None:
    """MAVLink 2 signing rules with explicit times (mavlink.io, Message Signing)."""
    now = 300_000_000_000  # 10 us units since 2015
    minute = int(NEW_LINK_WINDOW_S * 100_000)

    def signed(ts: int, link_id: int = 1, system: int = 255, k: bytes = key) -> bytes:
        mav = signed_mav(k, system=system, ts=ts)
        mav.signing.link_id = link_id
        return set_servo(mav, 1600)

    v = MavlinkVerifier(key)
    # a new link: within a minute of this PC's clock, either way
    assert not v.verify(signed(now - minute - 1, link_id=1), now)
    assert not v.verify(signed(now + minute + 1, link_id=1), now)
    assert v.counters.stale == 2
    assert v.verify(signed(now - minute + 1, link_id=1), now)
    assert v.verify(signed(now + minute - 1, link_id=2), now)
    # an established link: only the order counts, however far behind the clock
    for k in range(1, 100):
        assert v.verify(signed(now - minute + 1 + k, link_id=1), now + 10 * minute)
    t = now - minute + 100
    assert not v.verify(signed(t - 1, link_id=1), now) and v.counters.replayed == 1
    assert not v.verify(signed(t - 1 - 50, link_id=1), now) and v.counters.replayed == 2
    # each (link id, system, component) is its own link
    assert v.verify(signed(now, link_id=1, system=200), now)
    assert not v.verify(signed(now - 2 * minute, link_id=3), now)
    # a forged message never moves a link's timestamp (the signature is checked first)
    assert not v.verify(signed(now + 100 * minute, link_id=1, k=bytes(32)), now)
    assert v.counters.bad_signature == 1
    assert v.verify(signed(t + 1, link_id=1), now)
    assert v.counters.accepted == 1 + 1 + 99 + 1 + 1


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
