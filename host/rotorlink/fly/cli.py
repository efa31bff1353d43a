"""`rotorlink fly URL MISSION`: fly a QGC WPL 110 mission through the board."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import math
import sys
from pathlib import Path
from typing import Any

from rotorlink.fly.control import Controller, PidController, PidGains
from rotorlink.fly.errors import ConfigError, ControllerError
from rotorlink.fly.flight import FlightResult, FlyConfig, fly, strict_json
from rotorlink.fly.mission import load_mission
from rotorlink.fly.mixer import DEFAULT_MIXER, load_mixer


def load_controller(spec: str) -> Controller:
    """`MODULE:NAME` or `PATH.py:NAME` -> an instance (NAME is a class or a
    factory called without arguments)."""
    if ":" not in spec:
        raise ControllerError(f"controller {spec!r}: expected MODULE:NAME or PATH.py:NAME")
    where, name = spec.rsplit(":", 1)
    try:
        if where.endswith(".py"):
            path = Path(where)
            if not path.is_file():
                raise ControllerError(f"controller {spec!r}: no file {where}")
            mspec = importlib.util.spec_from_file_location(f"rotorlink_user_{path.stem}", path)
            if mspec is None or mspec.loader is None:
                raise ControllerError(f"controller {spec!r}: cannot load {where}")
            mod = importlib.util.module_from_spec(mspec)
            mspec.loader.exec_module(mod)
        else:
            mod = importlib.import_module(where)
    except ControllerError:
        raise
    except Exception as exc:
        raise ControllerError(f"controller {spec!r}: import failed: {type(exc).__name__}: {exc}"
                              ) from exc
    obj: Any = getattr(mod, name, None)
    if obj is None:
        raise ControllerError(f"controller {spec!r}: {where} has no {name}")
    ctl = obj() if callable(obj) else obj
    for meth in ("reset", "update"):
        if not callable(getattr(ctl, meth, None)):
            raise ControllerError(f"controller {spec!r}: {name} has no {meth}() method")
    return ctl


def _mission_path(arg: str) -> str:
    """MISSION as given, or the packaged reference mission for `reference`."""
    if arg == "reference" and not Path(arg).exists():
        from rotorlink.fly.simfly import reference_mission

        return str(reference_mission())
    return arg


def _report(result: FlightResult) -> dict[str, Any]:
    """What `--json` prints: the flight's figures, its outcome and timing."""
    return {"outcome": result.outcome, "ok": result.ok, "steps": result.steps,
            "log_dir": result.log_dir, "flight_sha256": result.flight_sha256,
            "landed_from_home_m": result.landed_from_home_m,
            "height_rms_m": result.height_rms_m, "figures_from": result.figures_from,
            "timing": result.timing}


def _run(args: argparse.Namespace) -> int:
    if args.sim is not None and args.sim != "coaxial":
        raise ConfigError(f"--sim {args.sim}: fly needs the coaxial helicopter (--sim coaxial)")
    if args.sim is None and args.url == "-":
        raise ConfigError("URL '-' needs --sim coaxial (or give the board's URL)")
    if args.sim is not None and args.url != "-":
        raise ConfigError(f"give URL '-' with --sim (not {args.url!r})")
    if args.sim is None and (args.seed is not None or args.speed is not None or args.fault):
        raise ConfigError("--seed, --speed and --fault configure the emulator: use them with "
                          "--sim coaxial")
    mission_path = _mission_path(args.mission)
    mission = load_mission(mission_path)
    mixer = load_mixer(args.mixer)
    if args.controller:
        controller = load_controller(args.controller)
    else:
        gains = PidGains()
        if args.gains:
            import tomllib

            try:
                data = tomllib.loads(Path(args.gains).read_text(encoding="utf-8"))
            except (OSError, tomllib.TOMLDecodeError) as exc:
                raise ControllerError(f"{args.gains}: {exc}") from exc
            gains = PidGains.from_dict(data, args.gains)
        controller = PidController(gains)
    lockstep = args.lockstep if args.lockstep is not None else args.sim is not None
    start_at = args.start_at
    if start_at is None and lockstep and args.sim is not None:
        from rotorlink.fly.simfly import START_AT_S

        start_at = START_AT_S
    cfg = FlyConfig(period_ms=args.period_ms, lockstep=lockstep, start_at_s=start_at)
    log_dir = args.log_dir or f"flight-{Path(mission_path).stem}"
    if args.sim is not None:
        from rotorlink.fly.simfly import fly_sim

        speed: str | float | None = None
        if args.speed is not None:
            speed = args.speed if args.speed in ("real", "max") else _speed(args.speed)
        result = fly_sim(mission, log_dir, seed=1 if args.seed is None else args.seed,
                         config=cfg, speed=speed, faults=args.fault, controller=controller,
                         mixer=mixer, overwrite=args.force, forward_to=args.forward,
                         forward_format=args.forward_format)
    else:
        if lockstep:
            from rotorlink.fly.simfly import sim_options

            opts = sim_options(cfg)
            print("lockstep: the emulator must run with --speed max --strict-wall "
                  + " ".join(a for a in opts["extra_args"] if a != "--no-pty"),
                  file=sys.stderr)
        result = fly(args.url, mission, log_dir, controller=controller, mixer=mixer, config=cfg,
                     overwrite=args.force, forward_to=args.forward,
                     forward_format=args.forward_format)
    if args.json:
        print(json.dumps(strict_json(_report(result)), indent=1, allow_nan=False))
        return 0 if result.ok else 1
    for e in result.events:
        if e["kind"] not in ("board_text",):
            print(f"{e['t_us'] / 1e6:9.3f} s  {e['kind']:<18} {e['text']}")
    t = result.timing
    print(f"{result.outcome}: {result.steps} steps at {t['board_rate_hz']:.0f} Hz board time; "
          f"log in {result.log_dir} (flight sha256 {result.flight_sha256[:16]})")
    src = "true position" if result.figures_from == "truth" else "estimate"
    if result.landed_from_home_m is not None:
        print(f"landed {result.landed_from_home_m:.2f} m from home ({src})")
    wps = [leg for leg in mission.legs if leg.command == "NAV_WAYPOINT"]
    for leg, rms in zip(wps, result.height_rms_m, strict=True):
        held = "not held" if rms is None else f"{rms:.3f} m RMS"
        print(f"waypoint line {leg.line}: height {-leg.down:.1f} m, {held} ({src})")
    return 0 if result.ok else 1


def _speed(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"--speed {text!r}: expected real, max or a factor > 0")
    return v


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "fly", help="fly a QGC WPL 110 mission through the board (closed loop)",
        description="Arm, fly the mission (takeoff, waypoints, RTL, land), disarm; write a log "
                    "and plots of reference against actual. With --sim coaxial the emulated "
                    "helicopter starts at the mission's home by itself.")
    p.add_argument("url", help="board URL (serial device, socket://, udp://, can://); "
                              "'-' with --sim")
    p.add_argument("mission", help="QGC WPL 110 waypoint file (Mission Planner / QGroundControl); "
                                   "'reference' for the packaged reference mission")
    p.add_argument("--sim", metavar="RIG",
                   help="start the emulator (coaxial) at the mission's home and fly it; URL is "
                        "'-'; lockstep unless --no-lockstep")
    p.add_argument("--seed", type=int, help="with --sim: the emulator's seed (default 1)")
    p.add_argument("--speed", help="with --sim: the emulator's speed (real, N or max; default "
                                   "max in lockstep, else real)")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="with --sim: an emulator fault (repeatable), e.g. link_drop@14000, "
                        "gps_loss@16000")
    p.add_argument("--log-dir", help="where the log and plots go (default flight-MISSION)")
    p.add_argument("--force", action="store_true", help="overwrite a previous log in --log-dir")
    p.add_argument("--mixer", default=str(DEFAULT_MIXER),
                   help="mixer TOML (default: the coaxial helicopter's)")
    p.add_argument("--controller", help="MODULE:NAME or PATH.py:NAME (default: the PID cascade)")
    p.add_argument("--gains", help="TOML of PidGains overrides for the default controller")
    p.add_argument("--period-ms", type=float, default=20.0, help="control period (board time)")
    p.add_argument("--lockstep", action=argparse.BooleanOptionalAction, default=None,
                   help="step the emulator (--speed max) one period per frame: reproducible "
                        "(default with --sim)")
    p.add_argument("--start-at", type=float, metavar="S",
                   help="start the mission at this board time (s), for reproducible runs "
                        "(default with --sim in lockstep: 5)")
    p.add_argument("--json", action="store_true",
                   help="print the outcome, landed_from_home_m, height_rms_m (one per waypoint) "
                        "and the loop timing as JSON")
    from rotorlink.forward import add_forward_args

    add_forward_args(p)
    p.set_defaults(func=_run)
