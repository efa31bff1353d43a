"""`python -m rotorlink.demo` (what `make demo` runs): a thrust-stand step
test on the emulator, then the fitted coefficients and where the CSV,
summary and plots went.

Thin on purpose: the bench engineer's `rotorlink.bench.run_demo` starts the
emulator's stand rig, tares, runs the shipped `step` profile (25 % to 50 %
throttle in 5 % steps) through a `rotorlink.Board` and fits it. This module
only picks the output directory and prints the result."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from rich.console import Console

from rotorlink.errors import RotorlinkError

DEFAULT_OUT = Path("build") / "demo"


def format_summary(result: dict[str, Any]) -> str:
    """The fitted coefficients with 95 % intervals, and where the run is
    (run_demo has printed every path as it wrote them)."""
    return "\n".join([
        f"k_T = {result['k_T']:.4g} N s^2 (95 % CI {_ci(result['k_T_ci95'])})",
        f"k_Q = {result['k_Q']:.4g} N m s^2 (95 % CI {_ci(result['k_Q_ci95'])})",
        f"run in {Path(result['csv']).parent}: CSV, summary, fit, plots",
    ])


def _ci(ci: Any) -> str:
    lo, hi = ci
    return f"{lo:.4g} .. {hi:.4g}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rotorlink.demo", description=__doc__)
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output directory")
    p.add_argument("--seed", type=int, default=1, help="emulator seed")
    args = p.parse_args(argv)
    console = Console()
    try:
        from rotorlink.bench import run_demo

        result = run_demo(out_dir=args.out, seed=args.seed, console=console)
    except RotorlinkError as exc:
        print(f"rotorlink demo: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("rotorlink demo: interrupted", file=sys.stderr)
        return 130
    console.rule("demo result")
    console.print(format_summary(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
