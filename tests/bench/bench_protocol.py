#!/usr/bin/env python3
"""Protocol benchmarks (issues 2 and 15): streaming decode at 8, 64 and 4096-byte reads,
batch decode of a log written from 8-byte reads, bytes per IMU sample.

    .venv/bin/python tests/bench/bench_protocol.py [--seconds S] [--rounds R]

The stream is a recorded emulator run of the thrust stand (seed 1): HELLO, ARM,
the throttle ramped up and held with SET_OUTPUTS every 5 ms, so the IMU (1 kHz)
sees the motors, beside every other stream the board sends (LOADCELL, RPM,
OUTPUTS, RC_INPUT, STATUS, POWER, RANGE, GPS, TEXT...). The peer streams hold
the same messages in MAVLink 2 (dialect `common`): each of our messages becomes
its nearest MAVLink message with the same values (IMU as SCALED_IMU, raw integers
like ours, or as HIGHRES_IMU, SI floats), so both sides decode the same board.

Fairness: in every round each side runs once, the order alternating from round to
round, timed in process CPU time (the machine is shared: wall time would mostly
measure the neighbours). A ratio is computed per round (peer time / our time for
the same messages) and printed as the median with the spread (min-max) of the
rounds. Both sides do the same work: every message is delivered as a typed object
and, for every IMU sample, the consumer reads its time, accel, gyro and temperature
through the object's attributes (ours: ``m.t_us, m.accel, m.gyro, m.temp``;
pymavlink's: ``m.time_boot_ms, (m.xacc, m.yacc, m.zacc), ...``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

os.environ["MAVLINK20"] = "1"  # pymavlink reads this at import: a benchmark script, not a library

from pymavlink.dialects.v20 import common as mavlink2
from rotorlink.protocol import (
    Encoder,
    LogWriter,
    Message,
    StreamDecoder,
    decode_log,
)
from rotorlink.protocol.messages import IMU

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "protocol"))
import protocol_testutil

READ_SIZES = (8, 64, 4096)
ARM_MAGIC = 0x214D5241
GOAL_STREAM = {8: 10.0, 64: 20.0, 4096: 10.0}
GOAL_BATCH = 40.0


def record_stand(seconds: float, seed: int = 1) -> bytes:
    """Every board-to-host byte of an emulated thrust-stand run, read every 250 us
    (the motors ramp over 2 s to 1400 us, then hold)."""
    return protocol_testutil.record_stand(int(seconds * 1000), seed, ramp_us_per_step=1)


def mavlink_peer(events: list[Any], highres: bool) -> bytes:
    """The same board in MAVLink 2: each message as its nearest common-dialect message."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    ac, gy = 9.80665 / 2048, np.pi / 180 / 16.4
    for m in events:
        name = m.name
        if name == "IMU":
            a, g = m.accel, m.gyro
            if highres:
                msg = mav.highres_imu_encode(m.t_us, a[0] * ac, a[1] * ac, a[2] * ac,
                                             g[0] * gy, g[1] * gy, g[2] * gy, 0.0, 0.0, 0.0,
                                             1013.25, 0.0, 0.0, m.temp / 132.48 + 25.0,
                                             0x1FF, 0)
            else:
                msg = mav.scaled_imu_encode(m.t_us // 1000, *a, *g, 0, 0, 0, m.temp)
        elif name == "GPS":
            msg = mav.gps_raw_int_encode(m.t_us, m.fix_type, m.lat, m.lon, m.hmsl,
                                         m.pdop, 65535, 0, 0, m.num_sv)
        elif name == "OUTPUTS":
            msg = mav.servo_output_raw_encode(m.t_us, 0, *m.pulse_us)
        elif name == "RC_INPUT":
            c = m.channels
            msg = mav.rc_channels_encode(m.t_us // 1000, m.field("count"), *c, 0, 0, 255)
        elif name == "RANGE":
            msg = mav.distance_sensor_encode(m.t_us // 1000, 2, 600, m.distance // 10, 1, 0,
                                             25, 0)
        elif name == "STATUS":
            msg = mav.sys_status_encode(m.sensors_present, m.sensors_present,
                                        m.sensors_healthy, m.load_permille,
                                        m.battery_mv, -1, -1, 0, 0, 0, 0, 0, 0)
        elif name == "POWER":
            msg = mav.battery_status_encode(0, 0, 0, 32767, [m.voltage] + [65535] * 9,
                                            m.current // 10, m.consumed, -1, -1)
        elif name == "RPM":
            msg = mav.raw_rpm_encode(0, float(m.rpm[0]))
        elif name == "LOADCELL":
            msg = mav.named_value_float_encode(m.t_us // 1000, b"thrust", float(m.value[0]))
        elif name == "TEXT":
            msg = mav.statustext_encode(m.severity, bytes(m.text)[:50])
        elif name == "ACK":
            msg = mav.command_ack_encode(400, 0)
        else:
            msg = mav.heartbeat_encode(18, 8, 0, 0, 0)
        out.append(msg.pack(mav))
    return b"".join(out)


def cut(data: bytes, size: int) -> list[bytes]:
    return [data[i:i + size] for i in range(0, len(data), size)]


def ours_stream(parts: list[bytes]) -> Callable[[], int]:
    def run() -> int:
        feed = StreamDecoder().feed
        imu = IMU
        n = 0
        for p in parts:
            for m in feed(p):
                if type(m) is imu:
                    _ = (m.t_us, m.accel, m.gyro, m.temp)
                n += 1
        return n
    return run


def peer_stream(parts: list[bytes], highres: bool) -> Callable[[], int]:
    imu_id = 105 if highres else 26  # HIGHRES_IMU or SCALED_IMU

    def run() -> int:
        parse = mavlink2.MAVLink(None).parse_buffer
        n = 0
        for p in parts:
            for m in parse(p) or ():
                if m.id == imu_id:
                    # the two differ only in the time field's name; the test of
                    # a local costs nanoseconds against pymavlink's microseconds
                    _ = (m.time_usec if highres else m.time_boot_ms, (m.xacc, m.yacc, m.zacc),
                         (m.xgyro, m.ygyro, m.zgyro), m.temperature)
                n += 1
        return n
    return run


def peer_batch(data: bytes) -> Callable[[], int]:
    """pymavlink has no batch decoder: the closest available is parse_buffer over the
    whole recording in 4 KiB reads (its fastest read size), the IMU columns gathered
    into numpy arrays of the same shape as ours."""
    parts = cut(data, 4096)

    def run() -> int:
        parse = mavlink2.MAVLink(None).parse_buffer
        t: list[int] = []
        acc: list[tuple[int, int, int]] = []
        gyr: list[tuple[int, int, int]] = []
        tmp: list[int] = []
        n = 0
        for p in parts:
            for m in parse(p) or ():
                if m.id == 26:
                    t.append(m.time_boot_ms)
                    acc.append((m.xacc, m.yacc, m.zacc))
                    gyr.append((m.xgyro, m.ygyro, m.zgyro))
                    tmp.append(m.temperature)
                n += 1
        cols = (np.array(t, np.uint32), np.array(acc, np.int16), np.array(gyr, np.int16),
                np.array(tmp, np.int16))
        assert len(cols[1]) == len(t)
        return n
    return run


def ours_batch(path: Path) -> Callable[[], int]:
    def run() -> int:
        cap = decode_log(path)
        imu = cap["IMU"]
        _ = (imu["t_us"], imu["accel"], imu["gyro"], imu["temp"])
        return sum(len(cap[k]) for k in cap.names())
    return run


def interleaved(sides: dict[str, Callable[[], int]], rounds: int
                ) -> tuple[dict[str, list[float]], dict[str, int]]:
    """CPU seconds of each side in each round; the order alternates every round."""
    names = list(sides)
    times: dict[str, list[float]] = {k: [] for k in names}
    counts: dict[str, int] = {}
    for r in range(rounds):
        for k in (names if r % 2 == 0 else names[::-1]):
            t0 = time.process_time()
            counts[k] = sides[k]()
            times[k].append(time.process_time() - t0)
    return times, counts


def ratio_line(label: str, ours: list[float], peer: list[float], n: int, goal: float) -> str:
    ratios = [p / o for o, p in zip(ours, peer, strict=True)]
    med = statistics.median(ratios)
    rate = n / statistics.median(ours)
    verdict = "meets" if min(ratios) >= goal else ("median meets" if med >= goal else "BELOW")
    return (f"  {label:<34} {rate / 1e6:5.2f} M msg/s  ratio {med:5.1f}x "
            f"(spread {min(ratios):.1f}-{max(ratios):.1f}x)  goal >= {goal:.0f}x: {verdict}")


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.1f} (1 min), {five:.1f} (5 min) on {os.cpu_count()} cores"


def wire_sizes() -> None:
    """Bytes per IMU sample: single IMU frames, IMU_BATCH, MAVLink's IMU messages."""
    rng = np.random.default_rng(42)
    n = 8000
    accel = np.clip(rng.normal(0, 6, (n, 3)) + np.array([0, 0, 2048]), -32768, 32767).astype(int)
    gyro = np.clip(rng.normal(0, 4, (n, 3)), -32768, 32767).astype(int)
    temp = np.clip(rng.normal(0, 40, n), -32768, 32767).astype(int)
    enc = Encoder()
    single = b"".join(enc.encode("IMU", t_us=1000 * i, accel=accel[i].tolist(),
                                 gyro=gyro[i].tolist(), temp=int(temp[i])) for i in range(n))
    batch = b"".join(enc.encode("IMU_BATCH", t0_us=1000 * i, dt_us=125, temp=int(temp[i]),
                                accel=accel[i:i + 8].ravel().tolist(),
                                gyro=gyro[i:i + 8].ravel().tolist()) for i in range(0, n, 8))
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    hi = len(mav.highres_imu_encode(0, *[0.1] * 6, 0.0, 0.0, 0.0, 1013.25, 0.0, 0.0, 30.0,
                                    0x1FF, 0).pack(mav))
    sc = len(mav.scaled_imu_encode(0, *accel[0].tolist(), *gyro[0].tolist(), 0, 0, 0,
                                   int(temp[0])).pack(mav))
    per_single, per_batch = len(single) / n, len(batch) / n
    print("bytes on the wire per IMU sample (a board at rest, the densest case for 0x00):")
    print(f"  rotorlink IMU        {per_single:5.1f}   (goal <= 26)   "
          f"{hi / per_single:4.2f}x fewer than HIGHRES_IMU, {sc / per_single:4.2f}x fewer "
          "than SCALED_IMU")
    print(f"  rotorlink IMU_BATCH  {per_batch:5.1f}   (goal <= 16)   "
          f"{hi / per_batch:4.2f}x fewer than HIGHRES_IMU, {sc / per_batch:4.2f}x fewer "
          "than SCALED_IMU")
    print(f"  MAVLink HIGHRES_IMU  {hi:5.1f}   SCALED_IMU {sc:5.1f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0,
                    help="board seconds of the recorded stand run (default 20)")
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args(argv)
    print(f"protocol benchmarks; at start: {load()}")
    ours = record_stand(args.seconds)
    d = StreamDecoder()
    events = d.feed(ours)
    if d.frames_ok != len(events) or not all(isinstance(e, Message) for e in events):
        print(f"the recording does not decode cleanly: {d.counters()}", file=sys.stderr)
        return 1
    msgs: list[Message] = [e for e in events if isinstance(e, Message)]
    n = len(msgs)
    n_imu = sum(type(m) is IMU for m in msgs)
    sc, hi = mavlink_peer(msgs, False), mavlink_peer(msgs, True)
    print(f"stream: emulated thrust stand, {args.seconds:g} board seconds, {n} messages "
          f"({n_imu} IMU), {len(ours)} bytes; MAVLink peers {len(sc)} B (SCALED_IMU), "
          f"{len(hi)} B (HIGHRES_IMU); {args.rounds} interleaved rounds")
    print("streaming decode to typed messages, IMU fields read on both sides "
          "(rate = ours; ratio = pymavlink parse_buffer CPU time / ours):")
    for size in READ_SIZES:
        sides = {"ours": ours_stream(cut(ours, size)),
                 "scaled": peer_stream(cut(sc, size), False),
                 "highres": peer_stream(cut(hi, size), True)}
        times, counts = interleaved(sides, args.rounds)
        if set(counts.values()) != {n}:
            print(f"decoded counts differ at {size}-byte reads: {counts} (expected {n})",
                  file=sys.stderr)
            return 1
        goal = GOAL_STREAM[size]
        print(ratio_line(f"{size} B reads vs SCALED_IMU", times["ours"], times["scaled"], n,
                         goal))
        print(ratio_line(f"{size} B reads vs HIGHRES_IMU", times["ours"], times["highres"], n,
                         goal))

    with tempfile.TemporaryDirectory() as tmp:
        can = Path(tmp) / "can.rlog"         # reads of 8 bytes (one CAN frame each)
        with LogWriter(can, autoflush=False) as w:
            for i in range(0, len(ours), 8):
                w.write(ours[i:i + 8], t_ns=i)
        cap = decode_log(can)
        imu = cap["IMU"]
        want = np.array([m.accel for m in msgs if type(m) is IMU])
        if sum(len(cap[k]) for k in cap.names()) != n or not np.array_equal(imu["accel"],
                                                                             want):
            print("batch decode returned wrong values", file=sys.stderr)
            return 1
        times, counts = interleaved({"ours": ours_batch(can), "peer": peer_batch(sc)},
                                    args.rounds)
    if set(counts.values()) != {n}:
        print(f"batch decoded counts differ: {counts} (expected {n})", file=sys.stderr)
        return 1
    print("batch decode of a log written from 8-byte reads (CAN) to numpy columns; "
          "pymavlink has no batch decoder, the closest available peer is its parse_buffer "
          "over the whole MAVLink recording in 4 KiB reads gathering the same IMU columns "
          "into numpy:")
    print(ratio_line("decode_log(8 B-read log)", times["ours"], times["peer"], n, GOAL_BATCH))
    wire_sizes()
    print(f"at end: {load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
