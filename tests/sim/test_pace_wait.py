"""The three ways board time waits for the host, and how long each waits:

- host pacing (default): a client with unread bytes holds board time within
  `--host-lead-ms` of its oldest unread byte; one that reads nothing for
  `--host-wait-s` (wall) counts as gone and the board runs on;
- pacing on the host's frames (fast modes, `--pace-lead-ms`): a host that
  sends frames holds board time within the lead of its last frame for
  `--pace-wait-s` after it, then the board runs free again (as a real board
  would) even if the host keeps reading;
- lockstep (`--lockstep-ms PERIOD`): each frame lets board time run exactly
  one period past where the last step ended, and board time holds there,
  with no timeout, for as long as the client stays connected."""

from __future__ import annotations

import contextlib
import random
import socket
import time

import pytest
from rotorlink import sim
from rotorlink.protocol import Encoder
from rotorlink.protocol.catalogue import CATALOGUE_HASH

LEAD_US = 20_000


def _connect(url: str) -> socket.socket:
    host, port = url.removeprefix("socket://").rsplit(":", 1)
    s = socket.create_connection((host, int(port)))
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return s


def _send_frame(url: str) -> socket.socket:
    s = _connect(url)
    s.sendall(b"\x00" + Encoder().encode("HELLO_REQ", proto_version=1,
                                         catalogue_hash=CATALOGUE_HASH))
    return s


def _drain(s: socket.socket, seconds: float) -> None:
    s.settimeout(0.05)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        with contextlib.suppress(TimeoutError):
            s.recv(65536)


@pytest.mark.parametrize(("wait_s", "held"), [(3.0, True), (0.25, False)])
def test_a_quiet_host_holds_board_time_for_the_pace_wait(wait_s: float, held: bool) -> None:
    with sim.launch(rig="still", seed=1, speed="max",
                    extra_args=("--pace-wait-s", str(wait_s))) as emu:
        s = _send_frame(emu.url)
        try:
            _drain(s, 0.3)  # the frame arrives; board time stops at its lead
            t0 = emu.board_time()
            _drain(s, 1.0)  # a quiet host, still connected and reading
            t1 = emu.board_time()
        finally:
            s.close()
    if held:
        assert t1 - t0 <= LEAD_US, (t0, t1)
    else:
        assert t1 - t0 > 10 * LEAD_US, (t0, t1)  # ran free after 0.25 s


@pytest.mark.parametrize(("wait_s", "held"), [("5", True), ("0.2", False)])
def test_a_client_that_reads_nothing_holds_the_board_for_the_host_wait(wait_s: str,
                                                                       held: bool) -> None:
    with sim.launch(rig="still", seed=1, speed="max",
                    extra_args=("--host-wait-s", wait_s)) as emu:
        s = _connect(emu.url)
        try:
            time.sleep(0.4)
            t0 = emu.board_time()
            time.sleep(1.0)
            t1 = emu.board_time()
            st = emu.stats()
        finally:
            s.close()
    if held:
        assert t1 == t0 and st["tcp_unread"] > 0, (t0, t1)
        assert st["host_lead_max_us"] <= LEAD_US
    else:
        assert t1 - t0 > 10 * LEAD_US, (t0, t1)


def test_lockstep_steps_one_period_per_frame_with_no_timeout() -> None:
    """Frames sent at random wall intervals, some two in one write: every
    step ends exactly at T0 + k * 20 ms, and board time holds there (here
    for up to 0.6 s of wall time, past the frame pacing's 0.25 s)."""
    enc = Encoder()
    frame = enc.encode("TIMESYNC_REQ", host_time_ns=0)
    rng = random.Random(7)
    with sim.launch(rig="still", seed=2, speed="max",
                    extra_args=("--lockstep-ms", "20", "--wait-client", "--no-pty")) as emu:
        s = _connect(emu.url)
        try:
            s.sendall(frame)
            emu.wait_board_time(LEAD_US)
            _drain(s, 0.1)
            target = emu.stats()["lockstep_until_us"]
            assert target == emu.board_time()  # the first step's end, where it holds
            seen = []
            for _ in range(25):
                k = 2 if rng.random() < 0.3 else 1
                s.sendall(frame * k)
                target += k * 20_000
                while emu.board_time() < target:
                    _drain(s, 0.002)
                _drain(s, rng.choice((0.0, 0.01, 0.6 if len(seen) < 2 else 0.05)))
                seen.append(emu.board_time() - target)
            st = emu.stats()
        finally:
            s.close()
        emu.wait_board_time(target + 200_000)  # the client left: the board runs on
    assert seen == [0] * 25, seen
    assert st["lockstep_until_us"] == target


@pytest.mark.parametrize("args", [("--pace-wait-s", "0"), ("--host-wait-s", "0"),
                                  ("--host-lead-ms", "0"), ("--lockstep-ms", "-1")])
def test_waits_and_leads_must_be_positive(args: tuple[str, str]) -> None:
    with pytest.raises(sim.SimError, match=args[0]), sim.launch(rig="still", extra_args=args):
        pass


def test_wait_client_counts_the_connect_as_the_first_frame() -> None:
    """With --wait-client, board time starts at the client's connect and, in a
    fast mode with frame pacing, runs at most the lead past it until the
    client's first frame (here held 0.5 s of wall time without one: at speed
    max a free board would have run hundreds of board seconds). Then the first
    frame lets it run on: where a lockstep flight's set-up starts no longer
    depends on how long the host took to send its HELLO_REQ."""
    with sim.launch(rig="still", seed=3, speed="max", strict_wall=True,
                    extra_args=("--wait-client", "--no-pty", "--pace-wait-s", "3600")) as emu:
        s = _connect(emu.url)
        try:
            _drain(s, 0.5)
            held = emu.board_time()
            s.sendall(b"\x00" + Encoder().encode("TIMESYNC_REQ", host_time_ns=0))
            emu.wait_board_time(held + LEAD_US)
        finally:
            s.close()
    assert 0 < held <= LEAD_US + 1000, held
