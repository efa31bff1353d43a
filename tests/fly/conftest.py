"""Shared helpers of the flight tests: fly a mission on the emulator's
coaxial rig in lockstep (`rotorlink.fly.fly_sim`: the rig's GPS site at the
mission's home, board time paced on the host's frames, waiting for them as
long as the host takes). Nothing here waits on the wall clock: a loaded
machine makes a flight slower, never different."""

from __future__ import annotations

import bisect
import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rotorlink.fly import FlightResult, FlyConfig, fly_sim, load_mission, reference_mission
from rotorlink.fly.control import Controller

REFERENCE = reference_mission()


def lapsed(result: FlightResult) -> list[str]:
    return [e["text"] for e in result.events if e["kind"] in ("lockstep_lapse", "late_start")]


def fly_on_emulator(mission_path: Path, log_dir: Path, *, seed: int = 1,
                    faults: Sequence[str] = (), controller: Controller | None = None,
                    config: FlyConfig | None = None) -> tuple[FlightResult, dict[str, Any]]:
    """One lockstep flight on a fresh emulator; the result and the
    emulator's state when it ended. A lockstep lapse (the emulator ran past
    or stopped short of the step the host expected) or a late start fails
    the test: with the emulator waiting for the host, neither can happen."""
    result = fly_sim(mission_path, log_dir, seed=seed, faults=faults, controller=controller,
                     config=config)
    assert not lapsed(result), lapsed(result)[0]
    assert result.truth_final is not None
    return result, result.truth_final


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def write_mission(path: Path, items: list[tuple[int, float, float, float, float]],
                  home: tuple[float, float, float]) -> Path:
    """items: (command, p1, lat, lon, alt relative)."""
    lines = ["QGC WPL 110",
             f"0\t1\t0\t16\t0\t0\t0\t0\t{home[0]:.9f}\t{home[1]:.9f}\t{home[2]:.6f}\t1"]
    for i, (cmd, p1, lat, lon, alt) in enumerate(items, start=1):
        lines.append(f"{i}\t0\t3\t{cmd}\t{p1:g}\t0\t0\t0\t{lat:.9f}\t{lon:.9f}\t{alt:.6f}\t1")
    path.write_text("\n".join(lines) + "\n")
    return path


def short_mission(tmp: Path, name: str = "short.waypoints") -> Path:
    """Takeoff to 5 m, one waypoint 15 m north-east at 6 m (hold 3 s), RTL, land."""
    ref = load_mission(REFERENCE)
    frame = ref.frame
    lat, lon, _ = frame.to_geodetic(10.6, 10.6)
    home = (ref.home_lat, ref.home_lon, ref.home_alt)
    return write_mission(tmp / name, [(22, 0, 0, 0, 5), (16, 3, lat, lon, 6), (20, 0, 0, 0, 0),
                                      (21, 0, 0, 0, 0)], home)


def held_height_errors(d: Path) -> dict[str, list[float]]:
    """From a flight's log: true height minus reference height at each truth
    sample taken while holding at a waypoint, by leg (an independent
    reading of flight.csv and truth.csv, to check the figures fly reports)."""
    rows = read_csv(d / "flight.csv")
    times = [int(r["t_us"]) for r in rows]
    by_leg: dict[str, list[float]] = {}
    for t in read_csv(d / "truth.csv"):
        # the step in force at the truth's own board time
        i = max(0, bisect.bisect_right(times, int(t["truth_t_us"])) - 1)
        r = rows[i]
        if r["phase"] == "hold" and rows[min(i + 1, len(rows) - 1)]["phase"] == "hold":
            by_leg.setdefault(r["leg"], []).append(-float(t["down"]) + float(r["ref_down"]))
    return by_leg


def rms(v: Sequence[float]) -> float:
    return math.sqrt(sum(e * e for e in v) / len(v))


def horizontal(a: list[float]) -> float:
    return math.hypot(a[0], a[1])
