"""Host benchmarks (issues 5 and 12), run by `make bench` (target bench-host).

1. Command round trip: SET_OUTPUTS then CONFIG_FAILSAFE (a SET answered by
   ACK), through the Board client to the emulator, over a pty and over TCP,
   with full telemetry on and with every stream off, interleaved in one
   run (blocks of rounds cycling through the four cases, so a load change
   hits them all alike): median and p99, beside the raw pty round trip (32
   bytes to an echo process and back). Over TCP the SET_OUTPUTS before the
   command is what Nagle would hold for ~40 ms without TCP_NODELAY.
2. Intake through `Board` with every stream on (FULL: about 72 % of the
   921600-baud line, no board drops; SATURATED: every stream at 1 kHz, the
   line full), the emulator on the wall clock (--strict-wall): host CPU per
   MB and per frame, for a batch-tap consumer (the forwarder's and log's
   path: no subscription open, so the reader pauses 20 ms between reads)
   and a `subscribe("*")` consumer taking every Sample by get() (5 ms
   pauses, its samples' latency bound). The reader thread's own CPU (the
   intake) is printed beside the whole process's (which adds what the
   consumer spends taking its samples). The goal (2 % of a core at the line
   rate) is judged on SATURATED, where the line is full; the old figure
   scaled FULL's per-MB cost up to the line rate, which charged the
   per-read cost as if it grew with the bytes.
3. The highest rate a host held to 10 % of one core sustains: a scripted
   peer floods a TCP link with telemetry at 1x .. 32x the line rate while
   the Board process runs under a SIGSTOP/SIGCONT duty cycle of 10 % (10 ms
   of every 100 ms; cgroups are not available here, and a duty cycle caps
   the process's share whatever else runs); a rate is sustained when the
   peer's writes (blocking, so a host that falls behind slows them) reach
   98 % of the target. TCP, because its socket buffers hold what arrives
   while the host is stopped (a pty holds 4 KB: it, not the CPU, would set
   the limit). Reported as bytes/s and as a ratio to the line rate.
"""

from __future__ import annotations

import json
import os
import select
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "host"))

import rotorlink  # noqa: E402
from intake_probe import FULL_RATES, SATURATED_RATES, duty_cycle  # noqa: E402
from peer import PtyPeer  # noqa: E402
from rotorlink import sim  # noqa: E402
from rotorlink.errors import CommandTimeout  # noqa: E402
from rotorlink.protocol.catalogue import MESSAGES  # noqa: E402

LINE_RATE = 92_160  # bytes/s at 921600 baud 8N1
BLOCK = 50
REPEATS = 8
WARMUP = 20
RAW_ROUNDS = 1000
RAW_BYTES = 32
INTAKE_SECONDS = 8.0
LIMIT_SECONDS = 4.0
PROBE = HERE.parent / "host" / "intake_probe.py"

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
            if i >= WARMUP:
                times.append(time.perf_counter() - t0)
    finally:
        proc.kill()
        proc.wait()
        os.close(master)
        os.close(slave)
    return times


def _set_telemetry(b: rotorlink.Board, on: bool) -> None:
    for name, spec in MESSAGES.items():
        if spec.rate_hz or name in FULL_RATES:
            b.configure_stream(name, FULL_RATES.get(name, 0) if on else 0)
    time.sleep(0.2)


TIMEOUTS: list[str] = []


def _round_trips(b: rotorlink.Board, n: int) -> list[float]:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        b.set_outputs({0: 1000})
        try:
            b.configure_failsafe(100, 300)
        except CommandTimeout as exc:  # reported with what the link showed, not hidden
            c = b.counters
            TIMEOUTS.append(f"{b.transport.url}: {exc} after {time.perf_counter() - t0:.2f} s "
                            f"wall; reads {c.reads}, frames {c.frames_ok}, in_waiting "
                            f"{b.transport.in_waiting()}")
            continue
        times.append(time.perf_counter() - t0)
    return times


def command_round_trips() -> dict[tuple[str, str], list[float]]:
    """Round trips for (pty|tcp, on|off), interleaved block by block."""
    out: dict[tuple[str, str], list[float]] = {}
    with sim.launch(rig="stand", seed=1, speed="real") as e1, \
            sim.launch(rig="stand", seed=2, speed="real") as e2:
        assert e1.pty is not None
        boards = {"pty": rotorlink.connect(e1.pty), "tcp": rotorlink.connect(e2.url)}
        try:
            for b in boards.values():
                _round_trips(b, WARMUP)
            for _ in range(REPEATS):
                for tel in ("on", "off"):
                    for b in boards.values():
                        _set_telemetry(b, tel == "on")
                    for link, b in boards.items():
                        out.setdefault((link, tel), []).extend(_round_trips(b, BLOCK))
        finally:
            for b in boards.values():
                b.close()
    return out


def run_probe(url: str, seconds: float, mode: str, rates: dict[str, int],
              share: float | None = None, period: float = 0.1) -> dict[str, float]:
    proc = subprocess.Popen([sys.executable, str(PROBE), url, str(seconds), mode,
                             json.dumps(rates)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "ready"
    if share is None:
        line = proc.stdout.readline()
    else:
        with duty_cycle(proc.pid, share, period):
            line = proc.stdout.readline()
    proc.wait()
    result: dict[str, float] = json.loads(line)
    return result


def label_goal(label: str, share: float) -> str:
    """The goal judged where the line is full (SATURATED); FULL is 72 % of it."""
    if label != "SATURATED":
        return "judged on SATURATED"
    return f"{'met' if share <= 0.02 else 'NOT met'}, {share / 0.02:.2f}x of it"


def intake() -> None:
    with sim.launch(rig="stand", seed=1, speed="real", extra_args=["--strict-wall"]) as emu:
        assert emu.pty is not None
        for label, rates in (("FULL", FULL_RATES), ("SATURATED", SATURATED_RATES)):
            for mode in ("batch", "sub"):
                r = run_probe(emu.pty, INTAKE_SECONDS, mode, rates)
                mb = r["bytes"] / 1e6
                rate = r["bytes"] / r["wall_s"]
                share = r["cpu_s"] / r["wall_s"]
                reader = r["reader_cpu_s"] / r["wall_s"]
                print(f"intake {label} ({mode}): {rate / 1000:.1f} kB/s ({rate / LINE_RATE:.0%} "
                      f"of the line), {r['frames'] / r['wall_s']:.0f} frames/s, "
                      f"{r['frames'] / max(r['reads'], 1):.1f} frames per read; reader thread "
                      f"(the intake) {reader:.2%} of a core, whole process {share:.2%} = "
                      f"{r['cpu_s'] / mb:.3f} s per MB, "
                      f"{r['cpu_s'] / max(r['frames'], 1) * 1e6:.2f} us per frame "
                      f"(goal <= 2 % at the line rate: {label_goal(label, share)}); "
                      f"seq gaps {r['seq_gaps']:.0f}, decode errors {r['errors']:.0f}, board "
                      f"tx_dropped {r['tx_dropped']:.0f}")


def _flood(peer: PtyPeer, rate: float, seconds: float, sent: list[int],
           go: threading.Event) -> None:
    """Write telemetry at `rate` bytes/s in 5 ms slices for `seconds`."""
    from rotorlink.protocol.codec import Encoder

    enc = Encoder()
    frames = b"".join(
        enc.encode("IMU", t_us=i * 1000, accel=[i % 100, 2, 3], gyro=[4, 5, 6], temp=7)
        if i % 4 else
        enc.encode("OUTPUTS", t_us=i * 1000, pulse_us=[1500] * 8, source=1, armed=0,
                   clamped_mask=0)
        for i in range(256))
    go.wait()
    t0 = time.monotonic()
    total = 0
    pos = 0
    while True:
        elapsed = time.monotonic() - t0
        if elapsed >= seconds:
            break
        due = int(rate * elapsed) - total
        if due <= 0:
            time.sleep(0.005)
            continue
        # whole frames only, about `due` bytes
        end = frames.find(0, min(pos + due, len(frames) - 1)) + 1
        chunk = frames[pos:end]
        peer.write_raw(chunk)
        total += len(chunk)
        pos = end % len(frames)
    sent.append(total)
    sent.append(int((time.monotonic() - t0) * 1e6))


def limited_rate() -> None:
    best = 0.0
    cost_per_byte = 0.0
    for factor in (1, 2, 4, 8, 16, 32):
        target = LINE_RATE * factor
        srv = socket.socket()
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        url = f"socket://127.0.0.1:{srv.getsockname()[1]}"
        proc = subprocess.Popen([sys.executable, str(PROBE), url, str(LIMIT_SECONDS + 1.0),
                                 "batch", "{}"], stdout=subprocess.PIPE, text=True)
        conn, _ = srv.accept()
        srv.close()
        with PtyPeer(fd=conn.detach()) as peer:  # the peer owns and closes the fd
            sent: list[int] = []
            go = threading.Event()
            # a daemon: if the probe fails, the error is printed and the bench ends
            # (a flood thread left waiting for `go` would hold the interpreter's exit)
            t = threading.Thread(target=_flood, args=(peer, target, LIMIT_SECONDS, sent, go),
                                 daemon=True)
            t.start()
            assert proc.stdout is not None
            first = proc.stdout.readline().strip()
            if first != "ready":
                proc.kill()
                proc.wait()
                raise SystemExit(f"bench-host: the intake probe failed before it was ready "
                                 f"(exit {proc.returncode}; it printed {first!r})")
            with duty_cycle(proc.pid, 0.1, period=0.1):
                go.set()
                t.join()
                line = proc.stdout.readline()
            proc.wait()
        r = json.loads(line)
        achieved = sent[0] / (sent[1] / 1e6)
        ok = achieved >= 0.98 * target
        if ok and achieved > best:
            best = achieved
            cost_per_byte = r["cpu_s"] / max(r["bytes"], 1)
        print(f"10 % of a core (10 ms of every 100 ms), offered {factor}x the line "
              f"({target / 1000:.0f} kB/s over TCP): sustained {achieved / 1000:.0f} kB/s "
              f"({achieved / target:.0%} of offered), host CPU {r['cpu_s'] / r['wall_s']:.2%} "
              f"of a core, {r['frames'] / max(r['reads'], 1):.0f} frames per read, decode "
              f"errors {r['errors']:.0f}: {'kept up' if ok else 'fell behind'}")
        if not ok:
            if r["cpu_s"] / r["wall_s"] < 0.08:
                print("  (the host used less than its 10 %: the flood writer or the socket "
                      "buffers set this limit, not the host's CPU)")
            break
    print(f"highest rate sustained with 10 % of a core: {best / 1000:.0f} kB/s = "
          f"{best / LINE_RATE:.1f}x the 921600-baud line rate"
          + (f"; CPU per byte there {cost_per_byte * 1e6:.3f} s/MB, so 10 % of a core "
             f"covers {0.1 / cost_per_byte / LINE_RATE:.0f}x the line" if cost_per_byte else ""))


def main() -> int:
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    raw = raw_pty_round_trip(RAW_ROUNDS)
    raw_med, raw_p99 = statistics.median(raw), percentile(raw, 99)
    print(f"raw pty round trip ({RAW_BYTES} B, echo process): median {raw_med * 1e6:.0f} us, "
          f"p99 {raw_p99 * 1e6:.0f} us")
    rt = command_round_trips()
    for (link, tel), times in sorted(rt.items()):
        med, p99 = statistics.median(times), percentile(times, 99)
        print(f"SET_OUTPUTS + CONFIG_FAILSAFE -> ACK via Board over {link}, telemetry {tel}: "
              f"median {med * 1e6:.0f} us, p99 {p99 * 1e6:.0f} us ({len(times)} rounds; "
              f"median {med / raw_med:.1f}x the raw pty round trip)")
    print(f"command timeouts: {len(TIMEOUTS)}")
    for t in TIMEOUTS:
        print(f"  {t}")
    intake()
    limited_rate()
    return 0


if __name__ == "__main__":
    sys.exit(main())
