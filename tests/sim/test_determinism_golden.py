"""A seed's bytes, pinned: the telemetry byte stream of each rig for a fixed
scenario, hashed and compared with a golden SHA-256 committed here.

The scenario runs the C engine in this process (no pty, no wall clock, no
host pacing: board time moves only by sim_run), so the stream depends on the
seed, the image and the firmware alone. It covers idle stretches (the main
loop sleeping between events), a host session (HELLO_REQ), outputs commanded
and then abandoned (the link-loss hold at 100 ms and failsafe at 300 ms after
the last SET_OUTPUTS) and ARM on the rigs with motors.

The golden hashes are to be regenerated deliberately, and only when the
firmware's output legitimately changes (a new field, a new message, a changed
default rate, a model fix): run this file with ROTORLINK_PRINT_GOLDEN=1 (the
test then prints the new digests and still fails), paste them below, and say
in the commit why the bytes changed. An optimisation of the main loop or of
the emulator (the idle wait, skipped idle passes) must never need that.
"""

from __future__ import annotations

import hashlib
import os

import pytest
from rotorlink.protocol import CATALOGUE_HASH, PROTOCOL_VERSION, Encoder, StreamDecoder
from rotorlink.sim import image
from rotorlink.sim.lib import Engine, build

ARM_MAGIC = 0x214D5241
CHUNK_US = 250  # observe the stream at the pass grid, so event times are exact

GOLDEN = {
    "still": "0fc18721b42b86181da3fb37eafee2b1513e121f4270b695d245ef5d5de4290d",
    "stand": "b4a31e91805b47593c9904bdd7db35ed8fc07ca43ee055baf1b4b94118712d9c",
    "coaxial": "a66dd672ab264604d3b742ab8540aece1b9be9e2e57f8162b4a925bdf317af56",
}
GOLDEN_EVENTS: dict[str, dict[str, int]] = {
    "still": {"status_stage0": 0, "hold": 102500, "status_stage1": 900, "failsafe": 302500,
              "status_stage2": 1100},
    "stand": {"status_stage0": 0, "ACK": 600350, "hold": 102350, "status_stage1": 900,
              "failsafe": 302600, "status_stage2": 1100},
    "coaxial": {"status_stage0": 0, "ACK": 600500, "hold": 102500, "status_stage1": 900,
                "failsafe": 302500, "status_stage2": 1100},
}


@pytest.fixture(scope="module")
def engine() -> Engine:
    build()
    return Engine(build_first=False)


def _scenario(eng: Engine, rig: str, seed: int) -> tuple[str, dict[str, int]]:
    """(SHA-256 of every board-to-host byte, board times of the events)."""
    eng.start(rig, seed)
    eng.flash_load(image.default_image())
    enc = Encoder()
    dec = StreamDecoder()
    h = hashlib.sha256()
    events: dict[str, int] = {}
    sent_outputs_last = 605_000 + 19 * 5000  # the last SET_OUTPUTS of the plan
    neutral = (1000, 1000, 1500, 1500, 1500, 1500, 1500, 1500)
    # board time (us) -> frames the host sends then
    plan: dict[int, list[bytes]] = {
        200_000: [b"\0" + enc.encode("HELLO_REQ", proto_version=PROTOCOL_VERSION,
                                     catalogue_hash=CATALOGUE_HASH)],
    }
    for k in range(40):  # 40 SET_OUTPUTS 5 ms apart, then ARM, then 20 more
        plan.setdefault(400_000 + k * 5000, []).append(
            enc.encode("SET_OUTPUTS", mask=0xFF, pulse_us=neutral))
    if rig != "still":
        plan.setdefault(600_000, []).append(enc.encode("ARM", magic=ARM_MAGIC))
    for k in range(20):
        plan.setdefault(605_000 + k * 5000, []).append(
            enc.encode("SET_OUTPUTS", mask=0xFF, pulse_us=neutral))
    end_us = 2_500_000
    while eng.time_us() < end_us:
        now = eng.time_us()
        for t in sorted(k for k in plan if k <= now):  # a pass's bit-banging may overrun the grid
            for f in plan.pop(t):
                eng.link_rx(f)
        eng.run(CHUNK_US)
        data = eng.link_tx()
        h.update(data)
        for m in dec.feed(data):
            name = getattr(m, "name", "")
            if name == "TEXT":
                text = bytes(m.text).decode(errors="replace") if not isinstance(m.text, str) \
                    else m.text
                key = ("hold" if "holding" in text else "failsafe" if "failsafe outputs" in text
                       else None)
                if key and key not in events:
                    events[key] = eng.time_us() - sent_outputs_last
            elif name in ("ACK", "NACK") and name not in events:
                events[name] = eng.time_us()
            elif name == "STATUS" and f"status_stage{m.failsafe}" not in events:
                events[f"status_stage{m.failsafe}"] = m.uptime_ms
    return h.hexdigest(), events


@pytest.mark.parametrize("rig", ["still", "stand", "coaxial"])
def test_a_seed_gives_the_golden_bytes(engine: Engine, rig: str) -> None:
    digest, events = _scenario(engine, rig, 1)
    if os.environ.get("ROTORLINK_PRINT_GOLDEN"):
        print(f"\n    {rig!r}: {digest!r},  events {events}")
        pytest.fail("ROTORLINK_PRINT_GOLDEN is set: digests printed, not checked")
    # link loss: the hold 100 ms and the failsafe 300 ms after the last
    # SET_OUTPUTS, as the host sees the TEXT arrive (after the telemetry
    # queued ahead of it and its own time on the wire)
    if "hold" in events:
        assert 100_000 <= events["hold"] <= 104_000, events
        assert 300_000 <= events["failsafe"] <= 304_000, events
    assert events == GOLDEN_EVENTS[rig], events
    assert digest == GOLDEN[rig], f"{rig}: the bytes of seed 1 changed ({digest})"


def test_run_to_run_and_seed_to_seed(engine: Engine) -> None:
    a, ev_a = _scenario(engine, "stand", 7)
    b, ev_b = _scenario(engine, "stand", 7)
    c, _ = _scenario(engine, "stand", 8)
    assert a == b and ev_a == ev_b
    assert c != a


@pytest.mark.parametrize("rig", ["still", "stand", "coaxial"])
def test_idle_passes_are_skipped(engine: Engine, rig: str) -> None:
    """The speed-up behind the golden bytes: a firmware waiting in
    hal_wait_until is not run, so about half of the 250 us grid passes
    (4,000 a second) never execute app_poll, and every grid pass is either
    run or counted as skipped."""
    eng = engine
    eng.start(rig, 1)
    eng.flash_load(image.default_image())
    eng.run(500_000)
    s0 = eng.stats()
    eng.run(2_000_000)
    s1 = eng.stats()
    polls = s1["polls"] - s0["polls"]
    skips = s1["idle_skips"] - s0["idle_skips"]
    assert polls + skips == pytest.approx(8000, abs=20)
    assert polls < 0.65 * 8000, (polls, skips)
    assert polls > 2000  # the IMU's data-ready alone wakes it 1,000 times a second


# The link faults, pinned the same way: the board->host queue keeps its byte
# times per run of bytes (issue 15), and only under link faults (latency and
# jitter, corruption, drops, a baud mismatch) do those times differ from the
# moment a byte leaves the line, so the scenario above cannot see them. The
# hash covers each call's byte count too, so a byte delivered one call early
# or late changes it. Golden computed with the library before that change
# (commit 541d5a6, one stored time per byte) and unchanged since.
FAULTED_GOLDEN = "17001560a8f30734e4d9eb1ec2c10cbf4b54252c7188fc4440e08ff221ce8372"
FAULTED_CHUNKS_US = (250, 777, 1234, 90, 5000)
# board time (us) -> (fault kind, on, a, b, c, d); kinds as in sim_api.h
FAULTED_PLAN: dict[int, list[tuple[int, bool, float, float, float, float]]] = {
    300_000: [(3, True, 2.0, 3.0, 0, 0)],            # latency 2 ms, jitter 3 ms
    700_000: [(1, True, 0.02, 1, 0, 2)],             # + insertions board->host
    1_000_000: [(3, False, 0, 0, 0, 0), (1, True, 0.01, 3, 5, 0)],  # bursts, no latency
    1_300_000: [(1, False, 0, 0, 0, 0), (2, True, 1.03, 0, 0, 0)],  # 3 % baud mismatch
    1_600_000: [(2, False, 0, 0, 0, 0), (0, True, 2, 0, 0, 0)],     # board->host dropped
    1_700_000: [(0, False, 0, 0, 0, 0), (3, True, 0.5, 0.5, 0, 0)],
}


def _faulted_scenario(eng: Engine, seed: int) -> str:
    eng.start("stand", seed)
    eng.flash_load(image.default_image())
    enc = Encoder()
    hello = b"\0" + enc.encode("HELLO_REQ", proto_version=PROTOCOL_VERSION,
                               catalogue_hash=CATALOGUE_HASH)
    plan = dict(FAULTED_PLAN)
    h = hashlib.sha256()
    calls = 0
    while eng.time_us() < 2_200_000:
        now = eng.time_us()
        for t in sorted(k for k in plan if k <= now):
            for kind, on, a, b, c, d in plan.pop(t):
                eng.fault(kind, on, a, b, c, d)
        if calls % 400 == 0:  # a host talking now and then, through the same faults
            eng.link_rx(hello)
        eng.run(FAULTED_CHUNKS_US[calls % len(FAULTED_CHUNKS_US)])
        data = eng.link_tx()
        h.update(len(data).to_bytes(4, "little"))
        h.update(data)
        calls += 1
    st = eng.stats()
    for k in ("link_bytes_out", "link_corrupted", "link_dropped", "link_queue_dropped"):
        h.update(f"{k}={st[k]:.0f};".encode())
    return h.hexdigest()


def test_a_seed_gives_the_golden_bytes_through_link_faults(engine: Engine) -> None:
    digest = _faulted_scenario(engine, 2)
    if os.environ.get("ROTORLINK_PRINT_GOLDEN"):
        print(f"\n    faulted: {digest!r}")
        pytest.fail("ROTORLINK_PRINT_GOLDEN is set: digests printed, not checked")
    st = engine.stats()
    assert st["link_corrupted"] > 0 and st["link_dropped"] > 0, st  # the faults acted
    assert digest == FAULTED_GOLDEN, f"the bytes of seed 2 through link faults changed ({digest})"
