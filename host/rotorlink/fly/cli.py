"""`rotorlink fly URL MISSION`: fly a QGC WPL 110 mission through the board."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import sys
from pathlib import Path
from typing import Any

from rotorlink.fly.control import Controller, PidController, PidGains
from rotorlink.fly.errors import ControllerError
from rotorlink.fly.flight import FlyConfig, fly, lockstep_lead_ms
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


def _run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission)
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
    cfg = FlyConfig(period_ms=args.period_ms, lockstep=args.lockstep, start_at_s=args.start_at)
    log_dir = args.log_dir or f"flight-{Path(args.mission).stem}"
    if args.lockstep:
        print(f"lockstep: the emulator must run with --pace-lead-ms "
              f"{lockstep_lead_ms(args.period_ms)}", file=sys.stderr)
    result = fly(args.url, mission, log_dir, controller=controller, mixer=mixer, config=cfg,
                 overwrite=args.force, forward_to=args.forward,
                 forward_format=args.forward_format)
    for e in result.events:
        if e["kind"] not in ("board_text",):
            print(f"{e['t_us'] / 1e6:9.3f} s  {e['kind']:<18} {e['text']}")
    t = result.timing
    print(f"{result.outcome}: {result.steps} steps at {t['board_rate_hz']:.0f} Hz board time; "
          f"log in {result.log_dir} (flight sha256 {result.flight_sha256[:16]})")
    if args.json:
        print(json.dumps(t, indent=1))
    return 0 if result.ok else 1


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "fly", help="fly a QGC WPL 110 mission through the board (closed loop)",
        description="Arm, fly the mission (takeoff, waypoints, RTL, land), disarm; write a log "
                    "and plots of reference against actual.")
    p.add_argument("url", help="board URL (serial device, socket://, udp://, can://)")
    p.add_argument("mission", help="QGC WPL 110 waypoint file (Mission Planner / QGroundControl)")
    p.add_argument("--log-dir", help="where the log and plots go (default flight-MISSION)")
    p.add_argument("--force", action="store_true", help="overwrite a previous log in --log-dir")
    p.add_argument("--mixer", default=str(DEFAULT_MIXER),
                   help="mixer TOML (default: the coaxial helicopter's)")
    p.add_argument("--controller", help="MODULE:NAME or PATH.py:NAME (default: the PID cascade)")
    p.add_argument("--gains", help="TOML of PidGains overrides for the default controller")
    p.add_argument("--period-ms", type=float, default=20.0, help="control period (board time)")
    p.add_argument("--lockstep", action="store_true",
                   help="step the emulator (--speed max) one period per frame: reproducible")
    p.add_argument("--start-at", type=float, metavar="S",
                   help="start the mission at this board time (s), for reproducible runs")
    p.add_argument("--json", action="store_true", help="print the loop timing as JSON")
    from rotorlink.forward import add_forward_args

    add_forward_args(p)
    p.set_defaults(func=_run)
