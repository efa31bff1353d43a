"""Benchmarks of the board emulator (issues 4 and 15).

1. Speed: simulated seconds per CPU second with the firmware in the loop
   (core + drivers + host port + device models + physics, the default image
   flashed, the IMU at its default 1 kHz ODR, every default telemetry stream
   on), for the still, stand and coaxial rigs: the C run loop alone (in this
   process, through ctypes; three rounds, median and spread; with
   --baseline LIB, a library built from an earlier commit runs interleaved
   with this one, round by round, for a before/after on the same machine at
   the same time), and the whole emulator process (`python -m rotorlink.sim
   --speed max`, its Python loop and link output included; start-up removed:
   the CPU of a 2 s run subtracted from that of a 2 s + PROCESS_S run,
   median of three pairs).
   Goals (issue 15): still 1,000x, stand and coaxial 500x real time per CPU
   second for the whole process. CPU figures hold on a busy machine; wall
   figures fall with its load.
2. Determinism: two runs with one seed give the same telemetry bytes
   (SHA-256 compared); a different seed gives different bytes.
3. Host-paced time: a client process that reads in bulk (TCP and pty) at
   --speed max, host-paced (the default) and --strict-wall: board seconds
   per wall second, how often and how long the board waited for the reader,
   and the largest lead past the oldest unread byte (bound: 20 ms); the cost
   of one exact TCP read-count lookup (sock_diag).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rotorlink.sim.lib import Engine, build

GOALS = {"still": 1000.0, "stand": 500.0, "coaxial": 500.0}
BOARD_S = 30.0
# The whole-process figure is the CPU of a long run less that of a 2 s run:
# at the goal of 1,000x, 30 board s cost 30 ms of CPU against some 400 ms of
# interpreter start-up in each run, so the start-up's own spread on a busy
# machine (tens of ms) swamped the difference (stand: 506x then 775x then
# 608x in three runs an hour apart). 300 board s make the measured part
# several times the start-up's spread (issue 15, fairness).
PROCESS_S = 300.0
ROUNDS = 3


def engine_speed(eng: Engine, rig: str, seconds: float) -> tuple[float, float, int]:
    """(per wall second, per CPU second, telemetry bytes)."""
    from rotorlink.sim import image

    eng.start(rig, 1)
    eng.flash_load(image.default_image())  # without an image the board sits in its ROM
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


def _process_run(rig: str, seconds: float, record: Path) -> tuple[float, float, float]:
    """(board s / run-loop wall s as the emulator logs it, wall s, CPU s)."""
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
    return float(m.group(1)) / float(m.group(2)), wall, cpu


def process_speed(rig: str, seconds: float, record: Path,
                  rounds: int = ROUNDS) -> tuple[float, float, list[float]]:
    """(per wall second of the run loop, as the emulator logs it; per CPU
    second including the process start; per CPU second with the start-up
    removed, one figure per round: a 2 s run's CPU subtracted from a
    2 s + `seconds` run's)."""
    runs, with_start, without = [], [], []
    for _ in range(rounds):  # medians: a busy machine's scheduling noise is in each CPU figure
        _, _, cpu_short = _process_run(rig, 2.0, record)
        run, _, cpu_long = _process_run(rig, 2.0 + seconds, record)
        runs.append(run)
        with_start.append((2.0 + seconds) / cpu_long)
        without.append(seconds / max(cpu_long - cpu_short, 1e-9))
    return statistics.median(runs), statistics.median(with_start), without


def _spread(xs: list[float]) -> str:
    return f"median {statistics.median(xs):6.0f}x (min {min(xs):.0f}, max {max(xs):.0f})"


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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", metavar="LIB",
                    help="an emulator library built from an earlier commit, run interleaved")
    ap.add_argument("--seconds", type=float, default=BOARD_S, help="board seconds per run")
    ap.add_argument("--process-seconds", type=float, default=PROCESS_S,
                    help="board seconds of the whole-process runs (start-up removed)")
    ap.add_argument("--process-rounds", type=int, default=ROUNDS,
                    help="pairs of whole-process runs per rig (median and spread)")
    args = ap.parse_args(argv)
    build(strict=True)
    eng = Engine(build_first=False)
    base = Engine(Path(args.baseline), build_first=False) if args.baseline else None
    secs = args.seconds
    print(f"bench-sim: load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs at the start")
    with tempfile.TemporaryDirectory(prefix="bench-sim-") as d:
        tmp = Path(d)
        for rig in ("still", "stand", "coaxial"):
            now: list[float] = []
            before: list[float] = []
            nbytes = 0
            for _ in range(ROUNDS):  # interleaved: this build, then the baseline, per round
                _, xc, nbytes = engine_speed(eng, rig, secs)
                now.append(xc)
                if base is not None:
                    before.append(engine_speed(base, rig, secs)[1])
            line = (f"bench-sim: {rig:8s} C run loop, firmware in the loop, IMU 1 kHz "
                    f"({nbytes / secs / 1000:.1f} kB/s of telemetry): {_spread(now)} per CPU s")
            if before:
                line += (f"; baseline {_spread(before)}; "
                         f"{statistics.median(now) / statistics.median(before):.2f}x faster")
            print(line)
            run, pc_with, pcs = process_speed(rig, max(secs, args.process_seconds),
                                              tmp / f"{rig}.bin", args.process_rounds)
            pc = statistics.median(pcs)
            goal = GOALS[rig]
            print(f"bench-sim: {rig:8s} emulator process (python -m rotorlink.sim --speed max): "
                  f"{_spread(pcs)} real time per CPU s, start-up removed = {pc / goal:.2f} x goal "
                  f"({goal:.0f}x); {pc_with:.0f}x with its start-up; run loop {run:.0f}x per "
                  f"wall s; vs PX4 SITL ~10x: {pc / 10:.0f}x")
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
    raise SystemExit(main(sys.argv[1:]))
