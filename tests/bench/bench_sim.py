"""Benchmarks of the board emulator (issue 4).

1. Speed: simulated seconds per wall second with the firmware in the loop
   (core + drivers + host port + device models + physics), the IMU at its
   default 1 kHz ODR, for the stand and coaxial rigs: the C run loop alone
   (in this process, through ctypes), and the whole emulator process
   (`python -m rotorlink.sim --speed max`, its Python loop and link output included).
   Goal: >= 100x real time (ArduPilot's autotest runs SITL at 100x; PX4 SITL
   reaches 6-10x).
2. Determinism: two runs with one seed give the same telemetry bytes
   (SHA-256 compared); a different seed gives different bytes.
3. Host-paced time: a client process that reads in bulk (TCP and pty) at
   --speed max, host-paced (the default) and --strict-wall: board seconds
   per wall second, how often and how long the board waited for the reader,
   and the largest lead past the oldest unread byte (bound: 20 ms); the cost
   of one exact TCP read-count lookup (sock_diag).
"""

from __future__ import annotations

import hashlib
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rotorlink.sim.lib import Engine, build

GOAL = 100.0
BOARD_S = 30.0


def engine_speed(eng: Engine, rig: str, seconds: float) -> tuple[float, float, int]:
    """(per wall second, per CPU second, telemetry bytes)."""
    eng.start(rig, 1)
    eng.run(100_000)  # boot and configure the sensors first
    eng.link_tx()
    t0, c0 = time.perf_counter(), time.process_time()
    out = 0
    n = int(seconds * 50)
    for _ in range(n):  # 20 ms chunks, draining the link after each, as the runner at --speed max
        eng.run(20_000)
        out += len(eng.link_tx())
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return seconds / wall, seconds / cpu, out


def _child_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def process_speed(rig: str, seconds: float, record: Path) -> tuple[float, float, float]:
    """(per wall second of the run loop, as the emulator logs it; per wall
    second including the process start; per CPU second including it)."""
    argv = [sys.executable, "-m", "rotorlink.sim", "--no-build", "--rig", rig, "--speed", "max",
            "--no-pty",
            "--duration", str(seconds), "--record", str(record)]
    t0, c0 = time.perf_counter(), _child_cpu()
    res = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    wall, cpu = time.perf_counter() - t0, _child_cpu() - c0
    if res.returncode != 0:
        raise SystemExit(f"bench-sim: emulator failed: {res.stderr}")
    m = re.search(r"stopped at board time ([0-9.]+) s after ([0-9.]+) s wall", res.stderr)
    if not m:
        raise SystemExit(f"bench-sim: no final line from the emulator: {res.stderr}")
    return float(m.group(1)) / float(m.group(2)), seconds / wall, seconds / cpu


def digest(rig: str, seed: int, seconds: float, tmp: Path) -> str:
    out = tmp / f"det-{rig}-{seed}-{time.monotonic_ns()}.bin"
    argv = [sys.executable, "-m", "rotorlink.sim", "--no-build", "--rig", rig, "--seed", str(seed),
            "--speed", "max", "--no-pty", "--duration", str(seconds), "--record", str(out)]
    subprocess.run(argv, capture_output=True, check=True, timeout=600)
    return hashlib.sha256(out.read_bytes()).hexdigest()


_READER = """
import os, sys, time, serial
port = serial.serial_for_url(sys.argv[1], timeout=0.05, baudrate=921600)
end = time.monotonic() + float(sys.argv[2])
n = 0
while time.monotonic() < end:
    n += len(port.read(65536))
print(n)
"""


def paced_speed(endpoint: str, strict: bool, seconds: float = 3.0) -> str:
    """A bulk reader in its own process for `seconds` of wall time."""
    from rotorlink import sim

    extra = ("--no-build",)
    with sim.launch(rig="stand", seed=1, speed="max", strict_wall=strict,
                    extra_args=extra) as emu:
        url = emu.url if endpoint == "tcp" else emu.pty
        assert url is not None
        b0 = emu.board_time()
        t0 = time.perf_counter()
        res = subprocess.run([sys.executable, "-c", _READER, url, str(seconds)],
                             capture_output=True, text=True, timeout=120)
        wall = time.perf_counter() - t0
        st = emu.stats()
        b1 = emu.board_time()
    got = int(res.stdout.strip() or 0)
    return (f"{(b1 - b0) / 1e6 / wall:6.1f}x real time, read {got / wall / 1e6:5.2f} MB/s, "
            f"board waited {st['host_stalls']} times / {st['host_stall_s']:.2f} s wall, "
            f"lead max {st['host_lead_max_us'] / 1000:.1f} ms")


def diag_cost(n: int = 2000) -> float:
    """Microseconds per sock_diag lookup of a loopback peer's read count."""
    import socket

    from rotorlink.sim.link import PeerReadCounter

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    cli = socket.create_connection(srv.getsockname())
    conn, peer = srv.accept()
    counter = PeerReadCounter(peer, conn.getsockname())
    t0 = time.perf_counter()
    for _ in range(n):
        counter.read_bytes()
    dt = (time.perf_counter() - t0) / n * 1e6
    counter.close()
    for s in (cli, conn, srv):
        s.close()
    return dt


def main() -> int:
    build(strict=True)
    eng = Engine(build_first=False)
    with tempfile.TemporaryDirectory(prefix="bench-sim-") as d:
        tmp = Path(d)
        for rig in ("stand", "coaxial"):
            x, xc, nbytes = engine_speed(eng, rig, BOARD_S)
            print(f"bench-sim: {rig:8s} C run loop, firmware in the loop, IMU 1 kHz: "
                  f"{x:6.0f}x real time per wall s, {xc:6.0f}x per CPU s "
                  f"({nbytes / BOARD_S / 1000:.1f} kB/s of telemetry) = {x / GOAL:.2f} / "
                  f"{xc / GOAL:.2f} x goal ({GOAL:.0f}x)")
            run, px, pc = process_speed(rig, BOARD_S, tmp / f"{rig}.bin")
            print(f"bench-sim: {rig:8s} emulator process (python -m rotorlink.sim --speed max): "
                  "run loop "
                  f"{run:6.0f}x per wall s = {run / GOAL:.2f} x goal; with its start-up "
                  f"{px:.0f}x per wall s, {pc:.0f}x per CPU s; vs PX4 SITL ~10x: {run / 10:.1f}x")
        print(f"bench-sim: load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs "
              "(wall figures fall with the machine's load; CPU figures do not)")
        for endpoint in ("tcp", "pty"):
            for strict in (False, True):
                mode = "--strict-wall" if strict else "host-paced  "
                print(f"bench-sim: bulk reader on {endpoint}, --speed max, {mode}: "
                      f"{paced_speed(endpoint, strict)}")
        print(f"bench-sim: exact TCP read count (sock_diag lookup): {diag_cost():.1f} us")
        a = digest("stand", 7, 5.0, tmp)
        b = digest("stand", 7, 5.0, tmp)
        c = digest("stand", 8, 5.0, tmp)
        verdict = "identical" if a == b else "DIFFERENT"
        print(f"bench-sim: determinism, stand rig, seed 7, 5 s twice: {a[:16]} / {b[:16]} -> "
              f"{verdict}; seed 8: {c[:16]} ({'differs' if c != a else 'SAME'})")
        return 0 if a == b and c != a else 1


if __name__ == "__main__":
    raise SystemExit(main())
