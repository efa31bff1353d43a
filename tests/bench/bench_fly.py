"""bench-fly: the closed loop's timing on the emulator's coaxial rig.

Flies the short test mission (takeoff 5 m, one waypoint, RTL, land) twice:

1. real time (`--speed real`, no lockstep): the figures a real board would
   give over a serial link -- loop rate, period jitter (wall), host compute
   per step, and the age of the sensor data each step used (board
   timestamps). Goal: the 50 Hz of the PWM frame, with jitter well under one
   period.
2. lockstep at `--speed max`: how much faster than real time the whole
   closed loop (emulator + link + host) runs; goal: faster than real time
   (ratio > 1), so a 3-minute mission tests in under a minute.

Run from the repository root: `.venv/bin/python -m tests.bench.bench_fly`.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from rotorlink import sim
from rotorlink.fly import FlyConfig, fly, load_mission, site_params
from rotorlink.fly.simfly import START_AT_S, sim_options

from tests.fly.conftest import short_mission


def _one(mode: str, tmp: Path) -> None:
    mpath = short_mission(tmp, f"{mode}.waypoints")
    m = load_mission(mpath)
    lock = mode == "lockstep"
    cfg = FlyConfig(lockstep=lock, start_at_s=START_AT_S if lock else None)
    # real time is about the wall clock: a board that does not wait for the host
    opts = sim_options(cfg) if lock else {"speed": "real", "strict_wall": True,
                                          "extra_args": ["--no-pty"]}
    with sim.launch(rig="coaxial", seed=1, params=site_params(m), **opts) as emu:
        w0 = time.monotonic()
        r = fly(emu.url, m, tmp / mode, config=cfg)
        wall = time.monotonic() - w0
    t = r.timing
    board_s = t["steps"] * t["board_period_ms"] / 1000
    print(f"bench-fly {mode}: outcome {r.outcome}, {t['steps']} steps = {board_s:.1f} s board "
          f"in {wall:.1f} s wall")
    wp = t["wall_period_ms"]
    if lock:
        print(f"  speed: {board_s / wall:.1f}x real time (goal > 1x: ratio {board_s / wall:.1f}); "
              f"wall per step p50 {wp['p50']:.2f} ms, p99 {wp['p99']:.2f} ms, "
              f"max {wp['max']:.0f} ms; "
              f"lapses {t['lockstep_lapses']}")
    else:
        print(f"  loop rate {t['wall_rate_hz']:.2f} Hz (goal 50 Hz: ratio "
              f"{t['wall_rate_hz'] / 50:.3f}); period jitter std {wp['std']:.2f} ms, "
              f"p99 {wp['p99']:.2f} ms, max {wp['max']:.2f} ms (ratio of p99 to the 20 ms period "
              f"{wp['p99'] / 20:.2f}); missed steps {t['missed_steps']}")
    c = t["compute_us"]
    print(f"  host compute per step p50 {c['p50']:.0f} us, p99 {c['p99']:.0f} us "
          f"({c['p99'] / 200:.1f}% of the 20 ms period at p99)")
    for k in ("imu", "gps", "range"):
        a = t.get(f"age_{k}_ms")
        if a:
            print(f"  age of {k.upper()} data used: mean {a['mean']:.1f} ms, "
                  f"p99 {a['p99']:.1f} ms, max {a['max']:.1f} ms")


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="bench-fly-") as tmp:
        for mode in ("real", "lockstep"):
            _one(mode, Path(tmp))
    return 0


if __name__ == "__main__":
    sys.exit(main())
