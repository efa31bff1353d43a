"""Reply priority and the REBOOT flush of the firmware core, run in the
emulator's engine in-process (the real core, drivers and host port behind
sim/engine's line-rate link at 921600 baud), measured in board time so the
figures do not depend on how busy this machine is (issue 12 item 2, issue
14 item 5). The C unit tests in test_core_app.c show the same on the host
port's paced UART; this shows the emulator a host talks to behaves so.

Board time of a reply: TIMESYNC carries board_time_us, the board clock when
the pass decoded the request; the reply's arrival is the board time of the
run chunk (one 250 us pass) after which the engine hands its last byte to
the link.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable

import pytest
from rotorlink.protocol import (
    CATALOGUE_HASH,
    PROTOCOL_VERSION,
    Encoder,
    Message,
    StreamDecoder,
    message_spec,
)
from rotorlink.protocol import messages as msgs
from rotorlink.sim import image as image_mod
from rotorlink.sim.lib import MODE_BOOTLOADER, MODE_FIRMWARE, Engine

TICK_US = 250
REBOOT_MAGIC = 0x544F4F42
TLM_IDS = range(0x10, 0x1A)
IMU_BATCH = 0x12
# the bound of board/core/core_cfg.h (CFG_LINK_UART_TLM_QUEUE) at 10 bits a byte
BYTE_US = 10e6 / 921600
TLM_QUEUE_US = 160 * BYTE_US


class Host:
    """A host on the engine's link that reads after every pass."""

    def __init__(self, eng: Engine) -> None:
        self.eng = eng
        self.enc = Encoder()
        self.dec = StreamDecoder()
        self.got: list[tuple[int, Message]] = []  # (board time read, message)

    def send(self, name: str, **fields: object) -> None:
        self.eng.link_rx(self.enc.encode(name, **fields))

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.eng.run(TICK_US)
            data = self.eng.link_tx()
            t = self.eng.time_us()
            for m in self.dec.feed(data):
                assert isinstance(m, Message), m
                self.got.append((t, m))

    def wait(self, pred: Callable[[Message], bool], max_steps: int = 4000) -> tuple[int, Message]:
        start = len(self.got)
        for _ in range(max_steps):
            for t, m in self.got[start:]:
                if pred(m):
                    return t, m
            start = len(self.got)
            self.step()
        raise AssertionError("no such message within the step budget")

    def command(self, name: str, **fields: object) -> Message:
        mid = message_spec(name).msg_id
        self.send(name, **fields)
        _, m = self.wait(lambda m: isinstance(m, msgs.ACK | msgs.NACK) and m.msg_id_ == mid)
        return m


@pytest.fixture
def host() -> Host:
    eng = Engine()
    eng.start("stand", 11)
    eng.flash_load(image_mod.default_image())  # as the runner does: a valid image boots
    h = Host(eng)
    h.step(400)  # 100 ms: boot, sensors up
    h.eng.link_rx(b"\0")
    h.send("HELLO_REQ", proto_version=PROTOCOL_VERSION, catalogue_hash=CATALOGUE_HASH)
    h.wait(lambda m: isinstance(m, msgs.HELLO) and m.session_open == 1)
    return h


def _streams(h: Host, rate: int) -> None:
    for mid in TLM_IDS:
        r = 4000 if mid == IMU_BATCH and rate else rate
        assert h.command("CONFIG_STREAMS", msg_id=mid, rate_hz=r).name == "ACK"


def _timesync_latencies(h: Host, n: int) -> list[int]:
    out = []
    for i in range(n):
        tag = 5000 + i
        h.send("TIMESYNC_REQ", host_time_ns=tag)
        def is_reply(m: Message, tag: int = tag) -> bool:
            return isinstance(m, msgs.TIMESYNC) and m.host_time_ns == tag

        t, m = h.wait(is_reply)
        assert isinstance(m, msgs.TIMESYNC)
        out.append(t - m.board_time_us)
        h.step(3 + i % 7)  # different phases against the telemetry
    return out


def test_timesync_waits_behind_at_most_the_telemetry_bound(host: Host) -> None:
    _streams(host, 1000)
    host.step(1200)  # 300 ms: the line is saturated
    lat = _timesync_latencies(host, 40)
    print(f"TIMESYNC latency in the emulator, every stream at max (board time): "
          f"median {statistics.median(lat):.0f} us, max {max(lat)} us")
    # telemetry bound + the 24-byte TIMESYNC, + one pass before the engine
    # moves its bytes and one for this host's read
    assert max(lat) <= TLM_QUEUE_US + 24 * BYTE_US + 2 * TICK_US
    st = [m for _, m in host.got if isinstance(m, msgs.STATUS)]
    assert st and st[-1].tx_dropped > 0  # telemetry is what was dropped


def test_catalogue_rates_drop_nothing(host: Host) -> None:
    gaps0 = host.dec.seq_gaps
    host.step(8000)  # 2 s at the catalogue's rates
    st = [m for _, m in host.got if isinstance(m, msgs.STATUS)]
    assert len(st) >= 19
    assert st[-1].tx_dropped == 0
    assert host.dec.seq_gaps == gaps0
    imu = sum(1 for _, m in host.got if m.name == "IMU")
    assert imu >= 1990


@pytest.mark.parametrize("mode", [0, 1])
def test_reboot_ack_reaches_the_link_before_the_reset(host: Host, mode: int) -> None:
    _streams(host, 1000)
    host.step(400)
    host.send("REBOOT", mode=mode, magic=REBOOT_MAGIC)
    mid = message_spec("REBOOT").msg_id
    boots0 = host.eng.stats()["boots"]
    start = len(host.got)
    t0 = host.eng.time_us()
    reset_at = None
    for _ in range(400):
        host.step()
        if host.eng.stats()["boots"] > boots0 or host.eng.mode() == MODE_BOOTLOADER:
            reset_at = host.eng.time_us()
            break
        assert host.eng.mode() == MODE_FIRMWARE
    assert reset_at is not None, "no reset within 100 ms"
    assert host.eng.mode() == (MODE_BOOTLOADER if mode else MODE_FIRMWARE)
    acks = [t for t, m in host.got[start:] if isinstance(m, msgs.ACK) and m.msg_id_ == mid]
    assert len(acks) == 1, "the REBOOT's ACK did not reach the link"
    assert acks[0] <= reset_at
    print(f"REBOOT mode {mode} in the emulator under full telemetry: ACK read "
          f"{acks[0] - t0} us after sending, reset by {reset_at - t0} us")
    # telemetry bound, TEXT and ACK, the 1 ms grace, a few passes
    assert reset_at - t0 <= 6000
