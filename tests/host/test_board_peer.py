"""The Board client against a scripted peer on a real pty: the failure
modes (mismatch, silence, garbage, NACK, timeout, a vanishing board) and
the bookkeeping (unwrapping, counters, taps, clock) with exact numbers."""

from __future__ import annotations

import itertools
import os
import time

import pytest
import rotorlink
from peer import PtyPeer
from rotorlink.board import Board
from rotorlink.errors import (
    NACK_EXCEPTIONS,
    BoardLost,
    CommandRefused,
    CommandTimeout,
    InvalidArgument,
    NoBoardAnswer,
    RefusedSafety,
)
from rotorlink.protocol.catalogue import CATALOGUE_HASH, ENUMS
from rotorlink.protocol.errors import CatalogueMismatch, FieldRangeError, UnknownMessageError
from rotorlink.transport import open_transport


def wait_for(cond: object, timeout: float = 2.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():  # type: ignore[operator]
            return
        time.sleep(0.01)
    raise AssertionError("condition not met in time")


def test_handshake_reads_identity_and_aligns_clock() -> None:
    with PtyPeer() as peer, rotorlink.connect(peer.path) as board:
        info = board.info
        assert info is not None
        assert info.firmware == "1.2.3"
        assert info.build_id == 0xDEADBEEF
        assert info.board_id == 0x0405
        assert info.platform == "HOST_EMULATOR"
        assert info.sensors == {"IMU"}
        assert info.image_state == "VALID"
        clock = board.clock
        assert clock is not None
        assert 1 <= clock.rounds <= 8
        assert 0 < clock.uncertainty_ns <= clock.rtt_ns
        # the peer's board clock read now, mapped to host time, lands within
        # the stated uncertainty plus the time between the two reads
        t0 = time.time_ns()
        board_now = peer.board_us()
        t1 = time.time_ns()
        mapped = clock.to_host_ns(board_now)
        assert t0 - clock.uncertainty_ns - 1000 <= mapped <= t1 + clock.uncertainty_ns + 1000
        names = [m.name for m in peer.received]
        assert names[:1] == ["HELLO_REQ"] and names.count("TIMESYNC_REQ") == 8


def test_a_lost_timesync_round_is_skipped_and_counted() -> None:
    # each dropped round waits out the timeout; an answered round must never be
    # counted lost, so the timeout is long against a peer thread a loaded machine
    # may starve (0.3 s once counted a third round lost); no background round and no
    # silence check meanwhile (the peer streams nothing)
    with PtyPeer(drop_timesync=2) as peer, \
            rotorlink.connect(peer.path, timeout=1.0, sync_interval=3600.0,
                              link_timeout=30.0) as board:
        assert board.clock is not None and 1 <= board.clock.rounds <= 6
        assert board.counters.timesync_lost == 2
        assert [m.name for m in peer.received].count("TIMESYNC_REQ") == 8


def test_a_board_that_never_answers_timesync_is_an_error() -> None:
    with (
        PtyPeer(ignore=frozenset({"TIMESYNC_REQ"})) as peer,
        pytest.raises(CommandTimeout, match="TIMESYNC_REQ"),
    ):
        rotorlink.connect(peer.path, timeout=0.1)


def test_catalogue_mismatch_names_both_hashes() -> None:
    with PtyPeer(catalogue_hash=0x12345678) as peer:
        with pytest.raises(CatalogueMismatch) as err:
            rotorlink.connect(peer.path)
        text = str(err.value)
        assert f"{CATALOGUE_HASH:#010x}" in text and "0x12345678" in text
        assert err.value.theirs_hash == 0x12345678


def test_version_mismatch_names_both_versions() -> None:
    with PtyPeer(version=2) as peer, pytest.raises(CatalogueMismatch, match=r"protocol 1 .*2"):
        rotorlink.connect(peer.path)


def test_silent_port_says_what_was_sent_and_that_nothing_came() -> None:
    with PtyPeer(answer=False) as peer:
        with pytest.raises(NoBoardAnswer) as err:
            rotorlink.connect(peer.path, timeout=0.6)
        text = str(err.value)
        assert f"no board answered on {peer.path}" in text
        assert "sent HELLO_REQ 3 times" in text
        assert "nothing came back" in text
        hello_req = peer.received[0]
        assert hello_req.name == "HELLO_REQ" and len(peer.received) == 3


def test_garbage_port_says_what_came_back() -> None:
    with PtyPeer(answer=False, garbage=b"OK\r\n\x00") as peer:
        with pytest.raises(NoBoardAnswer) as err:
            rotorlink.connect(peer.path, timeout=0.6)
        text = str(err.value)
        assert "15 bytes came back (first: 4f 4b 0d 0a 00" in text
        assert "messages: none" in text and "rejected frames: COBS 3" in text


@pytest.mark.parametrize("error", sorted(NACK_EXCEPTIONS))
def test_every_nack_raises_its_own_exception(error: str) -> None:
    code = ENUMS["nack_error"][error]
    detail = ENUMS["refuse_reason"]["SENSOR_UNHEALTHY"]
    with PtyPeer(nack={"CONFIG_IMU": (code, detail)}) as peer, rotorlink.connect(peer.path) as b:
        with pytest.raises(NACK_EXCEPTIONS[error]) as err:
            b.configure_imu(2000)
        e = err.value
        assert isinstance(e, CommandRefused)
        assert (e.error, e.error_name, e.detail) == (code, error, detail)
        assert e.command == "CONFIG_IMU"
        want = "SENSOR_UNHEALTHY" if error == "REFUSED_SAFETY" else f"field {detail}"
        assert e.detail_name == want
        assert f"NACK {error} ({code})" in str(e)


def test_refused_arm_reason_is_named() -> None:
    nack = {"ARM": (ENUMS["nack_error"]["REFUSED_SAFETY"], 3)}
    with (
        PtyPeer(nack=nack) as peer,
        rotorlink.connect(peer.path) as b,
        pytest.raises(RefusedSafety, match="detail MOTORS_NOT_DISARMED_VALUE"),
    ):
        b.arm()


def test_command_without_answer_times_out() -> None:
    with PtyPeer(ignore=frozenset({"TARE"})) as peer, rotorlink.connect(peer.path) as b:
        t = time.monotonic()
        with pytest.raises(CommandTimeout, match=r"TARE \(seq \d+\) got no ACK or NACK"):
            b.command("TARE", timeout=0.3, mask=1, samples=8)
        assert time.monotonic() - t >= 0.3  # it waited its timeout, then gave up


def test_bad_values_are_refused_before_sending() -> None:
    with PtyPeer() as peer, rotorlink.connect(peer.path) as b:
        before = len(peer.received)
        with pytest.raises(FieldRangeError, match=r"CONFIG_IMU\.odr_hz"):
            b.configure_imu(70000)
        with pytest.raises(UnknownMessageError):
            b.configure_stream("NOPE", 10)
        with pytest.raises(ValueError, match="channel 9"):
            b.set_outputs({9: 1500})
        with pytest.raises(ValueError, match="not acknowledged"):
            b.command("SET_OUTPUTS", mask=0, pulse_us=[0] * 8)
        with pytest.raises(InvalidArgument, match=r"'turbo' is not a output_kind \(one of "
                                                  r"SERVO, MOTOR, DISABLED\)"):
            b.configure_output(0, "turbo", 1000, 2000, 1000, 1000, 1000)
        with pytest.raises(InvalidArgument, match="'LIDAR' is not a sensor_bit"):
            b.configure_arming(["IMU", "LIDAR"])
        with pytest.raises(InvalidArgument, match="7 pulse widths given, 8 expected"):
            b.set_outputs([1500] * 7)
        assert len(peer.received) == before


def test_board_vanishing_mid_session_is_board_lost() -> None:
    peer = PtyPeer()
    board = rotorlink.connect(peer.path)
    sub = board.subscribe("IMU")
    peer.close()
    with pytest.raises(BoardLost, match="board lost"):
        sub.get(timeout=2.0)
    with pytest.raises(BoardLost):
        board.arm()
    board.close()
    assert not board.transport.is_open


def test_silent_board_mid_session_is_board_lost() -> None:
    with PtyPeer() as peer:
        board = rotorlink.connect(peer.path, link_timeout=0.8, sync_interval=0.1)
        peer.answer = False
        with pytest.raises(BoardLost, match=r"nothing valid received .* for 0\.\d s"):
            wait_for(lambda: board.check() or False, timeout=3.0)
        probes = [m for m in peer.received if m.name == "TIMESYNC_REQ"]
        assert len(probes) >= 8 + 5  # the reader kept probing the quiet link
        board.close()


def test_context_manager_disarms_and_closes_on_error() -> None:
    with PtyPeer() as peer:
        with pytest.raises(RuntimeError), rotorlink.connect(peer.path) as board:
            raise RuntimeError("user code failed")
        wait_for(lambda: any(m.name == "DISARM" for m in peer.received))
        assert not board.transport.is_open


def test_context_manager_disarms_on_keyboard_interrupt() -> None:
    with PtyPeer() as peer:
        with pytest.raises(KeyboardInterrupt), rotorlink.connect(peer.path) as board:
            raise KeyboardInterrupt
        wait_for(lambda: any(m.name == "DISARM" for m in peer.received))
        assert not board.transport.is_open


def test_samples_are_typed_unwrapped_and_counted() -> None:
    with PtyPeer() as peer, rotorlink.connect(peer.path) as board:
        anchor = board.clock.board_time_us  # type: ignore[union-attr]
        base = (anchor - 50) % (1 << 32)
        imu = board.subscribe("IMU")
        stamps = [(base + 20 * k) % (1 << 32) for k in range(100)]
        for t in stamps:
            peer.send("IMU", t_us=t, accel=[0, 0, -2048], gyro=[1, 2, 3], temp=0)
        got: list[rotorlink.Sample] = []
        wait_for(lambda: got.extend(imu.drain()) or len(got) == 100)
        expect = [anchor - 50 + 20 * k for k in range(100)]
        assert [s.t_board_us for s in got] == expect
        s = got[0]
        assert s.name == "IMU"
        assert s.msg.scaled("accel")[2] == pytest.approx(-9.80665)
        assert s.msg.gyro == (1, 2, 3)
        assert all(a.t_host_ns <= b.t_host_ns for a, b in itertools.pairwise(got))
        assert board.counters.by_message["IMU"] == 100


def test_u32_wrap_is_unwrapped_to_64_bits() -> None:
    with PtyPeer() as peer, rotorlink.connect(peer.path) as board:
        anchor = board.clock.board_time_us  # type: ignore[union-attr]
        wrap = (anchor // (1 << 32) + 1) * (1 << 32)
        imu = board.subscribe("IMU")
        # jump the peer's samples to just before the next wrap, then across it
        board._rx.anchor_on(wrap - 30)
        for t in (wrap - 20, wrap - 10, wrap, wrap + 10):
            peer.send("IMU", t_us=t % (1 << 32), accel=[0] * 3, gyro=[0] * 3, temp=0)
        got: list[rotorlink.Sample] = []
        wait_for(lambda: got.extend(imu.drain()) or len(got) == 4)
        assert [s.t_board_us for s in got] == [wrap - 20, wrap - 10, wrap, wrap + 10]


def test_sequence_gaps_and_queue_drops_are_counted() -> None:
    with PtyPeer() as peer, rotorlink.connect(peer.path) as board:
        sub = board.subscribe("RANGE", maxlen=5)
        for _ in range(3):
            peer.send("RANGE", t_us=1, distance=1000, quality=90, status=0)
        peer.encoder = type(peer.encoder)(first_seq=(peer.encoder.next_seq + 7) % 256)
        for _ in range(7):
            peer.send("RANGE", t_us=2, distance=1000, quality=90, status=0)
        wait_for(lambda: sub.received == 10)
        c = board.counters
        assert c.seq_gaps == 7
        assert c.queue_drops == 5 and sub.dropped == 5
        assert len(sub.drain()) == 5


def test_decode_errors_are_counted_by_kind() -> None:
    with PtyPeer() as peer, rotorlink.connect(peer.path) as board:
        good = peer.encoder.encode("RANGE", t_us=1, distance=1, quality=1, status=0)
        bad_crc = good[:-3] + bytes([good[-3] ^ 0x55]) + good[-2:]
        os.write(peer.master, bad_crc + b"\x01\x00" + good)
        wait_for(lambda: board.counters.by_message.get("RANGE") == 1)
        assert board.counters.decode_errors == {"CRC": 1, "TOO_SHORT": 1}


def test_frame_tap_sees_every_frame_and_chunk_tap_every_byte() -> None:
    with PtyPeer() as peer:
        board = Board(open_transport(peer.path), handshake=False)
        frames: list[bytes] = []
        chunks: list[bytes] = []
        board.add_tap(lambda f, t: frames.append(f))
        remove = board.add_tap(lambda c, t: chunks.append(c), frames=False)
        board.handshake()
        for i in range(50):
            peer.send("RANGE", t_us=i, distance=i, quality=0, status=0)
        wait_for(lambda: board.counters.by_message.get("RANGE") == 50)
        remove()
        assert all(f.endswith(b"\x00") and f.count(0) == 1 for f in frames)
        assert len(frames) == 1 + 8 + 50  # HELLO, TIMESYNC x8, RANGE x50
        assert b"".join(chunks) == b"".join(frames)
        assert board.transport.bytes_in == sum(map(len, chunks))
        board.close()


def test_failing_tap_is_removed_and_reraised() -> None:
    with PtyPeer() as peer, rotorlink.connect(peer.path) as board:
        def tap(frame: bytes, t: int) -> None:
            raise OSError("disk on fire")

        board.add_tap(tap)
        peer.send("RANGE", t_us=0, distance=0, quality=0, status=0)
        with pytest.raises(OSError, match="disk on fire"):
            wait_for(lambda: board.check() or False)
        assert board.counters.callback_errors == 1
        board.check()  # reported once


def test_stream_opened_mid_frame_is_skipped_not_an_error() -> None:
    with PtyPeer() as peer:
        t = open_transport(peer.path)
        frame = peer.encoder.encode("RANGE", t_us=1, distance=1, quality=1, status=0)
        # the handshake discards what the line holds when it starts; a reader
        # listening before it meets the tail of a frame sent before it listened
        board = Board(t, handshake=False)
        try:
            os.write(peer.master, frame[5:])
            wait_for(lambda: t.bytes_in >= len(frame) - 5)
            board.handshake()
            c = board.counters
            assert c.decode_errors == {}
            assert c.bytes_skipped == len(frame) - 5
            assert c.by_message["HELLO"] == 1
        finally:
            board.close()


def test_real_ctrl_c_in_a_script_disarms_and_closes() -> None:
    import signal
    import subprocess
    import sys

    script = (
        "import sys, time, rotorlink\n"
        "with rotorlink.connect(sys.argv[1]) as b:\n"
        "    print('connected', flush=True)\n"
        "    while True:\n"
        "        b.set_outputs({0: 1000})\n"
        "        time.sleep(0.01)\n"
    )
    with PtyPeer() as peer:
        proc = subprocess.Popen(
            [sys.executable, "-c", script, peer.path], stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True,
        )
        assert proc.stdout is not None and proc.stdout.readline().strip() == "connected"
        wait_for(lambda: any(m.name == "SET_OUTPUTS" for m in peer.received))
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=10)
        assert proc.returncode != 0 and "KeyboardInterrupt" in err
        names = [m.name for m in peer.received]
        assert "DISARM" in names
        assert names.index("DISARM") > names.index("SET_OUTPUTS")


def test_clock_fit_tracks_a_board_clock_that_runs_fast() -> None:
    # On a loaded host some round trips take milliseconds; each one's error
    # is bounded by half its rtt, and the fit weights by that bound and
    # states what it allows for the skew: the truth must lie inside it.
    true_ppm = 1e6 / 1.002 - 1e6  # -1996 ppm
    with PtyPeer(clock_rate=1.002) as peer:  # 2000 ppm fast
        board = rotorlink.connect(peer.path, sync_interval=0.1)
        try:
            assert board.clock.skew_ppm == 0.0 and board.clock.skew_bound_ppm == 0.0
            start = peer.board_us()
            for _ in range(600):  # until 2.5 s of board time hold fitted rounds
                time.sleep(0.1)
                clock = board.clock
                if clock.skew_bound_ppm > 0 and peer.board_us() - start >= 2_500_000:
                    break
            assert clock.rounds >= 3
            assert abs(clock.skew_ppm - true_ppm) <= clock.skew_bound_ppm + 1.0
            assert clock.skew_bound_ppm < 1000  # a bound that says something
            t0 = time.time_ns()
            mapped = clock.to_host_ns(peer.board_us())
            t1 = time.time_ns()
            elapsed_us = peer.board_us() - clock.board_time_us
            slack = clock.uncertainty_ns + clock.skew_bound_ppm * elapsed_us / 1000 + 1_000_000
            assert t0 - slack <= mapped <= t1 + slack
            assert clock.to_board_us(clock.to_host_ns(7_000_000_123)) == 7_000_000_123
        finally:
            board.close()


def test_fit_clock_recovers_offset_and_skew_exactly() -> None:
    from rotorlink.board import fit_clock

    # board clock: b = (host - 1e9) / 1000 * (1 + 50e-6); symmetric 40 us round trips
    points = []
    for i in range(20):
        mid = 1_000_000_000 + i * 500_000_000
        b = round((mid - 1_000_000_000) / 1000 * (1 + 50e-6)) + 3_000_000
        points.append((mid - 20_000, mid + 20_000, b))
    points.append((6_000_000_000, 6_900_000_000, 1))  # a slow round: ignored
    c = fit_clock(points)
    assert c.rounds == 20 and c.rtt_ns == 40_000
    assert c.skew_ppm == pytest.approx(-50, abs=0.5)  # host per board: 1/(1+50e-6)
    for mid, b in ((1_000_000_000, 3_000_000), (10_500_000_000, points[19][2])):
        assert abs(c.to_host_ns(b) - mid) < 2_000


def test_after_reboot_the_client_sends_nothing_more() -> None:
    with PtyPeer() as peer:
        board = rotorlink.connect(peer.path, sync_interval=0.1)
        board.reboot("BOOTLOADER")
        n = len(peer.received)
        assert peer.received[-1].name == "REBOOT"
        assert peer.received[-1].to_dict() == {"mode": 1, "magic": 0x544F4F42}
        time.sleep(0.5)
        board.close()
        time.sleep(0.1)
        assert len(peer.received) == n  # no TIMESYNC, no DISARM for the ROM to misread
