"""Host intake on a starved host (issue 12 item 1): a Board process given a
tenth of a core (duty-cycle SIGSTOP/SIGCONT, see intake_probe.py) takes in
every frame of the emulator's full telemetry, with CPU to spare, and the
cost per byte stays small. The emulator runs on the wall clock
(--strict-wall) so that it does not slow down for a slow host: falling
behind would show as loss, not as a slower board."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from intake_probe import FULL_RATES, duty_cycle

PROBE = Path(__file__).with_name("intake_probe.py")


def run_probe(url: str, seconds: float, mode: str, rates: dict[str, int],
              share: float | None = None) -> dict[str, Any]:
    """The probe's figures, plus `longest_stop_s` of the limiter."""
    proc = subprocess.Popen([sys.executable, str(PROBE), url, str(seconds), mode,
                             json.dumps(rates)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    try:
        assert proc.stdout.readline().strip() == "ready"
        longest = 0.0
        if share:
            with duty_cycle(proc.pid, share) as dc:
                line = proc.stdout.readline()
            longest = dc.longest_stop
        else:
            line = proc.stdout.readline()
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    result: dict[str, Any] = json.loads(line)
    result["longest_stop_s"] = longest
    return result


@pytest.fixture(scope="module")
def wall_stand() -> Any:
    from rotorlink import sim

    with sim.launch(rig="stand", seed=5, speed="real", extra_args=["--strict-wall"]) as emu:
        yield emu


@pytest.mark.parametrize("mode", ["batch", "sub"])
def test_a_tenth_of_a_core_takes_in_full_telemetry(wall_stand: Any, mode: str) -> None:
    flushed0 = wall_stand.stats()["pty_flushed"]
    r = run_probe(wall_stand.pty, 6.0, mode, FULL_RATES, share=0.1)
    # the premise: never stopped near the 0.5 s after which the emulator
    # treats an unread pty as abandoned (it flushes it: loss, not slowness)
    assert r["longest_stop_s"] < 0.4, r
    assert r["frames"] > 1000 and r["consumed"] >= r["frames"], r  # every frame consumed
    # nothing lost anywhere: not on the host, not at the board, not in the pty
    assert r["seq_gaps"] == 0 and r["errors"] == 0 and r["queue_drops"] == 0, r
    assert r["tx_dropped"] == 0, r
    assert wall_stand.stats()["pty_flushed"] == flushed0
    # it used less than the 10 % it was given: it kept up, it was not at its
    # limit (quiet: about 1 %; a CPU second is longer on a loaded machine)
    assert r["cpu_s"] / r["wall_s"] <= 0.08, r
    # and in bulk: a read carries many frames
    assert r["frames"] / r["reads"] >= 5, r


def test_intake_cost_per_megabyte(wall_stand: Any) -> None:
    r = run_probe(wall_stand.pty, 6.0, "batch", FULL_RATES)
    mb = r["bytes"] / 1e6
    assert r["seq_gaps"] == 0 and r["errors"] == 0, r
    # 2 % of a core at 921600 baud (92,160 B/s) is 0.217 s of CPU per MB;
    # the bound leaves room for a loaded machine's slower CPU seconds
    # (tests/bench/bench_host.py prints the measured figure)
    assert r["cpu_s"] / mb <= 0.4, r
