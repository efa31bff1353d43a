"""Fly a mission on the emulator's coaxial helicopter, started at the
mission's home: `fly_sim(mission, log_dir)` (what `rotorlink fly - --sim
coaxial MISSION` runs).

    from rotorlink.fly.simfly import fly_sim, reference_mission
    result = fly_sim(reference_mission(), "flight-ref")
    print(result.landed_from_home_m, result.height_rms_m)

The emulator's GPS site is the mission's home (latitude, longitude, and the
home altitude as the height above the ellipsoid), so the helicopter stands
at home when it boots. Lockstep (the default) steps the emulator one control
period per frame at `--speed max`: reproducible, faster than real time, and
it cannot fall behind on a busy machine, since the board waits for the host.
Without lockstep the emulator keeps its host-paced real time, the way a
board would run.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from rotorlink.fly.control import Controller
from rotorlink.fly.flight import FlightResult, FlyConfig, fly, lockstep_lead_ms
from rotorlink.fly.mission import Mission, load_mission
from rotorlink.fly.mixer import Mixer

START_AT_S = 5.0
"""Board time the mission starts at in lockstep, so that a seed gives one
flight: until the host's first frame the emulator runs free (in 20 ms calls),
and the set-up takes a few hundred ms of board time at most."""
PACE_WAIT_S = 3600.0
"""The emulator's --pace-wait-s in lockstep: however long (wall) the host is
held up, board time waits for its next frame (the longest wait it takes)."""


def reference_mission() -> Path:
    """The packaged reference mission (the paper's takeoff, WP2-4, RTL, land)."""
    return Path(str(resources.files("rotorlink.fly") / "reference_mission.waypoints"))


def site_params(mission: Mission) -> dict[str, Any]:
    """Emulator parameters that put the GPS site at the mission's home."""
    return {"site": {"lat": mission.home_lat, "lon": mission.home_lon,
                     "height": mission.home_alt}}


def sim_options(config: FlyConfig) -> dict[str, Any]:
    """`sim.launch()` keyword arguments for a flight with `config`.

    Lockstep: `--speed max`, paced on our frames with the lockstep lead
    (`--pace-lead-ms`), waiting for us as long as it takes (`--pace-wait-s`),
    board time held at 0 until we connect (`--wait-client`). And without the
    emulator's host pacing (`strict_wall`): lockstep is the stricter pacing
    already (the board never gets a period ahead of our frames), while the
    host pacing's short calls (a quarter of its lead) would let a frame land
    between two calls instead of at the stall, and its limit would cut the run
    before our first frame at a board time set by how fast the host read:
    both would tie the step grid to the wall clock. Otherwise: host-paced real
    time (the emulator's default), as a board runs."""
    extra = ["--no-pty", "--wait-client"]
    if not config.lockstep:
        return {"speed": "real", "extra_args": extra}
    extra += ["--pace-lead-ms", lockstep_lead_ms(config.period_ms),
              "--pace-wait-s", f"{PACE_WAIT_S:g}"]
    return {"speed": "max", "extra_args": extra, "strict_wall": True}


def fly_sim(mission: Mission | str | Path, log_dir: str | Path, *, seed: int = 1,
            config: FlyConfig | None = None, speed: str | float | None = None,
            faults: Sequence[str] = (), params: Mapping[str, Any] | None = None,
            controller: Controller | None = None, mixer: Mixer | None = None,
            overwrite: bool = False, forward_to: Sequence[str] = (),
            forward_format: str = "raw") -> FlightResult:
    """Start the coaxial emulator at the mission's home, fly, stop it.

    `config` defaults to lockstep from `START_AT_S`; `speed` overrides the
    emulator's (lockstep needs "max"); `faults` are emulator fault specs
    (`link_drop@14000`, ...); `params` more emulator parameters (the site is
    the mission's). The log directory also gets the emulator's `truth.csv`,
    and the result's `truth_final` its state when the flight ended."""
    from rotorlink import sim

    m = mission if isinstance(mission, Mission) else load_mission(mission)
    cfg = config or FlyConfig(lockstep=True, start_at_s=START_AT_S)
    opts = sim_options(cfg)
    if speed is not None:
        opts["speed"] = speed
    p: dict[str, Any] = dict(params or {})
    site = dict(p.get("site", {}))
    p["site"] = site_params(m)["site"] | site
    with sim.launch(rig="coaxial", seed=seed, params=p, faults=tuple(faults), **opts) as emu:
        return fly(emu.url, m, log_dir, controller=controller, mixer=mixer, config=cfg,
                   truth=emu.truth, overwrite=overwrite, forward_to=forward_to,
                   forward_format=forward_format)
