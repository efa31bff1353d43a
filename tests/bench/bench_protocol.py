#!/usr/bin/env python3
"""Protocol benchmarks of issue 2: streaming decode, batch decode, bytes per IMU sample.

    .venv/bin/python tests/bench/bench_protocol.py [--samples N] [--repeat R]

Peers, measured in the same run on the same samples: pymavlink (MAVLink 2,
dialect `common`) `parse_buffer` on 4 KiB chunks of HIGHRES_IMU and of
SCALED_IMU frames. Each figure is the median of R runs, timed in process CPU time
(the machine is shared: wall time would mostly measure the neighbours).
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

import numpy as np

os.environ["MAVLINK20"] = "1"  # pymavlink reads this at import: a benchmark script, not a library

from pymavlink.dialects.v20 import common as mavlink2
from rotorlink.protocol import Encoder, LogWriter, StreamDecoder, decode_log
from rotorlink.protocol.catalogue import MESSAGES
from rotorlink.protocol.codec import _pack

CHUNK = 4096


def samples(n: int, seed: int = 42) -> dict[str, np.ndarray]:
    """A board at rest: gravity on z, noise, room temperature (most raw bytes 0x00 or 0xFF)."""
    rng = np.random.default_rng(seed)
    return {
        "t_us": (np.arange(n, dtype=np.int64) * 1000 + 123_456) % 2**32,
        "accel": np.clip(rng.normal(0, 6, (n, 3)) + np.array([0, 0, 2048]), -32768,
                         32767).astype(int),
        "gyro": np.clip(rng.normal(0, 4, (n, 3)), -32768, 32767).astype(int),
        "temp": np.clip(rng.normal(0, 40, n), -32768, 32767).astype(int),
    }


def rotorlink_imu_stream(s: dict[str, np.ndarray]) -> tuple[bytes, float]:
    enc = Encoder()
    frames = []
    zeros = 0
    spec = MESSAGES["IMU"]
    for i in range(len(s["t_us"])):
        vals = [int(s["t_us"][i]), *s["accel"][i].tolist(), *s["gyro"][i].tolist(),
                int(s["temp"][i])]
        zeros += 0 in _pack(spec, i % 256, vals)[2:-4]
        frames.append(enc.encode("IMU", t_us=vals[0], accel=vals[1:4], gyro=vals[4:7],
                                 temp=vals[7]))
    return b"".join(frames), zeros / len(frames)


def rotorlink_mixed_stream(s: dict[str, np.ndarray]) -> tuple[bytes, int]:
    """The IMU samples at 1 kHz interleaved with every other telemetry stream at its
    catalogue rate (STATUS 10 Hz, GPS 10 Hz, RANGE 20 Hz, RPM 50 Hz, ...)."""
    enc = Encoder()
    others = {name: spec for name, spec in MESSAGES.items()
              if spec.direction == "board_to_host" and spec.rate_hz and name != "IMU"}
    zero = {name: {f.name: ([0] * f.count if f.is_array else 0) for f in spec.fields}
            for name, spec in others.items()}
    frames = []
    for i in range(len(s["t_us"])):
        frames.append(enc.encode("IMU", t_us=int(s["t_us"][i]), accel=s["accel"][i].tolist(),
                                 gyro=s["gyro"][i].tolist(), temp=int(s["temp"][i])))
        for name, spec in others.items():
            assert spec.rate_hz is not None
            if i % int(1000 // spec.rate_hz) == 0:
                frames.append(enc.encode(name, **zero[name]))
    return b"".join(frames), len(frames)


def rotorlink_batch_stream(s: dict[str, np.ndarray]) -> bytes:
    enc = Encoder()
    out = []
    n = len(s["t_us"]) // 8 * 8
    for i in range(0, n, 8):
        out.append(enc.encode("IMU_BATCH", t0_us=int(s["t_us"][i]), dt_us=125,
                              temp=int(s["temp"][i]), accel=s["accel"][i:i + 8].ravel().tolist(),
                              gyro=s["gyro"][i:i + 8].ravel().tolist()))
    return b"".join(out)


def mavlink_streams(s: dict[str, np.ndarray]) -> tuple[bytes, bytes]:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    ac = s["accel"] * (9.80665 / 2048)
    gy = s["gyro"] * (np.pi / 180 / 16.4)
    tc = s["temp"] / 132.48 + 25.0
    hi, sc = [], []
    for i in range(len(s["t_us"])):
        t = int(s["t_us"][i])
        a, g = ac[i].tolist(), gy[i].tolist()
        hi.append(mav.highres_imu_encode(t, *a, *g, 0.0, 0.0, 0.0, 1013.25, 0.0, 0.0,
                                         float(tc[i]), 0x1FF, 0).pack(mav))
        sc.append(mav.scaled_imu_encode(t // 1000, *[int(v) for v in s["accel"][i]],
                                        *[int(v) for v in s["gyro"][i]], 0, 0, 0,
                                        int(s["temp"][i])).pack(mav))
    return b"".join(hi), b"".join(sc)


def timed(fn: Callable[[], int], repeat: int) -> tuple[float, int]:
    times, count = [], 0
    for _ in range(repeat):
        t0 = time.process_time()
        count = fn()
        times.append(time.process_time() - t0)
    return statistics.median(times), count


def chunks(data: bytes) -> list[bytes]:
    return [data[i:i + CHUNK] for i in range(0, len(data), CHUNK)]


def stream_rotorlink(parts: list[bytes]) -> Callable[[], int]:
    def run() -> int:
        d = StreamDecoder()
        n = 0
        for p in parts:
            n += len(d.feed(p))
        assert d.frames_ok == n
        return n
    return run


def stream_mavlink(parts: list[bytes]) -> Callable[[], int]:
    def run() -> int:
        mav = mavlink2.MAVLink(None)
        n = 0
        for p in parts:
            got = mav.parse_buffer(p)
            if got:
                n += len(got)
        return n
    return run


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    n = args.samples
    s = samples(n)
    rl, zero_share = rotorlink_imu_stream(s)
    mixed, n_mixed = rotorlink_mixed_stream(s)
    rlb = rotorlink_batch_stream(s)
    hi, sc = mavlink_streams(s)
    rl_parts, hi_parts, sc_parts = chunks(rl), chunks(hi), chunks(sc)

    print(f"protocol benchmarks: {n} IMU samples, {zero_share:.0%} of IMU frames hold 0x00 "
          "before COBS, medians of", args.repeat, "runs")
    t_rl, c_rl = timed(stream_rotorlink(rl_parts), args.repeat)
    t_mx, c_mx = timed(stream_rotorlink(chunks(mixed)), args.repeat)
    t_hi, c_hi = timed(stream_mavlink(hi_parts), args.repeat)
    t_sc, c_sc = timed(stream_mavlink(sc_parts), args.repeat)
    if not c_rl == c_hi == c_sc == n or c_mx != n_mixed:
        print(f"decoded counts differ: {c_rl} {c_hi} {c_sc} (expected {n})", file=sys.stderr)
        return 1
    r_rl, r_hi, r_sc = n / t_rl, n / t_hi, n / t_sc
    print("streaming decode, 4 KiB chunks, to typed messages:")
    print(f"  rotorlink StreamDecoder IMU      {r_rl / 1e6:6.2f} M frames/s")
    print(f"  pymavlink parse_buffer HIGHRES   {r_hi / 1e6:6.2f} M frames/s   "
          f"ratio {r_rl / r_hi:5.1f}x (goal >= 10x)")
    print(f"  pymavlink parse_buffer SCALED    {r_sc / 1e6:6.2f} M frames/s   "
          f"ratio {r_rl / r_sc:5.1f}x (goal >= 10x)")
    r_mx = n_mixed / t_mx
    print(f"  rotorlink, IMU + all telemetry   {r_mx / 1e6:6.2f} M frames/s   "
          f"({n_mixed - n} other frames mixed in; {r_mx / r_hi:5.1f}x HIGHRES, "
          f"{r_mx / r_sc:5.1f}x SCALED)")

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "imu.rlog"        # reads of 4 KiB (a busy serial port)
        with LogWriter(path, autoflush=False) as w:
            for i, p in enumerate(rl_parts):
                w.write(p, t_ns=i * 1_000_000)
        can = Path(tmp) / "can.rlog"         # reads of 8 bytes (one CAN frame each)
        with LogWriter(can, autoflush=False) as w:
            for i in range(0, len(rl), 8):
                w.write(rl[i:i + 8], t_ns=i)

        def batch_bytes() -> int:
            return len(decode_log(rl)["IMU"])

        def batch_file() -> int:
            return len(decode_log(path)["IMU"])

        def batch_can() -> int:
            return len(decode_log(can)["IMU"])

        t_b, c_b = timed(batch_bytes, args.repeat)
        t_f, c_f = timed(batch_file, args.repeat)
        t_c, c_c = timed(batch_can, args.repeat)
    cap = decode_log(rl)
    ok = (c_b == c_f == c_c == n and np.array_equal(cap["IMU"]["accel"], s["accel"])
          and np.array_equal(cap["IMU"]["temp"], s["temp"]))
    if not ok:
        print("batch decode returned wrong values", file=sys.stderr)
        return 1
    r_b, r_f, r_c = n / t_b, n / t_f, n / t_c
    print("batch decode to numpy structured arrays (values checked):")
    print(f"  rotorlink decode_log(bytes)             {r_b / 1e6:6.2f} M frames/s   "
          f"ratio {r_b / r_hi:5.1f}x HIGHRES, {r_b / r_sc:5.1f}x SCALED (goal >= 40x)")
    print(f"  rotorlink decode_log(log, 4 KiB reads)  {r_f / 1e6:6.2f} M frames/s   "
          f"ratio {r_f / r_hi:5.1f}x HIGHRES, {r_f / r_sc:5.1f}x SCALED (goal >= 40x)")
    print(f"  rotorlink decode_log(log, 8 B reads)    {r_c / 1e6:6.2f} M frames/s   "
          f"ratio {r_c / r_hi:5.1f}x HIGHRES, {r_c / r_sc:5.1f}x SCALED (goal >= 40x)")

    per_single = len(rl) / n
    per_batch = len(rlb) / (n // 8 * 8)
    per_hi, per_sc = len(hi) / n, len(sc) / n
    print("bytes on the wire per IMU sample:")
    print(f"  rotorlink IMU        {per_single:5.1f}   (goal <= 26)   "
          f"{per_hi / per_single:4.2f}x fewer than HIGHRES_IMU, "
          f"{per_sc / per_single:4.2f}x fewer than SCALED_IMU")
    print(f"  rotorlink IMU_BATCH  {per_batch:5.1f}   (goal <= 16)   "
          f"{per_hi / per_batch:4.2f}x fewer than HIGHRES_IMU, "
          f"{per_sc / per_batch:4.2f}x fewer than SCALED_IMU")
    print(f"  MAVLink HIGHRES_IMU  {per_hi:5.1f}   SCALED_IMU {per_sc:5.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
