"""Shared helpers of the flight tests: fly a mission on the emulator's
coaxial rig in lockstep, with the rig's GPS origin at the mission's home."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from rotorlink import sim
from rotorlink.fly import FlightResult, FlyConfig, Mission, fly, load_mission, lockstep_lead_ms
from rotorlink.fly.control import Controller

HERE = Path(__file__).parent
REFERENCE = HERE / "reference_mission.waypoints"
START_AT_S = 3.0
TOLERANT = FlyConfig(lockstep=False, failsafe_ms=3000)
TOLERANT_SPEED = 2
"""For the flights whose checks are not about reproducibility or the failsafe:
the emulator at 2x real time without pacing (a board that does not wait for
the host, as a real one), the host stepping on the board's data (no
lockstep; late steps are skipped and counted), the board holding the last
outputs up to 3 s (not 0.3 s) when the host stalls. (Paced, the emulator runs
past a stalled host by the stall and stays that far ahead, a standing
latency; at --speed max with lockstep, a stall longer than the pacing's
0.25 s wall loses the flight: docs/requests/fly.md.)"""


def site_params(m: Mission) -> dict[str, Any]:
    return {"site": {"lat": m.home_lat, "lon": m.home_lon, "height": m.home_alt}}


def lapsed(result: FlightResult) -> list[str]:
    return [e["text"] for e in result.events if e["kind"] in ("lockstep_lapse", "late_start")]


def fly_on_emulator(mission_path: Path, log_dir: Path, *, seed: int = 1,
                    faults: tuple[str, ...] = (), controller: Controller | None = None,
                    config: FlyConfig | None = None, speed: str | float = "max",
                    attempts: int = 2) -> tuple[FlightResult, dict[str, Any]]:
    """Fly on a fresh emulator; returns the result and the final truth.

    The emulator waits for the host's next frame only 0.25 s (wall); on a
    loaded machine a host step can take longer, the emulator runs free and
    the run shows a `lockstep_lapse` event (docs/requests/fly.md asks the sim
    for a longer wait). Such a run says nothing about the code under test, so
    it is flown again on a fresh emulator, up to `attempts` times."""
    for attempt in range(attempts):
        d = log_dir if attempt == 0 else log_dir.with_name(f"{log_dir.name}-retry{attempt}")
        result, final = _fly_once(mission_path, d, seed, faults, controller, config, speed)
        if not lapsed(result):
            break
    return result, final


def _fly_once(mission_path: Path, log_dir: Path, seed: int, faults: tuple[str, ...],
              controller: Controller | None, config: FlyConfig | None,
              speed: str | float) -> tuple[FlightResult, dict[str, Any]]:
    m = load_mission(mission_path)
    if controller is not None:
        controller.reset()
    cfg = config or FlyConfig(lockstep=True, start_at_s=START_AT_S)
    extra = ["--wait-client", "--no-pty", "--pace-lead-ms",
             lockstep_lead_ms(cfg.period_ms) if cfg.lockstep else "0"]
    if cfg.lockstep:
        # wait up to 2 s (wall) for a host step held up by a loaded machine,
        # instead of the default 0.25 s after which board time runs free
        extra += ["--pace-wait-s", "2"]
    with sim.launch(rig="coaxial", seed=seed, speed=speed, params=site_params(m), faults=faults,
                    extra_args=extra) as emu:
        result = fly(emu.url, m, log_dir, controller=controller, config=cfg, truth=emu.truth)
        emu.wait_board_time(emu.board_time() + 500_000)
        final = emu.truth()
    return result, final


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


def horizontal(a: list[float]) -> float:
    return math.hypot(a[0], a[1])
