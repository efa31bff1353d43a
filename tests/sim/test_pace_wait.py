"""Pacing on the host's frames, and how long it waits (`--pace-wait-s`): a
host that goes quiet holds board time within the lead for that long, then
the board runs free again (as a real board would)."""

from __future__ import annotations

import contextlib
import socket
import time

import pytest
from rotorlink import sim
from rotorlink.protocol import Encoder
from rotorlink.protocol.catalogue import CATALOGUE_HASH

LEAD_US = 20_000


def _send_frame(url: str) -> socket.socket:
    host, port = url.removeprefix("socket://").rsplit(":", 1)
    s = socket.create_connection((host, int(port)))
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


def test_pace_wait_must_be_positive() -> None:
    with pytest.raises(sim.SimError, match="--pace-wait-s"), \
            sim.launch(rig="still", extra_args=("--pace-wait-s", "0")):
        pass
