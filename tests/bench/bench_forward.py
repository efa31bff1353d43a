"""Benchmark of the telemetry forwarder (issues 7, 12, 15).

1. Added latency, end to end, measured, in one run, quiet and with two CPU
   burners (`while :; do :; done`) running beside it, interleaved case by
   case: a producer process plays a board over TCP (what the emulator's
   link is) and stamps every IMU frame's board time with the host's
   wall-clock microseconds (`time.time_ns()`, what the receiver's kernel
   arrival stamp SO_TIMESTAMPNS uses) as the last thing before the write
   (the tick's other frames are encoded before the stamp); the IMU frame's
   own encoding after its stamp (Python, 15-50 us) is the producer's, not
   the forwarder's: the producer notes the time just before the write for
   every stamp and the figure counts from there; a forwarder
   process (`Board(handshake=False)` with the Forwarder in its reader, the
   code `rotorlink forward` runs) forwards to 4 destinations in a receiver
   process, which reads the stamp back (raw: the IMU frame's t_us; MAVLink:
   HIGHRES_IMU.time_usec, the one IMU message with microseconds) and
   subtracts it from its own clock. So the figure is everything the forwarder
   adds: the TCP hop, the Board's intake, translation, the UDP hop to the
   4th destination, and any backlog. Two loads: IMU frames at 1,000/s, and
   full telemetry (the coaxial rig's streams at their catalogue rates,
   1,200 frames/s). Median, p99, max, and whether latency grows over the
   run (last third against first third: a backlog would). Also the
   forwarder process's CPU per forwarded message (its whole process: the
   Board's intake included), the part of it spent in the forwarder's own
   code (its taps' thread CPU time: translation, packing, the sends' system
   calls), and the in-process share of the latency (read -> last send
   returned; that can include time the receiver, woken by the last send,
   ran on this CPU).
   At full telemetry the 50 Hz OUTPUTS stream's latency is printed too
   (OUTPUTS' t_us, SERVO_OUTPUT_RAW.time_usec: the other message with
   microseconds): the forwarder sends a read's IMU messages first, so what
   shares a read with an IMU sample waits for the IMU's datagram; its stamp
   is taken when it is encoded, a few us before the IMU's, so its figure
   includes those.
   Goal (issue 15): p99 <= 250 us for raw and for MAVLink at full telemetry
   on a quiet machine.
2. Maximum sustained forward rate without loss, 4 destinations, against
   MAVProxy (1 destination) in the same run. Goal: >= 20x MAVProxy's rate.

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
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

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
                    elif mode == "mavlink":  # MAVLink 2 messages, several per datagram
                        i = 0
                        while i + 2 < k and buf[i] == 0xFD:
                            n += 1
                            i += 12 + buf[i + 1] + (13 if buf[i + 2] & 1 else 0)
                    elif mode == "imu":
                        n += buf[7] == 26 and buf[8] == 0  # SCALED_IMU, msgid 26
                    else:
                        n += 1
            except BlockingIOError:
                pass
            counts[s.fileno()] = n
""")

# What both producers start with: the board's end of the link (what the
# emulator's TCP link is), its port on stdout for the forwarder, one client.
BOARD_END = """\
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0)); srv.listen(1)
    print(srv.getsockname()[1], flush=True)
    srv.settimeout(120.0)  # a forwarder that died at start-up ends the run, not hangs it
    conn, _ = srv.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    conn.sendall(b"\\x00")  # a lone delimiter: the stream starts on a frame boundary
    enc = Encoder()
"""

PRODUCER = textwrap.dedent("""
    import socket, sys, time
    from rotorlink.protocol import Encoder
    rate, seconds = float(sys.argv[1]), float(sys.argv[2])
""" + BOARD_END + """\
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


STAMP_PRODUCER = textwrap.dedent("""
    import json, socket, sys, time
    from rotorlink.protocol import Encoder
    from rotorlink.protocol.catalogue import message_spec
    mix, seconds = sys.argv[1], float(sys.argv[2])
    # the coaxial rig's streams at their catalogue rates (full telemetry), or IMU alone
    rates = {"IMU": 1000}
    if mix == "full":
        rates.update(STATUS=10, GPS=10, RANGE=20, RPM=50, POWER=10, OUTPUTS=50, RC_INPUT=50)
    zeros = {}
    for name in rates:
        spec = message_spec(name)
        zeros[name] = {f.name: (0,) * f.count if f.is_array else (b"" if f.is_tail else 0)
                       for f in spec.fields}
    zeros["IMU"].update(accel=(12, -7, -2048), gyro=(3, -2, 1), temp=300)
    if "GPS" in zeros:
        zeros["GPS"].update(fix_type=3, num_sv=12, lat=473977418, lon=85455938, hmsl=500000)
""" + BOARD_END + """\
    time.sleep(0.3)
    t0 = time.monotonic(); due = {n: 0 for n in rates}; sent = 0; own = {}
    while True:
        now = time.monotonic() - t0
        if now >= seconds:
            break
        parts = {}
        for name, hz in rates.items():
            k = int(now * hz) - due[name]
            if k > 0:
                due[name] += k
                parts[name] = k
        if parts:
            # the measured stamp (IMU t_us) is taken last, just before the write:
            # the other streams' frames are encoded first, so the time this
            # process spends encoding them is not counted as the forwarder's
            out = {}
            stamps = []
            for name in sorted(parts, key=lambda n: n == "IMU"):
                fields = dict(zeros[name])
                if "t_us" in fields:
                    fields["t_us"] = stamp = (time.time_ns() // 1000) & 0xFFFFFFFF
                    stamps.append((name, stamp))
                out[name] = b"".join(enc.encode(name, **fields) for _ in range(parts[name]))
            # written in the catalogue-rate order as before (IMU first)
            data = b"".join(out[name] for name in rates if name in out)
            # what this process spent between a stamp and the write (the
            # frame's own encoding, in Python) is not the forwarder's
            t_write = (time.time_ns() // 1000) & 0xFFFFFFFF
            for name, stamp in stamps:
                own[f"{name} {stamp}"] = (t_write - stamp) & 0xFFFFFFFF
            conn.sendall(data)
            sent += sum(parts.values())
        time.sleep(0.0002)
    print(sent, flush=True)
    print(json.dumps(own), flush=True)
    time.sleep(1.0)
    conn.close()
""")

STAMP_RECEIVER = textwrap.dedent("""
    import json, selectors, socket, struct, sys, time
    from rotorlink.protocol.codec import StreamDecoder
    fmt, n, quiet_s = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux socket(7)
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        s.bind(("127.0.0.1", 0)); s.setblocking(False)
        socks.append(s)
    print(" ".join(str(s.getsockname()[1]) for s in socks), flush=True)
    # latency to the 4th destination (the last one served), by the kernel's
    # arrival time of each datagram: this process's own scheduling is not
    # counted. During the run it only takes the datagrams and their arrival
    # times (it shares 2 cores with the forwarder: parsing here would take
    # CPU from the process measured); it parses them all afterwards.
    last = socks[-1]
    last.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    sel = selectors.DefaultSelector()
    sel.register(last, selectors.EVENT_READ)
    got = []; seen = None
    while True:
        ev = sel.select(timeout=0.2)
        if not ev:
            if seen is not None and time.monotonic() - seen > quiet_s:
                break
            continue
        seen = time.monotonic()
        while True:
            try:
                d, anc, _, _ = last.recvmsg(65535, 64)
            except BlockingIOError:
                break
            got.append((d, anc, time.time_ns()))
    for s in socks:
        s.close()
    lat = []; other = []
    dec = StreamDecoder()
    if fmt == "mavlink":
        from pymavlink.dialects.v20 import common as mavlink
        mav = mavlink.MAVLink(None)
    for d, anc, t_ns in got:
        now = (t_ns // 1000) & 0xFFFFFFFF  # no kernel stamp: when this process read it
        for level, kind, value in anc:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                sec, nsec = struct.unpack("qq", value[:16])
                now = ((sec * 1_000_000_000 + nsec) // 1000) & 0xFFFFFFFF
        if fmt == "raw":
            for m in dec.feed(d):
                name = getattr(m, "name", "")
                if name == "IMU":
                    lat.append((m.t_us, (now - m.t_us) & 0xFFFFFFFF))
                elif name == "OUTPUTS":
                    other.append((m.t_us, (now - m.t_us) & 0xFFFFFFFF))
        else:
            for m in mav.parse_buffer(d) or []:
                kind = m.get_type()
                if kind == "HIGHRES_IMU":
                    lat.append((m.time_usec & 0xFFFFFFFF, (now - m.time_usec) & 0xFFFFFFFF))
                elif kind == "SERVO_OUTPUT_RAW":
                    other.append((m.time_usec & 0xFFFFFFFF, (now - m.time_usec) & 0xFFFFFFFF))
    print(json.dumps({"imu": lat, "other": other}), flush=True)
""")

STAMP_FORWARDER = textwrap.dedent("""
    import json, resource, sys, time
    from rotorlink.board import Board
    from rotorlink.forward import Forwarder
    from rotorlink.transport import open_transport
    port, fmt, dests = int(sys.argv[1]), sys.argv[2], sys.argv[3].split(",")
    def cpu():
        r = resource.getrusage(resource.RUSAGE_SELF); return r.ru_utime + r.ru_stime
    board = Board(open_transport(f"socket://127.0.0.1:{port}"), handshake=False,
                  link_timeout=600.0)
    fwd = Forwarder([f"127.0.0.1:{p}" for p in dests], fmt, imu="HIGHRES_IMU",
                    record_latency=True)
    c0 = cpu()
    fwd.attach(board)
    sys.stdin.readline()  # the producer is done
    last = -1
    while fwd.frames != last:  # let the reader finish what is still in the pipe
        last = fwd.frames
        time.sleep(0.3)
    c1 = cpu()
    fwd.close()
    board.close(disarm=False)
    lat = sorted(fwd.latency_ns or [0])
    print(json.dumps({"cpu_s": c1 - c0, "frames": fwd.frames, "messages": fwd.messages,
                      "inproc_p50_us": lat[len(lat) // 2] / 1e3,
                      "inproc_p99_us": lat[min(len(lat) - 1, int(0.99 * len(lat)))] / 1e3,
                      "busy_s": fwd.busy_ns / 1e9, "fwd_cpu_s": fwd.cpu_ns / 1e9}), flush=True)
""")


@contextmanager
def burners(n: int) -> Iterator[list[int]]:
    """`n` CPU-bound shells (`while :; do :; done`), killed by PID on exit."""
    procs = [subprocess.Popen(["sh", "-c", "while :; do :; done"]) for _ in range(n)]
    try:
        yield [p.pid for p in procs]
    finally:
        for p in procs:
            p.kill()
            p.wait()


def end_to_end(fmt: str, mix: str, seconds: float) -> dict[str, float]:
    """One measured run (see the module docstring, part 1)."""
    rx = _py(STAMP_RECEIVER, fmt, "4", "1.5")
    prod = _py(STAMP_PRODUCER, mix, str(seconds))
    fwd: subprocess.Popen[str] | None = None
    try:
        assert rx.stdout is not None and prod.stdout is not None
        ports = rx.stdout.readline().split()
        port = prod.stdout.readline().strip()
        fwd = _py(STAMP_FORWARDER, port, fmt, ",".join(ports), stdin=subprocess.PIPE)
        assert fwd.stdin is not None and fwd.stdout is not None
        sent = int(prod.stdout.readline())
        own = json.loads(prod.stdout.readline())
        prod.wait(timeout=30)
        fwd.stdin.write("done\n")
        fwd.stdin.flush()
        f = json.loads(fwd.stdout.readline())
        fwd.wait(timeout=30)
        got = json.loads(rx.communicate(timeout=60)[0])
        # from the write, not the stamp: the producer's time between them is its own
        lat = [d - own.get(f"IMU {t}", 0) for t, d in got["imu"]]
        other = [d - own.get(f"OUTPUTS {t}", 0) for t, d in got["other"]]
        own_us = sorted(own.values()) or [0]
    except (ValueError, subprocess.TimeoutExpired) as exc:
        raise BenchError(f"{fmt}/{mix}: a helper process failed ({exc})") from exc
    finally:
        for proc in (rx, prod, fwd):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    if not lat:
        raise BenchError(f"{fmt}/{mix}: nothing reached the receiver")
    skip = len(lat) // 10  # the first tenth: start-up
    body = lat[skip:]
    third = max(1, len(body) // 3)
    first, last = sorted(body[:third]), sorted(body[-third:])
    srt = sorted(body)
    oth = sorted(other[len(other) // 10:]) or [0]
    return {
        "producer_own_median_us": float(own_us[len(own_us) // 2]),
        "other_n": len(oth) if other else 0, "other_median_us": float(oth[len(oth) // 2]),
        "other_p99_us": float(oth[int(0.99 * len(oth))]), "other_max_us": float(oth[-1]),
        "sent": sent, "measured": len(body),
        "median_us": float(srt[len(srt) // 2]), "p99_us": float(srt[int(0.99 * len(srt))]),
        "max_us": float(srt[-1]),
        "growth_us": float(last[len(last) // 2] - first[len(first) // 2]),
        "cpu_us_per_msg": 1e6 * f["cpu_s"] / max(1, f["messages"] if fmt == "mavlink"
                                                    else f["frames"]),
        "fwd_cpu_us_per_msg": 1e6 * f["fwd_cpu_s"] / max(1, f["messages"] if fmt == "mavlink"
                                                         else f["frames"]),
        "cpu_share": f["cpu_s"] / (seconds + 1.0),
        "inproc_p50_us": f["inproc_p50_us"], "inproc_p99_us": f["inproc_p99_us"],
        "per_s": (f["messages"] if fmt == "mavlink" else f["frames"]) / seconds,
    }


def latency(seconds: float) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for mix in ("imu1000", "full"):
        for fmt in ("raw", "mavlink"):
            for load in ("quiet", "loaded"):
                if load == "quiet":
                    r = end_to_end(fmt, mix, seconds)
                else:
                    with burners(2):
                        r = end_to_end(fmt, mix, seconds)
                r["loadavg_1min"] = os.getloadavg()[0]
                out[f"{mix}/{fmt}/{load}"] = r
                print(f"  {mix:8s} {fmt:8s} {load:7s} {r['per_s']:6.0f} msgs/s  "
                      f"median {r['median_us']:6.0f} us  p99 {r['p99_us']:6.0f} us  "
                      f"max {r['max_us']:7.0f} us  growth {r['growth_us']:+6.0f} us  "
                      f"CPU {r['cpu_us_per_msg']:5.1f} us/msg ({100 * r['cpu_share']:.1f} % "
                      f"of a core; forwarder's own code {r['fwd_cpu_us_per_msg']:.1f})  "
                      f"in-process p50/p99 {r['inproc_p50_us']:.0f}/"
                      f"{r['inproc_p99_us']:.0f} us  (producer's own stamp-to-write, "
                      f"not counted: median {r['producer_own_median_us']:.0f} us)  "
                      f"(load {r['loadavg_1min']:.1f})",
                      flush=True)
                if r["other_n"]:
                    print(f"  {'':8s} {'':8s} {'':7s} the 50 Hz OUTPUTS stream ("
                          f"{'OUTPUTS' if fmt == 'raw' else 'SERVO_OUTPUT_RAW'}, "
                          f"{r['other_n']} messages): median {r['other_median_us']:6.0f} us  "
                          f"p99 {r['other_p99_us']:6.0f} us  max {r['other_max_us']:7.0f} us",
                          flush=True)
    return out


def ours_at(rate: float, seconds: float, fmt: str) -> tuple[int, list[int], float]:
    rx = _py(RECEIVER, "4", fmt, "1.5")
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
    ap.add_argument("--latency-only", action="store_true", help="skip the maximum-rate part")
    args = ap.parse_args()
    figures: dict[str, object] = {}
    print(f"bench-forward: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at "
          "start (other work on the machine counts as load: 'quiet' means no burners of ours)")
    print("== bench-forward: added latency, measured end to end (producer stamp -> 4th "
          "destination), 4 destinations;")
    print("   each case quiet, then with 2 CPU burners; goal: p99 <= "
          f"{GOAL_P99_US:.0f} us at full telemetry, quiet (issue 15)", flush=True)
    lat = latency(args.seconds)
    for fmt in ("raw", "mavlink"):
        f = lat[f"full/{fmt}/quiet"]
        verdict = "meets" if f["p99_us"] <= GOAL_P99_US else "MISSES"
        print(f"  full telemetry, {fmt}, quiet: p99 {f['p99_us']:.0f} us {verdict} the goal "
              f"({f['p99_us'] / GOAL_P99_US:.2f}x of {GOAL_P99_US:.0f} us)")
    figures["latency"] = lat
    if args.latency_only:
        if args.json:
            Path(args.json).write_text(json.dumps(figures, indent=1))
        return 0
    print("== bench-forward: maximum sustained rate without loss, 4 destinations (measured in "
          "this run, ours and MAVProxy alike, 2 tries per rate each)")
    rates = [10000.0, 20000, 40000, 60000, 80000, 100000, 120000]
    res = {}
    for fmt in ("raw", "mavlink"):
        def run(r: float, s: float, fmt: str = fmt) -> tuple[int, list[int], str]:
            sent, got, cpu = ours_at(r, s, fmt)
            return sent, got, f"CPU {100 * cpu:.0f} %"
        best, lines = max_rate(run, rates, 2.0, tries=2)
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
                print(f"  ours {fmt} (4 destinations) / MAVProxy (1), both measured here: "
                      f"{best / mp_best:.1f}x (goal >= {GOAL_RATIO:.0f}x)")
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
