"""A host process that takes in telemetry through `rotorlink.Board` and
reports what it cost, and a duty-cycle CPU limiter for it.

Run as a script (by test_intake.py and tests/bench/bench_host.py):

    python intake_probe.py URL SECONDS MODE RATES_JSON

MODE is `batch` (an `add_batch_tap` consumer, the forwarder's and log's
path), `sub` (a `subscribe("*")` consumer taking every Sample with get())
or `none` (the Board alone). It prints one JSON line: bytes, frames,
reads, seq gaps, decode errors, board tx_dropped, process CPU seconds, the
reader thread's CPU seconds (the intake alone) and wall seconds of the
measured window.

Why a duty-cycle limiter: cgroups are not available here (no cgroup fs we
may write), and `sched_setaffinity` beside burners gives a share that
depends on the machine's load. SIGSTOP/SIGCONT at a fixed period gives the
process at most `share` of the wall clock, whatever else runs: stopped, it
can use no CPU at all; running, it competes as usual (so on a loaded
machine it gets less, never more)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator

FULL_RATES = {"IMU": 1000, "RPM": 500, "OUTPUTS": 500, "RC_INPUT": 200, "LOADCELL": 80,
              "RANGE": 20, "GPS": 10, "STATUS": 10, "POWER": 50}
"""Every stream on, about 66 KB/s on the stand rig (72 % of 921600 baud):
as full as the line goes without the board dropping telemetry, so every
gap the host sees is its own."""

SATURATED_RATES = {name: 1000 for name in FULL_RATES}
"""Every stream at 1 kHz: more than the line carries (the board drops and
counts tx_dropped); the host receives 92 KB/s, the line rate."""


class DutyCycle:
    """What a duty_cycle() limiter did: the longest stop, in seconds."""

    def __init__(self) -> None:
        self.longest_stop = 0.0
        self.stops = 0


@contextlib.contextmanager
def duty_cycle(pid: int, share: float, period: float = 0.1) -> Iterator[DutyCycle]:
    """Let process `pid` run `share` of every `period` seconds (SIGSTOP the rest).

    The limiter thread asks for real-time priority (SCHED_FIFO, when
    allowed): on a loaded machine a late SIGCONT would stop the process far
    longer than the duty cycle says. `longest_stop` reports what it managed."""
    stop = threading.Event()
    info = DutyCycle()

    def run() -> None:
        with contextlib.suppress(PermissionError, OSError, AttributeError):
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        on, off = period * share, period * (1 - share)
        while not stop.is_set():
            time.sleep(on)
            t0 = time.monotonic()
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGSTOP)
            time.sleep(off)
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGCONT)
            info.longest_stop = max(info.longest_stop, time.monotonic() - t0)
            info.stops += 1

    t = threading.Thread(target=run, daemon=True)
    t.start()
    try:
        yield info
    finally:
        stop.set()
        t.join()
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGCONT)


def probe(url: str, seconds: float, mode: str, rates: dict[str, int]) -> dict[str, float]:
    import rotorlink

    # the limiter may stop us for most of a second, and a scripted peer on a
    # loaded machine may answer the handshake late: deadlines count link time,
    # and 10 s of it only bounds a peer that never answers
    with rotorlink.connect(url, timeout=10.0) as b:
        for name, hz in rates.items():
            b.configure_stream(name, hz)
        time.sleep(0.5)
        got = [0]
        sub = None
        if mode == "batch":
            def tap(batch: rotorlink.board.RxBatch) -> None:
                got[0] += len(batch)
            b.add_batch_tap(tap)
        elif mode == "sub":
            sub = b.subscribe("*", maxlen=10_000_000)
        st0 = b.status
        c0 = b.counters
        print("ready", flush=True)  # the parent starts its limiter now
        # the reader thread's own CPU clock: the intake, apart from what a
        # consumer spends taking its samples (Linux: pthread_getcpuclockid)
        reader_clock = time.pthread_getcpuclockid(b._reader.ident)  # type: ignore[arg-type]
        w0, p0 = time.monotonic(), time.process_time()
        r0 = time.clock_gettime(reader_clock)
        while time.monotonic() - w0 < seconds:
            if sub is not None:
                if sub.get(timeout=0.2) is not None:
                    got[0] += 1
            else:
                time.sleep(0.05)
        wall, cpu = time.monotonic() - w0, time.process_time() - p0
        reader_cpu = time.clock_gettime(reader_clock) - r0
        c1 = b.counters
        if sub is not None:
            got[0] += len(sub.drain())  # what arrived in the window, not taken yet
        st1 = b.status
        tx_dropped = 0 if st0 is None or st1 is None else \
            (st1.tx_dropped - st0.tx_dropped) & 0xFFFF  # a scripted peer sends no STATUS
        return {
            "bytes": c1.bytes_in - c0.bytes_in,
            "frames": c1.frames_ok - c0.frames_ok,
            "consumed": got[0],
            "reads": c1.reads - c0.reads,
            "seq_gaps": c1.seq_gaps - c0.seq_gaps,
            "errors": c1.errors - c0.errors,
            "queue_drops": c1.queue_drops - c0.queue_drops,
            "tx_dropped": tx_dropped,
            "cpu_s": cpu,
            "reader_cpu_s": reader_cpu,
            "wall_s": wall,
        }


def main() -> int:
    url, seconds, mode, rates = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4]
    print(json.dumps(probe(url, seconds, mode, json.loads(rates))), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
