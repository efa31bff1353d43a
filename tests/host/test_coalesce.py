"""The reader's pause between reads (read coalescing), shown by behaviour.

While nobody waits for an answer, the Board's reader lets bytes gather
between reads: `rx_coalesce` (5 ms) while a subscription is open, its
samples' latency bound; `rx_coalesce_unwatched` (20 ms) while only taps
(a recorder such as `rotorlink log`) or nobody consume, since a wake-up
costs more than decoding a read. A command's wait ends any pause at once.

The pauses here are made an hour long, so what the reader does is
unmistakable without measuring time: a frame written during an hour's
pause is not delivered until something wakes the reader, and one written
while a 5 ms pause applies is. The negative checks wait 0.3 s: a slow
machine can only make them pass more surely, never fail.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Iterator

import pytest
import rotorlink
from peer import PtyPeer
from rotorlink.board import Board, _Wake
from rotorlink.rx import RxBatch

HOUR = 3600.0
HANG_GUARD_S = 120.0
"""Condition waits below end when the condition holds; this only stops a hang."""
QUIET_LOOK_S = 0.3
"""How long a frame must stay undelivered to count as held by the pause."""


def imu(peer: PtyPeer, t_us: int) -> None:
    peer.send("IMU", t_us=t_us, accel=[1, 2, 3], gyro=[4, 5, 6], temp=7)


def until(cond: object, what: str) -> None:
    end = time.monotonic() + HANG_GUARD_S
    while not cond():  # type: ignore[operator]
        assert time.monotonic() < end, f"hang guard: {what}"
        time.sleep(0.005)


@pytest.fixture
def peer() -> Iterator[PtyPeer]:
    with PtyPeer() as p:
        yield p


def _board(peer: PtyPeer, coalesce: float, unwatched: float) -> Board:
    # no background TIMESYNC and a long watchdog: the reader's turns are the test's
    return rotorlink.connect(peer.path, sync_interval=HOUR, link_timeout=HOUR,
                             rx_coalesce=coalesce, rx_coalesce_unwatched=unwatched)


def _in_pause(board: Board) -> bool:
    """The reader thread sits in its coalescing pause now (its innermost
    Python frame is `_Wake.wait`)."""
    frame = sys._current_frames().get(board._reader.ident or -1)
    return frame is not None and frame.f_code is _Wake.wait.__code__


def _imu_times(batches: list[RxBatch]) -> list[int]:
    return [m.field("t_us") for b in list(batches) for m in b.messages if m.name == "IMU"]


def test_a_recorder_alone_lets_bytes_gather_until_a_command_wakes_the_reader(
        peer: PtyPeer) -> None:
    with _board(peer, 0.005, HOUR) as board:
        batches: list[RxBatch] = []
        board.add_batch_tap(batches.append)
        imu(peer, 1)
        board.disarm()  # a waiter: the reader reads at once
        until(lambda: _imu_times(batches) == [1], "the first IMU reaches the tap")
        # The pause follows a read that nobody waited on. The disarm's waiter may
        # still have counted when its ACK was read; then IMU 2's read starts the
        # pause. Either way the reader is seen in it before IMU 3 is written.
        imu(peer, 2)
        until(lambda: _in_pause(board), "the reader pauses after a read nobody waited on")
        imu(peer, 3)
        time.sleep(QUIET_LOOK_S)
        assert 3 not in _imu_times(batches), "no subscription: the reader should have paused"
        assert _in_pause(board)
        board.disarm()
        until(lambda: _imu_times(batches) == [1, 2, 3], "the command's wait wakes the reader")
        assert board.counters.frames_ok >= 2


def test_an_open_subscription_bounds_the_pause_by_rx_coalesce(peer: PtyPeer) -> None:
    with _board(peer, 0.005, HOUR) as board, board.subscribe("IMU") as sub:
        board.disarm()  # the subscription is in place; any pause started before ends here
        imu(peer, 1)
        first = sub.get(timeout=HANG_GUARD_S)
        assert first is not None and first.msg.field("t_us") == 1
        imu(peer, 2)  # no command now: only the 5 ms pause stands between
        second = sub.get(timeout=HANG_GUARD_S)
        assert second is not None and second.msg.field("t_us") == 2


def test_rx_coalesce_zero_turns_the_unwatched_pause_off_too(peer: PtyPeer) -> None:
    # the forwarder's setting: its taps are live, not a recorder's
    with _board(peer, 0.0, HOUR) as board:
        batches: list[RxBatch] = []
        board.add_batch_tap(batches.append)
        board.disarm()
        for t in (1, 2, 3):
            imu(peer, t)
            until(lambda t=t: _imu_times(batches)[-1:] == [t],  # type: ignore[misc]
                  f"IMU {t} reaches the tap without a command")


def test_closing_ends_an_hour_long_pause_at_once(peer: PtyPeer) -> None:
    board = _board(peer, HOUR, HOUR)
    board.add_batch_tap(lambda batch: None)
    imu(peer, 1)
    board.disarm()
    reader = board._reader
    board.close()
    assert not reader.is_alive(), "close() waits for the reader; the pause must not hold it"


def test_wake_before_the_wait_ends_it_at_once_and_is_consumed() -> None:
    w = _Wake()
    assert w.wait(0.0) is False
    w.set()
    w.set()  # a second nudge before the wait is one nudge
    assert w.wait(HOUR) is True
    assert w.wait(0.01) is False


def test_wake_from_another_thread_ends_a_long_wait() -> None:
    w = _Wake()
    got: list[bool] = []
    t = threading.Thread(target=lambda: got.append(w.wait(HOUR)))
    t.start()
    w.set()
    t.join(timeout=HANG_GUARD_S)
    assert got == [True]
