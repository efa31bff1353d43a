"""`rotorlink bench ...`: thin wrappers over the library.

    rotorlink bench run PROFILE.toml URL --yes            # a TOML profile
    rotorlink bench step URL --levels 25,30,35,40,45,50   # shortcuts, stand and limits
    rotorlink bench ramp URL --from 40 --to 80 --duration 10 --up-and-down   # from --stand
    rotorlink bench grid URL --throttle 30,40,50 --pitch -0.5,0,0.5
    rotorlink bench hold URL --throttle 50 --duration 5
    rotorlink bench tare URL
    rotorlink bench calibrate URL --mass 0.5 --channel 0
    rotorlink bench calibrate URL --mass 0.2 --channel 1 --arm 0.1
    rotorlink bench fit RUN.csv --temperature 20 --pressure 101325
    rotorlink bench profiles

Exit status: 0 done, 1 error or aborted run (samples kept), 130 Ctrl-C
(motors stopped, samples kept, the line says where), 3 the run
completed but its zero brackets disagree beyond the load cells' noise (the
fit is refused; `bench fit --accept-zero-drift` fits it, flagged).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import tomllib
from pathlib import Path
from typing import Any

from rotorlink import jsonutil
from rotorlink.bench.calibration import DEFAULT_PATH
from rotorlink.bench.errors import BenchError, ProfileError

ZERO_DISAGREES = 3
INTERRUPTED = 130
"""Exit status of a run (or an accepted fit) whose zero brackets disagree:
the files are written, the figures are not to be trusted as they are."""


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"not a comma-separated list of numbers: {text!r}") from None


def _conn(p: argparse.ArgumentParser) -> None:
    from rotorlink.cliutil import add_connection_args

    add_connection_args(p)


def _run_opts(p: argparse.ArgumentParser) -> None:
    from rotorlink.forward import add_forward_args

    add_forward_args(p)
    p.add_argument("-o", "--output", type=Path, help="CSV to write (default: bench-<profile>-"
                   "<time>.csv); the summary is the same name with .json")
    p.add_argument("--calibration", type=Path, default=DEFAULT_PATH,
                   help=f"calibration file (default {DEFAULT_PATH})")
    p.add_argument("--raw", action="store_true", help="record raw load-cell counts "
                   "(no calibration needed; thrust and torque limits are not checked)")
    p.add_argument("--yes", "--confirm", dest="yes", action="store_true",
                   help="confirm that the stand is clear and the propeller secured "
                   "(for automation; otherwise you are asked)")
    p.add_argument("--rcbenchmark-columns", action="store_true",
                   help="write RCbenchmark's column names and units")
    p.add_argument("--fit", action="store_true", help="fit the run when it ends")
    p.add_argument("--parquet", action="store_true",
                   help="also write the samples and the summary as Parquet (RUN.parquet, "
                   "RUN.summary.parquet; units in the column metadata)")
    p.add_argument("--mcap", action="store_true",
                   help="also record every board message during the run as RUN.mcap "
                   "(Foxglove, PlotJuggler)")


def _shortcut_opts(p: argparse.ArgumentParser) -> None:
    p.add_argument("--stand", type=Path, help="profile whose [stand], [limits], [settle] and "
                   "[run] to use (default: the shipped step profile)")
    p.add_argument("--rotor", action="append", help="rotor(s) to drive (default: all)")
    p.add_argument("--limit", action="append", default=[], metavar="NAME=VALUE",
                   help="override a limit, e.g. thrust_n=5 or max_throttle_pct=60")


def register(subparsers: argparse._SubParsersAction) -> None:
    bench = subparsers.add_parser("bench", help="thrust/torque stand tests, calibration, fits",
                                  description=__doc__,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = bench.add_subparsers(dest="bench_command", metavar="ACTION", required=True)

    p = sub.add_parser("run", help="run a TOML profile")
    p.add_argument("profile", type=Path, help="profile file (or a shipped profile's name)")
    _conn(p)
    _run_opts(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("step", help="step test: settle, then sample at each level")
    _conn(p)
    p.add_argument("--levels", type=_floats, required=True, help="throttle %%, e.g. 25,30,35")
    p.add_argument("--sample-s", type=float, default=1.0)
    p.add_argument("--pitch", type=float)
    _shortcut_opts(p)
    _run_opts(p)
    p.set_defaults(func=cmd_shortcut, kind="step")

    p = sub.add_parser("ramp", help="ramp test, recorded continuously")
    _conn(p)
    p.add_argument("--from", dest="ramp_from", type=float, required=True)
    p.add_argument("--to", dest="ramp_to", type=float, required=True)
    p.add_argument("--duration", type=float, required=True, help="seconds one way")
    p.add_argument("--up-and-down", action="store_true")
    p.add_argument("--pitch", type=float)
    _shortcut_opts(p)
    _run_opts(p)
    p.set_defaults(func=cmd_shortcut, kind="ramp")

    p = sub.add_parser("grid", help="throttle x pitch grid, each rotor in turn")
    _conn(p)
    p.add_argument("--throttle", type=_floats, required=True)
    p.add_argument("--pitch", type=_floats, default=[0.0])
    p.add_argument("--sample-s", type=float, default=1.0)
    p.add_argument("--together", action="store_true", help="all rotors at once")
    _shortcut_opts(p)
    _run_opts(p)
    p.set_defaults(func=cmd_shortcut, kind="grid")

    p = sub.add_parser("hold", help="hold one throttle")
    _conn(p)
    p.add_argument("--throttle", type=float, required=True)
    p.add_argument("--duration", type=float, required=True)
    p.add_argument("--pitch", type=float)
    _shortcut_opts(p)
    _run_opts(p)
    p.set_defaults(func=cmd_shortcut, kind="hold")

    p = sub.add_parser("tare", help="measure the load cells' zero (nothing on them, motors off)")
    _conn(p)
    p.add_argument("--calibration", type=Path, default=DEFAULT_PATH)
    p.add_argument("--channel", type=int, action="append", help="0 thrust, 1 torque (both)")
    p.add_argument("--seconds", type=float, default=1.0)
    p.set_defaults(func=cmd_tare)

    p = sub.add_parser("calibrate", help="a known mass on a load cell: its scale")
    _conn(p)
    p.add_argument("--mass", type=float, required=True, help="kg")
    p.add_argument("--channel", type=int, default=0, help="0 thrust, 1 torque")
    p.add_argument("--arm", type=float, help="torque cell: lever length in m")
    p.add_argument("--calibration", type=Path, default=DEFAULT_PATH)
    p.add_argument("--seconds", type=float, default=1.0)
    p.add_argument("--yes", action="store_true", help="the mass is already in place")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("fit", help="k_T, k_Q with 95%% intervals, coefficients, plots, "
                       "emulator parameters")
    p.add_argument("csv", type=Path)
    p.add_argument("--temperature", type=float, default=15.0, help="air, degC")
    p.add_argument("--pressure", type=float, default=101325.0, help="air, Pa")
    p.add_argument("--diameter", type=float, help="propeller diameter, m")
    p.add_argument("--out", type=Path, help="directory for the plots and files")
    p.add_argument("--params", type=Path, help="emulator parameter file to write")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--json", action="store_true", help="print the fit as JSON")
    p.add_argument("--accept-zero-drift", action="store_true",
                   help="fit a run whose zero brackets disagree (refused otherwise); the "
                   "result is flagged and the exit status is 3")
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser("profiles", help="list the shipped example profiles")
    p.set_defaults(func=cmd_profiles)


# ------------------------------------------------------------------ handlers


def _profile_arg(value: Path) -> Path:
    from rotorlink.bench.profile import shipped_profiles

    if value.exists():
        return value
    shipped = shipped_profiles()
    if str(value) in shipped:
        return shipped[str(value)]
    raise ProfileError(f"{value}: no such profile file (shipped: {', '.join(shipped)})")


def cmd_profiles(args: argparse.Namespace) -> int:
    from rotorlink.bench.profile import load_profile, shipped_profiles

    for name, path in shipped_profiles().items():
        p = load_profile(path)
        kinds = ", ".join(s.kind for s in p.segments)
        print(f"{name:14s} {p.name}: {kinds} on {', '.join(r.name for r in p.stand.rotors)} "
              f"({path})")
    return 0


def shortcut_profile(args: argparse.Namespace) -> Any:
    """A Profile from a shortcut's options and the --stand profile."""
    from rotorlink.bench.profile import profile_from_dict, shipped_profiles

    base = args.stand or shipped_profiles()["step"]
    try:
        data = tomllib.loads(Path(base).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ProfileError(f"{base}: cannot read the stand profile: {exc}") from exc
    seg: dict[str, Any] = {"kind": args.kind}
    if args.rotor:
        seg["rotors"] = args.rotor
    if args.kind == "step":
        seg.update(levels=args.levels, sample_s=args.sample_s)
    elif args.kind == "ramp":
        seg.update({"from": args.ramp_from, "to": args.ramp_to, "duration_s": args.duration,
                    "up_and_down": args.up_and_down})
    elif args.kind == "grid":
        seg.update(throttle=args.throttle, pitch=args.pitch, sample_s=args.sample_s,
                   together=args.together)
    else:
        seg.update(throttle=args.throttle, duration_s=args.duration)
    if args.kind != "grid" and args.pitch is not None:
        seg["pitch"] = args.pitch
    data["segment"] = [seg]
    data["name"] = f"{args.kind} (command line)"
    limits = dict(data.get("limits", {}))
    for item in args.limit:
        name, sep, value = item.partition("=")
        try:
            limits[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise ProfileError(f"--limit {item!r}: expected NAME=NUMBER")
    data["limits"] = limits
    return profile_from_dict(data, f"{args.kind} command line (stand from {base})")


def _run(args: argparse.Namespace, profile: Any) -> int:
    import time

    from rotorlink.bench.calibration import load_calibration
    from rotorlink.bench.progress import ProgressPrinter
    from rotorlink.bench.record import check_output_path
    from rotorlink.bench.runner import run_profile
    from rotorlink.cliutil import open_session

    cal = None if args.raw else load_calibration(args.calibration)
    if cal is not None:
        cal.require((0, 1))
    out = args.output or Path(f"bench-{profile.name.split()[0]}-"
                              f"{time.strftime('%Y%m%d-%H%M%S')}.csv")
    check_output_path(out)  # before connecting: a bad path must not cost a session

    def ask(what: str) -> bool:
        if not sys.stdin.isatty():
            return False
        reply = input(f"about to run {what}.\nIs the stand clear and the propeller "
                      "secured? [y/N] ")
        return reply.strip().lower() in ("y", "yes")

    from rotorlink.bench.errors import RunAborted
    from rotorlink.forward import forward_from_args

    mcap = None
    if args.mcap:
        from rotorlink.export.mcapfile import McapRecorder

        mcap = McapRecorder(out.with_suffix(".mcap"))  # refused before connecting if it exists
    printer = ProgressPrinter()
    try:
        with contextlib.ExitStack() as stack:
            board = stack.enter_context(open_session(args))
            stack.enter_context(forward_from_args(board, args))
            if mcap is not None:
                stack.callback(mcap.close)
                rec = mcap
                stack.callback(board.add_batch_tap(lambda b: rec.feed(b.data, b.t_host_ns)))
            result = run_profile(board, profile, out, calibration=cal,
                                 confirm=True if args.yes else ask, progress=printer,
                                 rcbenchmark=args.rcbenchmark_columns)
    except RunAborted as exc:
        if exc.reason != "interrupt":
            raise
        # Ctrl-C: the one line says where the samples are, with the exit status of
        # an interrupt (130) like every rotorlink command
        printer.close()
        print(f"rotorlink: {exc}", file=sys.stderr, flush=True)
        return INTERRUPTED
    finally:
        printer.close()
        if mcap is not None:
            mcap.close()
    print(f"run complete: {result.rows} samples in {result.csv_path}, summary "
          f"{result.summary_path}")
    if mcap is not None:
        print(f"  MCAP: {mcap.messages} messages in {mcap.path}")
    if args.parquet:
        from rotorlink.export.bench import bench_to_parquet

        for path in bench_to_parquet(result.csv_path, result.summary_path):
            print(f"  Parquet: {path}")
    for s in result.settle:
        state = f"settled in {s['settle_s']:.3f} s" if s["settled"] else "did NOT settle"
        print(f"  segment {s['segment']} step {s['step']} {s['throttle']}: {state}")
    if not result.zero_ok:
        from rotorlink.bench.record import describe_disagreement

        assert result.zero_check is not None
        print(f"rotorlink: warning: the zero brackets disagree beyond the load cells' noise: "
              f"{describe_disagreement(result.zero_check)} (see {result.summary_path}); "
              f"{'no fit: ' if args.fit else ''}`rotorlink bench fit` refuses this run unless "
              "given --accept-zero-drift", file=sys.stderr)
        return ZERO_DISAGREES
    if args.fit:
        from rotorlink.bench.fit import fit_run, format_fit

        print(format_fit(fit_run(result.csv_path)))
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from rotorlink.bench.profile import load_profile

    return _run(args, load_profile(_profile_arg(args.profile)))


def cmd_shortcut(args: argparse.Namespace) -> int:
    return _run(args, shortcut_profile(args))


def cmd_tare(args: argparse.Namespace) -> int:
    from rotorlink.bench.calibration import tare
    from rotorlink.cliutil import open_session

    channels = args.channel or [0, 1]
    with open_session(args) as board:
        cal = tare(board, args.calibration, channels, args.seconds)
    for ch in channels:
        c = cal.cells[ch]
        print(f"load cell {ch} ({c.quantity}): zero {c.offset_counts:.1f} counts, noise "
              f"{c.noise_counts:.1f} counts rms -> {cal.path}")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from rotorlink.bench.calibration import calibrate
    from rotorlink.cliutil import open_session

    def ready(msg: str) -> None:
        if args.yes:
            print(f"{msg}: --yes, taking it as placed")
            return
        if not sys.stdin.isatty():
            raise BenchError(f"{msg}, then confirm: no terminal to ask on; pass --yes once "
                             "the mass is in place")
        input(f"{msg}, then press Enter ")

    with open_session(args) as board:
        cal = calibrate(board, args.mass, args.channel, args.calibration, args.arm,
                        args.seconds, ready)
    c = cal.cells[args.channel]
    print(f"load cell {args.channel} ({c.quantity}): scale {c.scale:.6g} {c.unit}/count from "
          f"{len(c.points)} point(s), residual {c.residual:.3g} {c.unit} -> {cal.path}")
    return 0


def cmd_fit(args: argparse.Namespace) -> int:

    from rotorlink.bench.fit import fit_run, format_fit

    r = fit_run(args.csv, temperature_c=args.temperature, pressure_pa=args.pressure,
                diameter_m=args.diameter, out_dir=args.out, plots=not args.no_plots,
                params_path=args.params, accept_zero_drift=args.accept_zero_drift)
    print(jsonutil.dumps(r.to_dict(), indent=2) if args.json else format_fit(r))
    return 0 if r.zero_ok else ZERO_DISAGREES
