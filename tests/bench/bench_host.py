"""Host benchmarks (issue 5), run by `make bench` (target bench-host).

1. Command round trip: CONFIG_FAILSAFE (a SET answered by ACK) through the
   Board client to the emulator on a pty, median and p99, against the raw
   pty round trip (32 bytes to an echo process and back) measured in the
   same run; the ratio is the cost of the client + emulator. Measured with
   the default telemetry flowing and again with every stream off, since an
   ACK queues behind telemetry on a 921600-baud link.
2. Telemetry intake at full stream rates (IMU 1 kHz, load cells 80 Hz,
   sonar 20 Hz, GPS and STATUS 10 Hz, and the rig's other default streams)
   on the stand rig: host CPU share (process CPU time / wall time) of the
   Board client receiving every sample through a subscription, and the drops
   (host sequence gaps, decode errors, queue drops, board tx_dropped), whose
   goal is zero; then again with the IMU at 4 kHz, sent as IMU_BATCH.
"""

from __future__ import annotations

import os
import select
import statistics
import subprocess
import sys
import time

import rotorlink
from rotorlink import sim
from rotorlink.protocol.catalogue import MESSAGES

ROUNDS = 2000
WARMUP = 100
RAW_BYTES = 32
INTAKE_SECONDS = 10.0

_ECHO = r"""
import os, sys, tty
fd = os.open(sys.argv[1], os.O_RDWR | os.O_NOCTTY)
tty.setraw(fd)
print("ready", flush=True)
while True:
    data = os.read(fd, 4096)
    if not data:
        break
    os.write(fd, data)
"""


def percentile(values: list[float], p: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, round(p / 100 * (len(s) - 1)))]


def raw_pty_round_trip(rounds: int) -> list[float]:
    """32 bytes to an echo process over a pty and back, seconds each."""
    import tty

    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    proc = subprocess.Popen(
        [sys.executable, "-c", _ECHO, os.ttyname(slave)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    msg = bytes(range(1, RAW_BYTES + 1))
    times = []
    try:
        for i in range(rounds + WARMUP):
            t0 = time.perf_counter()
            os.write(master, msg)
            got = b""
            while len(got) < RAW_BYTES:
                select.select([master], [], [], 1.0)
                got += os.read(master, 4096)
            dt = time.perf_counter() - t0
            if i >= WARMUP:
                times.append(dt)
    finally:
        proc.kill()
        proc.wait()
        os.close(master)
        os.close(slave)
    return times


def _round_trips(b: rotorlink.Board, rounds: int) -> list[float]:
    times = []
    for i in range(rounds + WARMUP):
        t0 = time.perf_counter()
        b.configure_failsafe(100, 300)
        dt = time.perf_counter() - t0
        if i >= WARMUP:
            times.append(dt)
    return times


def command_round_trip(rounds: int) -> tuple[list[float], list[float]]:
    """Round trips with the default telemetry flowing, then with every
    stream off (the ACK then never queues behind telemetry on the link)."""
    with sim.launch(rig="still", seed=1, speed="real") as emu, rotorlink.connect(emu.pty) as b:
        busy = _round_trips(b, rounds)
        for name, spec in MESSAGES.items():
            if spec.rate_hz:
                b.configure_stream(name, 0)
        time.sleep(0.3)
        quiet = _round_trips(b, rounds)
        return busy, quiet


def intake(seconds: float, imu_odr: int | None = None) -> None:
    label = "intake" if imu_odr is None else f"intake, IMU at {imu_odr} Hz as IMU_BATCH"
    with sim.launch(rig="stand", seed=1, speed="real") as emu, rotorlink.connect(emu.pty) as b:
        for name, hz in (("IMU", 1000), ("LOADCELL", 80), ("RANGE", 20), ("GPS", 10),
                         ("STATUS", 10)):
            b.configure_stream(name, hz)
        if imu_odr is not None:
            b.configure_imu(imu_odr)
        time.sleep(0.5)
        sub = b.subscribe("*", maxlen=1_000_000)
        sub.drain()
        st0 = b.status
        c0 = b.counters
        w0, p0 = time.perf_counter(), time.process_time()
        received = 0
        by_name: dict[str, int] = {}
        end = w0 + seconds
        while time.perf_counter() < end:
            s = sub.get(timeout=0.5)
            if s is None:
                continue
            received += 1
            by_name[s.name] = by_name.get(s.name, 0) + 1
        wall, cpu = time.perf_counter() - w0, time.process_time() - p0
        c1 = b.counters
        st1 = b.status
        sub.close()
    assert st0 is not None and st1 is not None
    gaps = c1.seq_gaps - c0.seq_gaps
    errors = c1.errors - c0.errors
    qdrops = c1.queue_drops - c0.queue_drops
    tx_drop = (st1.tx_dropped - st0.tx_dropped) & 0xFFFF
    drops = gaps + errors + qdrops + tx_drop
    rates = ", ".join(f"{n} {v / wall:.0f}/s" for n, v in sorted(by_name.items()))
    imu_per_s = (by_name.get("IMU", 0) + 8 * by_name.get("IMU_BATCH", 0)) / wall
    print(f"{label}: {received / wall:.0f} messages/s ({imu_per_s:.0f} IMU samples/s) over "
          f"{wall:.1f} s ({rates})")
    print(f"{label}: host CPU {100 * cpu / wall:.1f} % of one core "
          f"({cpu / max(received, 1) * 1e6:.1f} us per message)")
    print(f"{label}: drops {drops} (seq gaps {gaps}, decode errors {errors}, queue drops "
          f"{qdrops}, board tx_dropped {tx_drop}); goal 0: {'met' if drops == 0 else 'MISSED'}")


def main() -> int:
    raw = raw_pty_round_trip(ROUNDS)
    busy, quiet = command_round_trip(ROUNDS)
    raw_med, raw_p99 = statistics.median(raw), percentile(raw, 99)
    print(f"raw pty round trip ({RAW_BYTES} B, echo process): median {raw_med * 1e6:.0f} us, "
          f"p99 {raw_p99 * 1e6:.0f} us")
    for label, cmd in (("telemetry on", busy), ("telemetry off", quiet)):
        cmd_med, cmd_p99 = statistics.median(cmd), percentile(cmd, 99)
        print(f"CONFIG_FAILSAFE + ACK via Board to the emulator on a pty ({label}): median "
              f"{cmd_med * 1e6:.0f} us, p99 {cmd_p99 * 1e6:.0f} us; ratio to raw pty: median "
              f"{cmd_med / raw_med:.1f}x, p99 {cmd_p99 / raw_p99:.1f}x")
    intake(INTAKE_SECONDS)
    intake(INTAKE_SECONDS, imu_odr=4000)
    return 0


if __name__ == "__main__":
    sys.exit(main())
