"""The Board client's suite, run over every transport against the emulator
(python-can's back2back way: one test class, one subclass per transport).

pty, socket:// and CAN udp_multicast are the emulator's own endpoints; UDP
and CAN virtual (an in-process bus) go through tests/host/bridge.py, which
relays between the emulator's TCP link and the endpoint in a thread."""

from __future__ import annotations

import itertools
import os
import statistics
import time
from collections.abc import Iterator
from typing import Any, ClassVar

import pytest
import rotorlink
from bridge import Bridge
from rotorlink.board import Board
from rotorlink.errors import BadMagic, CommandRefused, OutOfRange

MOTOR = (0, "MOTOR", 1000, 2000, 1000, 1000, 1000)


def wait_status(board: Board, pred: Any, timeout: float = 30.0) -> Any:
    """The first STATUS that matches `pred`. The cap only stops a broken run:
    a host-paced emulator's board time moves as fast as a loaded host reads."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        st = board.status
        if st is not None and pred(st):
            return st
        board.check()
        time.sleep(0.02)
    raise AssertionError(f"STATUS never matched; last {board.status}")


class BoardSuite:
    """Every transport runs these."""

    transport: ClassVar[str]
    moves_outputs: ClassVar[bool] = True
    """False on real hardware: tests that arm or drive outputs are skipped."""

    def _may_move_outputs(self) -> None:
        if not self.moves_outputs:
            pytest.skip("would arm a real board and move its outputs")

    @pytest.fixture
    def url(self, still: Any) -> Iterator[str]:
        """Each transport's subclass overrides this with its own link to the emulator."""
        raise TypeError(f"{type(self).__name__} must provide the `url` fixture of its transport")

    @pytest.fixture
    def board(self, url: str) -> Iterator[Board]:
        with rotorlink.connect(url, timeout=2.0) as b:
            yield b

    def test_handshake_and_clock(self, board: Board) -> None:
        assert board.info is not None
        assert board.info.platform == "HOST_EMULATOR"
        assert board.info.session_open
        assert board.clock is not None
        assert 0 < board.clock.uncertainty_ns < 50_000_000

    def test_imu_stream_is_typed_and_timestamped(self, board: Board) -> None:
        with board.subscribe("IMU") as imu:
            samples = []
            while len(samples) < 300:
                s = imu.get(timeout=30.0)
                assert s is not None, "IMU stream stopped"
                samples.append(s)
        stamps = [s.t_board_us for s in samples]
        steps = [b - a for a, b in itertools.pairwise(stamps)]
        assert all(d > 0 for d in steps)
        assert statistics.median(steps) == pytest.approx(1000, rel=0.05)  # 1 kHz default
        az = statistics.median(s.msg.scaled("accel")[2] for s in samples)
        assert az == pytest.approx(-9.80665, abs=0.3)
        # Host receive times never go back, whatever the load
        host = [s.t_host_ns for s in samples]
        assert all(b >= a for a, b in itertools.pairwise(host))
        # Board time mapped to host time precedes the host's receive time (a
        # sample is received after it was stamped), within the fit's error. That
        # holds for a crystal, not for an emulator: host-paced, its clock holds
        # while the host lags and runs faster to catch up, so no fit maps it to
        # wall time within a bound a loaded machine keeps (-235 ms seen against a
        # fit made right after the samples). The mapping itself is checked
        # against a scripted crystal clock in test_board_peer.py.
        if self.transport == "hardware":
            clock = board.timesync()
            recent = samples[-20:]
            lag = statistics.median(s.t_host_ns - clock.to_host_ns(s.t_board_us)
                                    for s in recent)
            assert lag > -clock.uncertainty_ns - 100_000_000, (lag, clock)

    def test_stream_rate_is_configurable(self, board: Board) -> None:
        board.configure_stream("IMU", 100)
        try:
            with board.subscribe("IMU") as imu:
                # the ACK overtakes telemetry the board queued before it: skip
                # samples until the new rate's spacing shows, then take 50 by count
                got = [imu.get(timeout=30.0)]
                while True:
                    s = imu.get(timeout=30.0)
                    assert s is not None and got[-1] is not None, "IMU stream stopped"
                    assert s.t_board_us is not None and got[-1].t_board_us is not None
                    if s.t_board_us - got[-1].t_board_us > 5000:
                        break
                    got.append(s)
                rest = [s]
                while len(rest) < 51:
                    s = imu.get(timeout=30.0)
                    assert s is not None, "IMU stream stopped"
                    rest.append(s)
            span = rest[-1].t_board_us - rest[0].t_board_us  # type: ignore[operator]
            assert span / 50 == pytest.approx(10_000, rel=0.1)  # 100 Hz
        finally:
            board.configure_stream("IMU", 1000)

    def test_acks_and_named_nacks(self, board: Board) -> None:
        self._may_move_outputs()
        board.configure_output(*MOTOR)
        board.configure_failsafe(100, 300)
        with pytest.raises(OutOfRange) as err:
            board.configure_output(1, "SERVO", 2000, 1000, 1500, 1500, 1500)
        assert err.value.error_name == "OUT_OF_RANGE"
        with pytest.raises(BadMagic):
            board.command("ARM", magic=0x12345678)

    def test_arm_then_link_loss_failsafe(self, board: Board) -> None:
        self._may_move_outputs()
        board.configure_output(*MOTOR)
        board.configure_failsafe(100, 300)
        board.set_outputs({0: 1000})
        board.arm()  # its ACK says the board armed
        events0 = board.status.failsafe_events if board.status is not None else 0
        board.set_outputs({0: 1200})
        # stop streaming: the board's dead-man disarms it by itself (after 300 ms
        # of board time: a STATUS showing it armed may never come on a loaded host)
        st = wait_status(board, lambda st: st.arm_state == 0 and st.failsafe_events > events0)
        assert st.failsafe_events >= 1

    def test_disarmed_on_exit(self, url: str) -> None:
        self._may_move_outputs()
        with rotorlink.connect(url, timeout=2.0) as b:
            b.configure_output(*MOTOR)
            b.set_outputs({0: 1000})
            b.arm()  # its ACK says the board armed
            b.set_outputs({0: 1100})
        with rotorlink.connect(url, timeout=2.0) as b:
            st = wait_status(b, lambda st: True)
            assert st.arm_state == 0

    def test_no_host_side_losses(self, board: Board) -> None:
        with board.subscribe("*") as sub:
            got = []
            # by count, not by wall time: a loaded machine's emulator is slower
            while len(got) < 1200:  # about 1 s of the board's streams
                s = sub.get(timeout=5.0)
                assert s is not None, f"the streams stopped after {len(got)} messages"
                got.append(s)
        c = board.counters
        assert c.decode_errors == {} and c.seq_gaps == 0 and c.queue_drops == 0
        assert board.status is not None and board.status.crc_errors == 0

    def test_refused_arm_without_outputs_names_reason(self, board: Board) -> None:
        self._may_move_outputs()
        board.configure_output(*MOTOR)
        board.set_outputs({0: 1500})  # motor not at its disarmed value
        with pytest.raises(CommandRefused) as err:
            board.arm()
        assert err.value.error_name == "REFUSED_SAFETY"
        assert err.value.detail_name == "MOTORS_NOT_DISARMED_VALUE"


class TestPty(BoardSuite):
    transport = "pty"

    @pytest.fixture
    def url(self, still: Any) -> Iterator[str]:
        yield still.pty


class TestSocket(BoardSuite):
    transport = "socket"

    @pytest.fixture
    def url(self, still: Any) -> Iterator[str]:
        yield still.url


class TestUdp(BoardSuite):
    transport = "udp"

    @pytest.fixture
    def url(self, still: Any) -> Iterator[str]:
        with Bridge(still.url, "udp") as bridge:
            yield bridge.url


class TestCanVirtual(BoardSuite):
    transport = "can-virtual"

    @pytest.fixture
    def url(self, still: Any, request: pytest.FixtureRequest) -> Iterator[str]:
        with Bridge(still.url, f"can://virtual/rl-{request.node.name[:20]}") as bridge:
            yield bridge.url


class TestCanUdpMulticast(BoardSuite):
    """The emulator's own CAN endpoint on python-can's udp_multicast bus:
    the board's side in another process, as on a real bus."""

    transport = "can-udp_multicast"

    @pytest.fixture(scope="class")
    @classmethod
    def can_emu(cls) -> Iterator[Any]:
        from rotorlink import sim

        group = f"239.74.{os.getpid() % 200 + 20}.{os.getpid() // 200 % 250 + 1}"
        with sim.launch(
            rig="still", seed=4, speed="real", extra_args=("--can", f"udp_multicast:{group}")
        ) as emu:
            yield emu

    @pytest.fixture
    def url(self, can_emu: Any) -> Iterator[str]:
        assert can_emu.can == {"interface": "udp_multicast", "channel": can_emu.can["channel"]}
        yield f"can://udp_multicast/{can_emu.can['channel']}"


@pytest.mark.hardware
class TestHardware(BoardSuite):
    """A real board, opted in with `--hardware URL` (never required). Only
    the tests that leave the outputs alone run."""

    transport = "hardware"
    moves_outputs = False

    @pytest.fixture
    def url(self, request: pytest.FixtureRequest) -> Iterator[str]:
        url = request.config.getoption("--hardware", default=None)
        if not url:
            pytest.skip("no board: pass --hardware URL to run on real hardware")
        yield url
