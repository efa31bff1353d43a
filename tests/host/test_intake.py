"""Host intake on a starved host (issue 12 item 1): a Board process given a
tenth of a core (duty-cycle SIGSTOP/SIGCONT, see intake_probe.py) takes in
every frame of the emulator's full telemetry and loses nothing.

The emulator is host-paced, its default: a host stopped for most of every
100 ms makes board time wait for it instead of losing bytes. So nothing
here depends on how fast this machine is or how much CPU the probe gets.
What the intake costs (CPU per MB, the highest rate a tenth of a core
sustains on a wall-clock link) is wall-clock timing, so it is a benchmark:
tests/bench/bench_host.py prints it."""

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
              share: float) -> dict[str, Any]:
    """The probe's figures, run under a duty cycle of `share`."""
    proc = subprocess.Popen([sys.executable, str(PROBE), url, str(seconds), mode,
                             json.dumps(rates)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    try:
        assert proc.stdout.readline().strip() == "ready"
        with duty_cycle(proc.pid, share) as dc:
            line = proc.stdout.readline()
        assert dc.stops > 0  # the limiter did stop it
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    result: dict[str, Any] = json.loads(line)
    return result


@pytest.fixture(scope="module")
def paced_stand() -> Any:
    from rotorlink import sim

    with sim.launch(rig="stand", seed=5, speed="real") as emu:
        yield emu


@pytest.mark.parametrize("mode", ["batch", "sub"])
def test_a_tenth_of_a_core_takes_in_full_telemetry(paced_stand: Any, mode: str) -> None:
    r = run_probe(paced_stand.pty, 4.0, mode, FULL_RATES, share=0.1)
    assert r["frames"] > 500 and r["consumed"] >= r["frames"], r  # every frame consumed
    # nothing lost anywhere while it read: not on the host, not at the board,
    # not in the pty (a gap in the board's seq would show any of them; the
    # emulator's pty_flushed also counts what it dropped before the probe
    # opened the line and after it closed it, so it says nothing here)
    assert r["seq_gaps"] == 0 and r["errors"] == 0 and r["queue_drops"] == 0, r
    assert r["tx_dropped"] == 0, r
    # and board time waited for the starved host instead of running on
    assert r["frames"] < 0.9 * r["wall_s"] * sum(FULL_RATES.values()), r
