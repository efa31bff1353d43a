"""Main-loop instructions per second of full telemetry, under callgrind.

The loop idles in hal_wait_until (WFI on the chip) after each pass; a step
in which the firmware still waits runs nothing (bench_board_loop.c). The
wake-ups that do not end the wait (SysTick at 1 kHz, one transmit interrupt
per byte sent) each cost one more turn of the port's wait loop, which this
adds at WAIT_TURN_INSNS instructions (board/port/stm32f405/time.c: PRIMASK
save, flag test, compare, DSB, WFI, restore: 12 Thumb-2 instructions in
`arm-none-eabi-objdump -d` of the image, plus hal_time_us64, about 30).
Interrupt handlers themselves are not counted (neither before nor after).
Goal (issue 15): at most 5 % of the M4.

Runs build/bench_board_loop under ``valgrind --tool=callgrind
--toggle-collect=app_poll``, reads the inclusive cost of ``app_poll`` and of
the device models called from inside it (tests/bench/bench_board_models.c,
the outside world), and prints instructions per second of board time and
their share of a 168 MHz Cortex-M4 at one instruction per cycle. x86-64
instructions stand in for Thumb-2 ones, so the share is an estimate.

    python tests/bench/bench_board_loop.py BUILD_DIR [SECONDS]
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from rotorlink.errors import RotorlinkError

M4_HZ = 168e6
GOAL_SHARE = 0.05
WAIT_TURN_INSNS = 45
SYSTICK_HZ = 1000
_LINE = re.compile(r"^\s*([\d,]+)\s+\([\s\d.]+%\)\s+(\S+):(\S+)\s+\[")


class BenchError(RotorlinkError):
    """The benchmark could not run or its output could not be read."""


def inclusive_costs(callgrind_out: Path) -> dict[str, int]:
    """Inclusive Ir per ``file:function`` from callgrind_annotate."""
    text = subprocess.run(
        ["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(callgrind_out)],
        check=True, capture_output=True, text=True,
    ).stdout
    costs: dict[str, int] = {}
    for line in text.splitlines():
        m = _LINE.match(line)
        if m:
            key = f"{m.group(2)}:{m.group(3)}"
            costs[key] = max(costs.get(key, 0), int(m.group(1).replace(",", "")))
    return costs


def run(build: Path, seconds: float) -> tuple[float, float, float]:
    """Returns (instructions per second in app_poll, of which device models,
    transmitted bytes per second)."""
    exe = build / "bench_board_loop"
    out = build / "bench_board_loop.callgrind"
    if not exe.exists():
        raise BenchError(f"{exe} not built (make {exe})")
    proc = subprocess.run(
        ["valgrind", "--tool=callgrind", "--toggle-collect=app_poll",
         f"--callgrind-out-file={out}", str(exe), str(seconds)],
        capture_output=True, text=True,
    )
    sys.stdout.write(proc.stdout)
    if proc.returncode != 0:
        raise BenchError(f"bench_board_loop failed ({proc.returncode}): {proc.stderr[-2000:]}")
    m = re.search(r"board_time_s ([\d.]+)", proc.stdout)
    if not m:
        raise BenchError("bench_board_loop did not report its board time")
    seconds = float(m.group(1))
    t = re.search(r"tx_bytes_per_s ([\d.]+)", proc.stdout)
    tx_per_s = float(t.group(1)) if t else 0.0
    costs = inclusive_costs(out)
    poll = max((v for k, v in costs.items() if k.endswith(":app_poll")), default=0)
    if poll == 0:
        raise BenchError(f"no app_poll cost in {out}")
    models = sum(v for k, v in costs.items()
                 if "bench_board_models.c:" in k and not k.endswith(":bm_advance"))
    return poll / seconds, models / seconds, tx_per_s


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    seconds = float(argv[2]) if len(argv) > 2 else 2.0
    try:
        total, models, tx_per_s = run(Path(argv[1]), seconds)
    except (BenchError, subprocess.CalledProcessError, OSError) as e:
        print(f"bench_board_loop: error: {e}", file=sys.stderr)
        return 1
    fw = total - models
    print(f"bench_board_loop: {fw:,.0f} instructions/s in app_poll "
          f"({fw / 1000:,.0f} per ms of board time; device models excluded: {models:,.0f}/s)")
    wait = (SYSTICK_HZ + tx_per_s) * WAIT_TURN_INSNS
    share = (fw + wait) / M4_HZ
    print(f"bench_board_loop: wait-loop turns (SysTick + {tx_per_s:,.0f} transmit interrupts/s) "
          f"x {WAIT_TURN_INSNS} instructions: {wait:,.0f}/s")
    print(f"bench_board_loop: share of a 168 MHz Cortex-M4 at 1 instruction/cycle: "
          f"{100 * share:.2f}% (goal <= {100 * GOAL_SHARE:.0f}%: "
          f"{share / GOAL_SHARE:.2f} x the goal's budget)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
