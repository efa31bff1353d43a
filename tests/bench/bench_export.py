"""Conversion speed of a recorded emulator run: frames per second to MCAP,
Parquet and tlog, against the `.npz` decode of the same log (the batch path
`rotorlink decode --format npz` takes). The sides are interleaved, five rounds;
median and spread printed. Measured here, no published figure involved."""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from rotorlink.decode import decode_file
from rotorlink.export.mcapfile import log_to_mcap
from rotorlink.export.parquet import write_parquet
from rotorlink.export.tlog import log_to_tlog
from rotorlink.protocol import decode_log

ROUNDS = 5
RECORD_S = 8


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="bench-export-") as d:
        tmp = Path(d)
        rlog = tmp / "run.rlog"
        cli = str(Path(sys.executable).with_name("rotorlink"))
        proc = subprocess.run([cli, "log", "--sim", "stand", "-o", str(rlog), "--duration",
                               str(RECORD_S)], capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            print(f"bench-export: recording failed: {proc.stderr.strip()}")
            return 1
        frames = len(decode_log(rlog))
        n = 0

        def out(ext: str) -> Path:
            nonlocal n
            n += 1
            p = tmp / f"o{n}"
            p.mkdir()
            return p / f"run.{ext}"

        sides: dict[str, Callable[[], object]] = {
            "npz": lambda: decode_file(rlog, out("x").parent, "npz"),
            "mcap": lambda: log_to_mcap(rlog, out("mcap")),
            "parquet": lambda: write_parquet(decode_log(rlog), out("x").parent, "run"),
            "tlog": lambda: log_to_tlog(rlog, out("tlog")),
        }
        times: dict[str, list[float]] = {k: [] for k in sides}
        for _ in range(ROUNDS):
            for name, fn in sides.items():
                t0 = time.perf_counter()
                fn()
                times[name].append(time.perf_counter() - t0)
        npz = statistics.median(times["npz"])
        print(f"bench-export: {frames} frames from {RECORD_S} s of the emulated stand at its "
              f"default rates, {ROUNDS} interleaved rounds")
        for name, ts in times.items():
            med = statistics.median(ts)
            spread = (max(ts) - min(ts)) / med * 100
            ratio = "" if name == "npz" else f"; {npz / med:.2f}x the npz decode's speed"
            print(f"bench-export: {name:7s} {frames / med:10.0f} frames/s (median {med * 1e3:.1f} "
                  f"ms, spread {spread:.0f} %){ratio}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
