"""Driver work per second of full sensor traffic, under callgrind.

Runs build/bench_drv (tests/bench/bench_drv.c) under
``valgrind --tool=callgrind --toggle-collect=drv_pass``, reads the inclusive
instruction counts per function with callgrind_annotate, subtracts the
device models (functions named ``model_*``: they stand for the chips), and
prints instructions per second of board time, per driver and in total, with
the share of a 168 MHz Cortex-M4 (issue 3's yardstick, counting one host
instruction as one M4 cycle: an estimate, not a measurement on the chip).
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
from pathlib import Path

M4_HZ = 168e6
LINE = re.compile(r"^\s*([\d,]+)\s+\([^)]*\)\s+(\S+):(\S+)\s+\[(\S+)\]\s*$")
# The models each driver calls into (subtracted from that driver's figure).
MODELS_OF = {"imu_poll": ("model_spi",), "hx711_poll": ("model_hx_read", "model_hx_write")}
DRIVERS = [
    ("imu_poll", "IMU ICM-42688-P, 1 kHz"),
    ("gps_poll", "GPS NAV-PVT, 10 Hz"),
    ("sonar_poll", "sonar, 20 Hz"),
    ("hx711_poll", "HX711 x2, 80 Hz"),
    ("rpm_poll", "RPM x2, 100 Hz"),
    ("rc_poll", "S.BUS, 71 Hz"),
    ("power_poll", "power, 100 Hz"),
    ("pwm_write", "PWM 8 ch, 100 Hz"),
]


def inclusive_counts(binary: Path, seconds: float) -> tuple[dict[str, int], str]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        run = subprocess.run(
            [
                "valgrind",
                "--tool=callgrind",
                f"--callgrind-out-file={out}",
                "--toggle-collect=drv_pass",
                str(binary),
                f"{seconds}",
            ],
            capture_output=True,
            text=True,
            check=False,
        )
        if run.returncode != 0:
            raise SystemExit(f"bench_drv failed ({run.returncode}): {run.stderr.strip()[-400:]}")
        ann = subprocess.run(
            ["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(out)],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    counts: dict[str, int] = {}
    for line in ann.splitlines():
        m = LINE.match(line)
        if m and m.group(4) == str(binary):
            fn = m.group(3)
            counts[fn] = max(counts.get(fn, 0), int(m.group(1).replace(",", "")))
    return counts, run.stdout.strip()


def main(argv: list[str]) -> int:
    build = Path(argv[1]) if len(argv) > 1 else Path("build")
    seconds = float(argv[2]) if len(argv) > 2 else 1.0
    counts, traffic = inclusive_counts((build / "bench_drv").resolve(), seconds)
    if "drv_pass" not in counts:
        raise SystemExit("bench_drv: callgrind saw no drv_pass")
    models = sum(v for k, v in counts.items() if k.startswith("model_"))
    total = (counts["drv_pass"] - models) / seconds
    print(f"bench-drivers: {traffic}")
    print("bench-drivers: instructions per second of board time (10 kHz loop, HAL included)")
    for fn, what in DRIVERS:
        own = counts.get(fn, 0) - sum(counts.get(m, 0) for m in MODELS_OF.get(fn, ()))
        per_s = own / seconds
        print(f"  {what:24s} {per_s:12,.0f} /s  {100.0 * per_s / M4_HZ:6.3f} % of a 168 MHz M4")
    print(f"  {'models excluded':24s} {models / seconds:12,.0f} /s")
    print(
        f"bench-drivers: all drivers {total:,.0f} instructions/s = "
        f"{100.0 * total / M4_HZ:.2f} % of a 168 MHz Cortex-M4 (ratio {total / M4_HZ:.4f})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
