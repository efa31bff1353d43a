"""`fly --forward`: the flight's own link feeds a second PC through the
forwarder's code, one-way, while the control loop runs."""

from __future__ import annotations

import socket
import threading
from pathlib import Path

from rotorlink.fly import fly_sim
from rotorlink.fly.control import Command, PidController, Reference
from rotorlink.fly.estimator import State
from rotorlink.protocol import StreamDecoder
from rotorlink.protocol.message import Message

from tests.fly.conftest import short_mission


class StopsAfterTwoSeconds:
    """The default controller until its 100th step: a short flight that ends
    in the board's failsafe, long enough to see the forwarded stream."""

    def __init__(self) -> None:
        self.inner = PidController()
        self.calls = 0

    def reset(self) -> None:
        self.inner.reset()
        self.calls = 0

    def update(self, state: State, ref: Reference, dt: float) -> Command:
        self.calls += 1
        if self.calls == 100:
            raise RuntimeError("stop here")
        return self.inner.update(state, ref, dt)


def test_fly_forwards_its_own_link(tmp_path: Path) -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.2)
    got: list[bytes] = []
    stop = threading.Event()

    def listen() -> None:
        while not stop.is_set():
            try:
                got.append(rx.recv(65536))
            except TimeoutError:
                continue

    t = threading.Thread(target=listen, daemon=True)
    t.start()
    try:
        result = fly_sim(short_mission(tmp_path), tmp_path / "log", seed=2,
                         controller=StopsAfterTwoSeconds(),
                         forward_to=[f"127.0.0.1:{rx.getsockname()[1]}"])
    finally:
        stop.set()
        t.join(2)
        rx.close()
    assert result.outcome == "controller_error"
    dec = StreamDecoder()
    names = [ev.name for d in got for ev in dec.feed(d) if isinstance(ev, Message)]
    assert names.count("IMU") > 1000 and "OUTPUTS" in names and "STATUS" in names
    assert dec.counters()["crc_errors"] == 0
