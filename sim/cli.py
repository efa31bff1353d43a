"""Command line of the emulator: ``python -m rotorlink.sim`` and ``rotorlink sim``
share this parser and handler."""

from __future__ import annotations

import argparse
import sys

from rotorlink.sim.errors import ParamsError, SimError
from rotorlink.sim.faults import KINDS, PilotStep, load_pilot, load_scenario, parse_spec
from rotorlink.sim.lib import RIGS


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rig", default="still", help=f"physics rig: {', '.join(RIGS)} (default still)")
    p.add_argument("--params", metavar="FILE", help="rig parameters (TOML, see sim/README.md)")
    p.add_argument("--seed", type=int, default=1, help="seed of every noise source (default 1)")
    p.add_argument("--speed", default="real", help="real (default), a factor N, or max")
    p.add_argument("--strict-wall", action="store_true",
                   help="board time follows the wall clock (real or N x) whether or not the host "
                        "reads; default: host-paced, board time never runs more than "
                        "--host-lead-ms past the oldest byte a link client has not read")
    p.add_argument("--host-lead-ms", type=float, default=20.0,
                   help="host-paced mode: board time runs at most this far past the oldest byte "
                        "a link client has not read yet (default 20)")
    p.add_argument("--host-wait-s", type=float, default=5.0,
                   help="host-paced mode: a link client that reads nothing for this long (wall) "
                        "while bytes wait counts as gone and the board runs on (default 5)")
    p.add_argument("--lockstep-ms", type=float, default=0.0, metavar="PERIOD",
                   help="lockstep: each host frame lets board time run exactly PERIOD ms past "
                        "where the last step ended (T0 + k PERIOD), and board time holds there "
                        "until the next frame for as long as the host stays linked (no timeout); "
                        "replaces --pace-lead-ms; default 0 = off")
    p.add_argument("--pace-lead-ms", type=float, default=20.0,
                   help="fast modes: board time runs at most this far ahead of the host's last "
                        "frame while the host is sending (default 20; 0 = off)")
    p.add_argument("--pace-wait-s", type=float, default=0.25,
                   help="fast modes: how long (wall seconds) pacing keeps waiting for the host's "
                        "next frame before board time runs free again (default 0.25); a slow "
                        "host on a loaded machine needs more for lockstep runs")
    p.add_argument("--tcp-port", type=int, default=0, help="link TCP port (default: any free)")
    p.add_argument("--control-port", type=int, default=0, help="control TCP port (default: any)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--no-pty", action="store_true", help="no pty endpoint")
    p.add_argument("--can", metavar="IFACE[:CHANNEL]",
                   help="also carry the link on CAN: virtual[:CH] or udp_multicast[:GROUP]")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help=f"NAME[:k=v,...][@START_MS[+DURATION_MS]]; kinds: {', '.join(KINDS)}")
    p.add_argument("--scenario", metavar="FILE", help="TOML fault schedule ([[fault]] entries)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds of board time")
    p.add_argument("--image", metavar="FILE", help="firmware image (.bin) to hold in flash")
    p.add_argument("--flash", metavar="FILE",
                   help="keep the whole 1 MiB flash in FILE across runs: created from --image "
                        "(or the default image) when missing, the flash content when present; "
                        "every erase and write of the ROM bootloader goes to it at once")
    p.add_argument("--record", metavar="FILE", help="also write every board-to-host byte here")
    p.add_argument("--exit-with-parent", action="store_true",
                   help="stop when the process that started the emulator exits (launch() sets it)")
    p.add_argument("--no-build", action="store_true",
                   help="use the library as built, do not run make first")
    p.add_argument("--list-params", action="store_true",
                   help="print every parameter (name, default, range, meaning) and exit")
    p.add_argument("--wait-client", action="store_true",
                   help="hold board time at 0 until the first TCP link client connects")


def options_from_args(args: argparse.Namespace) -> object:
    """Checks the arguments and builds runner.Options (raises SimError)."""
    from rotorlink.sim import image as image_mod
    from rotorlink.sim import params as params_mod
    from rotorlink.sim.lib import Engine
    from rotorlink.sim.runner import Options

    if args.rig not in RIGS:
        raise SimError(f"unknown rig {args.rig!r}: choose one of {', '.join(RIGS)}")
    speed: float | None
    if args.speed == "max":
        speed = None
    elif args.speed == "real":
        speed = 1.0
    else:
        try:
            speed = float(args.speed)
        except ValueError:
            raise SimError(f"--speed {args.speed!r}: expected real, max or a number > 0") from None
        if not speed > 0:
            raise SimError(f"--speed {args.speed!r}: must be > 0")
    faults = [parse_spec(s) for s in args.fault]
    pilot: list[PilotStep] = []
    if args.scenario:
        faults += load_scenario(args.scenario)
        pilot = load_pilot(args.scenario)
    values: dict[str, float] = {}
    if args.params:
        eng = Engine(build_first=not args.no_build)
        known = {n: (i.lo, i.hi) for n, i in eng.params.items()}
        values = params_mod.load(args.params, known)
    if args.pace_lead_ms < 0:
        raise ParamsError(f"--pace-lead-ms must be >= 0, got {args.pace_lead_ms}")
    if not 0 < args.pace_wait_s <= 3600:
        raise ParamsError(f"--pace-wait-s must be in (0, 3600] s, got {args.pace_wait_s}")
    if not 0 <= args.lockstep_ms <= 10_000 or 0 < args.lockstep_ms < 0.25:
        raise ParamsError(f"--lockstep-ms must be 0 (off) or in [0.25, 10000] ms, "
                          f"got {args.lockstep_ms}")
    if not 0.25 <= args.host_lead_ms <= 10_000:
        raise ParamsError(f"--host-lead-ms must be in [0.25, 10000] ms, got {args.host_lead_ms}")
    if not 0 < args.host_wait_s <= 3600:
        raise ParamsError(f"--host-wait-s must be in (0, 3600] s, got {args.host_wait_s}")
    img = image_mod.read_image(args.image) if args.image else None
    return Options(rig=args.rig, seed=args.seed, speed=speed, params=values, faults=faults,
                   tcp_host=args.host, tcp_port=args.tcp_port, control_port=args.control_port,
                   pty=not args.no_pty, can=args.can, pace_lead_ms=args.pace_lead_ms,
                   pace_wait_s=args.pace_wait_s, strict_wall=args.strict_wall,
                   host_lead_ms=args.host_lead_ms, host_wait_s=args.host_wait_s,
                   lockstep_ms=args.lockstep_ms,
                   duration_s=args.duration, image=img, flash_file=args.flash, record=args.record,
                   wait_client=args.wait_client, build=not args.no_build, pilot=pilot,
                   exit_with_parent=args.exit_with_parent)


def list_params(build_first: bool = True) -> str:
    """The parameter table as text: name, default, range and meaning."""
    from rotorlink.sim.lib import Engine

    eng = Engine(build_first=build_first)
    rows = [f"{p.name:36s} {p.default:<12g} {p.lo:g}..{p.hi:g}  {p.doc}"
            for p in eng.params.values()]
    return "\n".join(rows)


def run(args: argparse.Namespace) -> int:
    """Handler of `rotorlink sim` (errors propagate as SimError)."""
    from rotorlink.sim.runner import serve

    if args.list_params:
        print(list_params(not args.no_build))
        return 0
    opts = options_from_args(args)
    return serve(opts)  # type: ignore[arg-type]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rotorlink.sim",
                                description="rotorlink board emulator")
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        return run(args)
    except SimError as e:
        print(f"rotorlink-sim: error: {e}", file=sys.stderr)
        return 2 if isinstance(e, ParamsError) else 1
