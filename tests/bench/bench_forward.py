"""Benchmark of the telemetry forwarder (issue 7).

1. Added latency, from a chunk's arrival on the link (the Board reader's
   timestamp) to the last of its datagrams leaving for the 4th destination,
   median and p99, with the emulator streaming its full telemetry in real
   time (IMU at 1 kHz plus STATUS, GPS, RANGE, RPM, POWER, OUTPUTS,
   RC_INPUT); raw and MAVLink. Goal: p99 <= 250 us. Also the CPU share of
   this process (the Board reader with the forwarder in it) at that rate.
   The CPU share is printed twice: the whole process (the Board's own
   reading and decoding included, which the control loop pays anyway) and
   the time spent inside the forwarder's tap.
2. Maximum sustained forward rate without loss, 4 destinations: a "board"
   subprocess streams IMU frames over TCP at a stepped rate, 4 receiver
   subprocesses count what arrives. The same SCALED_IMU stream, as MAVLink
   datagrams, goes through MAVProxy (--master udpin, --out to a receiver) in
   the same run. Goal: >= 20x MAVProxy's rate.

Run: `make bench-forward` (or `.venv/bin/python tests/bench/bench_forward.py`).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable
from pathlib import Path

import rotorlink
from rotorlink.board import Board
from rotorlink.errors import RotorlinkError
from rotorlink.forward import Forwarder
from rotorlink.transport import open_transport


class BenchError(RotorlinkError):
    """The benchmark could not run."""


GOAL_P99_US = 250.0
GOAL_RATIO = 20.0

RECEIVER = textwrap.dedent("""
    import socket, sys, time
    socks = []
    for _ in range(int(sys.argv[1])):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    print(" ".join(str(s.getsockname()[1]) for s in socks), flush=True)
    mode = sys.argv[2]
    import selectors
    sel = selectors.DefaultSelector()
    counts = {}
    for s in socks:
        s.setblocking(False)
        sel.register(s, selectors.EVENT_READ)
        counts[s.fileno()] = 0
    buf = bytearray(65536)
    quiet_since = None
    bursts = int(sys.argv[4]) if len(sys.argv) > 4 else 1
    while True:
        ev = sel.select(timeout=0.2)
        if not ev:
            if quiet_since is not None and time.monotonic() - quiet_since > float(sys.argv[3]):
                print(" ".join(str(counts[s.fileno()]) for s in socks), flush=True)
                bursts -= 1
                if bursts == 0:
                    break
                counts = dict.fromkeys(counts, 0)
                quiet_since = None
            continue
        quiet_since = time.monotonic()
        for key, _ in ev:
            s = key.fileobj
            n = counts[s.fileno()]
            try:
                while True:
                    k = s.recv_into(buf)
                    if mode == "raw":
                        n += buf.count(0, 0, k)
                    elif mode == "imu":
                        n += buf[7] == 26 and buf[8] == 0  # SCALED_IMU, msgid 26
                    else:
                        n += 1
            except BlockingIOError:
                pass
            counts[s.fileno()] = n
""")

PRODUCER = textwrap.dedent("""
    import socket, sys, time
    from rotorlink.protocol import Encoder
    rate, seconds = float(sys.argv[1]), float(sys.argv[2])
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0)); srv.listen(1)
    print(srv.getsockname()[1], flush=True)
    conn, _ = srv.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    conn.sendall(b"\\x00")  # a lone delimiter: the stream starts on a frame boundary
    enc = Encoder()
    tick = 0.001
    per_tick = rate * tick
    frames = [enc.encode("IMU", t_us=i * 10, accel=(i % 7, 3, -2048), gyro=(1, -2, i % 5),
                         temp=100) for i in range(4096)]
    time.sleep(0.3)
    t0 = time.monotonic(); sent = 0; carry = 0.0; k = 0
    while True:
        now = time.monotonic() - t0
        if now >= seconds:
            break
        due = int(now * rate) - sent
        if due > 0:
            chunk = b"".join(frames[(k + j) & 4095] for j in range(due))
            k += due
            conn.sendall(chunk)
            sent += due
        time.sleep(tick / 2)
    print(sent, flush=True)
    time.sleep(0.5)
    conn.close()
""")

MAV_PRODUCER = textwrap.dedent("""
    import socket, sys, time
    from pymavlink.dialects.v20 import common as mavlink
    port, rate, seconds = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = []
    for i in range(256):
        mav.seq = i
        msgs.append(bytes(mav.scaled_imu_encode(i, i % 7, 3, -1000, 1, -2, i % 5, 0, 0, 0, 2500)
                          .pack(mav)))
    hb = bytes(mav.heartbeat_encode(3, 0, 0, 0, 3).pack(mav))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.connect(("127.0.0.1", port))
    for _ in range(40):  # MAVProxy learns its master from the first datagrams
        s.send(hb); time.sleep(0.05)
    t0 = time.monotonic(); sent = 0
    while True:
        now = time.monotonic() - t0
        if now >= seconds:
            break
        due = int(now * rate) - sent
        for j in range(due):
            s.send(msgs[(sent + j) & 255])
        sent += max(due, 0)
        time.sleep(0.0005)
    print(sent, flush=True)
""")


def _py(code: str, *args: str, stdin: int | None = subprocess.DEVNULL) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE,
                            stdin=stdin, text=True)


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def pct(values: list[int], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))] / 1000.0


def latency(seconds: float) -> dict[str, dict[str, float]]:
    from rotorlink import sim

    out: dict[str, dict[str, float]] = {}
    for fmt in ("raw", "mavlink"):
        rx = _py(RECEIVER, "4", "count", "1.0")
        assert rx.stdout is not None
        ports = rx.stdout.readline().split()
        with sim.launch(rig="coaxial", seed=1, speed="real") as emu, \
                rotorlink.connect(emu.url) as board:
            fwd = Forwarder([f"127.0.0.1:{p}" for p in ports], fmt, record_latency=True)
            fwd.attach(board)
            time.sleep(0.5)
            assert fwd.latency_ns is not None
            fwd.latency_ns.clear()
            fwd.busy_ns = 0
            c0, t0 = _cpu(), time.monotonic()
            time.sleep(seconds)
            wall = time.monotonic() - t0
            cpu = (_cpu() - c0) / wall
            busy = fwd.busy_ns / 1e9 / wall
            lat = list(fwd.latency_ns)
            st = fwd.stats()
            fwd.close()
        rx.wait(timeout=10)
        rate = (st.frames if fmt == "raw" else st.messages) / (seconds + 0.5)
        out[fmt] = {"median_us": pct(lat, 0.5), "p99_us": pct(lat, 0.99), "n": len(lat),
                    "cpu_share": cpu, "forwarder_share": busy, "msgs_per_s": rate}
    return out


def ours_at(rate: float, seconds: float, fmt: str) -> tuple[int, list[int], float]:
    rx = _py(RECEIVER, "4", "raw" if fmt == "raw" else "count", "1.5")
    assert rx.stdout is not None
    ports = rx.stdout.readline().split()
    prod = _py(PRODUCER, str(rate), str(seconds))
    assert prod.stdout is not None
    port = int(prod.stdout.readline())
    transport = open_transport(f"socket://127.0.0.1:{port}")
    board = Board(transport, handshake=False, link_timeout=60.0)
    fwd = Forwarder([f"127.0.0.1:{p}" for p in ports], fmt,
                    rates={"ATTITUDE": 0} if fmt == "mavlink" else {})
    fwd.attach(board)
    c0, t0 = _cpu(), time.monotonic()
    sent = int(prod.stdout.readline())
    cpu = (_cpu() - c0) / (time.monotonic() - t0)
    prod.wait(timeout=10)
    last = -1
    while fwd.frames != last:  # let the reader finish what is still in the pipe
        last = fwd.frames
        time.sleep(0.5)
    fwd.close()
    board.close(disarm=False)
    got, _ = rx.communicate(timeout=20)
    return sent, [int(x) for x in got.split()], cpu


class MavProxy:
    """One MAVProxy (--master udpin, --out to a counting receiver) for every burst."""

    def __init__(self, mavproxy: str, base: Path, bursts: int) -> None:
        self.rx = _py(RECEIVER, "1", "imu", "1.5", str(bursts + 1))
        assert self.rx.stdout is not None
        out_port = self.rx.stdout.readline().split()[0]
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        self.master = s.getsockname()[1]
        s.close()
        self.proc = subprocess.Popen(
            [mavproxy, f"--master=udpin:127.0.0.1:{self.master}",
             f"--out=udp:127.0.0.1:{out_port}", "--daemon", "--non-interactive",
             f"--state-basedir={base}"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
            cwd=base)
        time.sleep(4.0)  # it loads its modules before it reads the master
        self.at(500.0, 1.0)  # warm-up burst, not counted

    def at(self, rate: float, seconds: float) -> tuple[int, list[int], str]:
        c0 = _child_cpu(self.proc.pid)
        prod = _py(MAV_PRODUCER, str(self.master), str(rate), str(seconds))
        sent = int(prod.communicate(timeout=seconds + 30)[0].split()[-1])
        assert self.rx.stdout is not None
        got = int(self.rx.stdout.readline().split()[0])
        cpu = (_child_cpu(self.proc.pid) - c0) / seconds
        return sent, [got], f"MAVProxy CPU {100 * cpu:.0f} %"

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.rx.kill()


def _child_cpu(pid: int) -> float:
    """User + system CPU seconds of a running process (Linux /proc)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def max_rate(run: Callable[[float, float], tuple[int, list[int], str]], rates: list[float],
             seconds: float, tries: int = 1) -> tuple[float, list[str]]:
    """The highest rate of `rates` held without loss (a rate passes if one of
    `tries` runs does)."""
    best = 0.0
    lines = []
    for r in rates:
        for _ in range(tries):
            sent, got, extra = run(r, seconds)
            kept = all(g >= sent for g in got)
            paced = sent > 0.9 * r * seconds
            ok = kept and paced
            verdict = "ok" if ok else "LOSS" if not kept else "the sender could not hold this rate"
            lines.append(f"    {r:>9.0f}/s: sent {sent}, received {got} {extra} {verdict}")
            if ok:
                break
        if not ok:
            break
        best = r
    return best, lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--json", help="also write the figures here")
    args = ap.parse_args()
    figures: dict[str, object] = {}
    print("== bench-forward: added latency at full telemetry rate, 4 destinations")
    lat = latency(args.seconds)
    for fmt, f in lat.items():
        print(f"  {fmt:8s} {f['msgs_per_s']:7.0f} msgs/s  median {f['median_us']:6.1f} us  "
              f"p99 {f['p99_us']:6.1f} us  (goal p99 <= {GOAL_P99_US:.0f} us: "
              f"{GOAL_P99_US / f['p99_us']:.2f}x the goal)")
        print(f"  {'':8s} CPU: whole process (Board reader included) {100 * f['cpu_share']:.1f} %,"
              f" forwarding itself {100 * f['forwarder_share']:.1f} % of a core")
    figures["latency"] = lat
    print("== bench-forward: maximum sustained rate without loss, 4 destinations")
    rates = [10000.0, 20000, 40000, 60000, 80000, 100000, 120000]
    res = {}
    for fmt in ("raw", "mavlink"):
        def run(r: float, s: float, fmt: str = fmt) -> tuple[int, list[int], str]:
            sent, got, cpu = ours_at(r, s, fmt)
            return sent, got, f"CPU {100 * cpu:.0f} %"
        best, lines = max_rate(run, rates, 2.0)
        print(f"  ours {fmt}: {best:.0f} msgs/s")
        print("\n".join(lines))
        res[fmt] = best
    mavproxy = shutil.which("mavproxy.py", path=os.path.dirname(sys.executable))
    mp_best = 0.0
    if mavproxy is None:
        print("  MAVProxy: not installed in the venv, no ratio")
    else:
        mp_rates = [1000.0, 2000, 4000, 8000, 16000]
        with tempfile.TemporaryDirectory() as tmp:
            mp = MavProxy(mavproxy, Path(tmp), 2 * len(mp_rates))
            try:
                mp_best, lines = max_rate(mp.at, mp_rates, 3.0, tries=2)
            finally:
                mp.close()
        print(f"  MAVProxy (1 destination): {mp_best:.0f} msgs/s")
        print("\n".join(lines))
        for fmt, best in res.items():
            if mp_best:
                print(f"  ours {fmt} (4 destinations) / MAVProxy (1): {best / mp_best:.1f}x "
                      f"(goal >= {GOAL_RATIO:.0f}x)")
            else:
                print(f"  ours {fmt}: no ratio, MAVProxy lost messages even at "
                      f"{mp_rates[0]:.0f}/s in this run")
    figures["max_rate"] = {**res, "mavproxy": mp_best}
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BenchError as exc:
        print(f"bench-forward: {exc}", file=sys.stderr)
        sys.exit(1)
