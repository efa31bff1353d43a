"""A run on a machine that stops giving the emulator and the host the CPU.

The defect: about once per bench-suite run under load a run aborted with
"no sample from the board for 1 s of link time (nothing unread: link
lost)" although nothing was lost. The emulator's stats at those failures
showed no host-pacing stall (host_stalls 0), so the board was waiting for
the host's next frame (frame pacing) or not running at all. A machine that
takes the CPU away from both processes at once (two vCPUs stolen by the
hypervisor, or both processes starved) produces exactly that: when the host
runs again it finds nothing unread, since the emulator did not run either,
and the wait counted the whole gap as link time.

Here the starvation is made with SIGSTOP, not with load, so the run sees
it every time: the emulator stops first (the host, which reads everything,
then waits for a sample and counts that time: the board really is silent),
then the host process too; the host goes on first (50 ms before the
emulator: which one a loaded machine runs first is chance, and the host
first is the case that failed), so its first look finds nothing unread.
The counted silence then is `EMU_ONLY_S` plus a look or two, not the whole
freeze. Before the fix this test failed every time (`RunAborted`, link).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from benchkit import make_profile, stand
from rotorlink.bench.errors import RunAborted
from rotorlink.bench.record import read_run
from rotorlink.bench.runner import Progress, run_profile

EMU_ONLY_S = 0.15
"""Wall seconds the emulator is stopped before the host is (real silence)."""
FREEZE_S = 1.3
"""Wall seconds both are stopped: more than the run's 1 s link timeout."""

FREEZER = """
import os, signal, sys, time
emu, host, lead, freeze = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
os.kill(emu, signal.SIGSTOP)
try:
    time.sleep(lead)
    if host:
        os.kill(host, signal.SIGSTOP)
    time.sleep(freeze)
finally:  # never leave a process stopped
    if host:
        os.kill(host, signal.SIGCONT)
        time.sleep(0.05)  # the host gets the CPU back first
    os.kill(emu, signal.SIGCONT)
"""

HOLD = [{"kind": "hold", "throttle": 40, "duration_s": 2.0}]


def freezer(emu_pid: int, host_pid: int, lead_s: float, freeze_s: float) -> subprocess.Popen[bytes]:
    """Stops the emulator now, the host `lead_s` later, and continues both
    after `freeze_s` more, the host first (a separate process: it must run
    while both stop)."""
    return subprocess.Popen([sys.executable, "-c", FREEZER, str(emu_pid), str(host_pid),
                             str(lead_s), str(freeze_s)])


def test_a_frozen_machine_is_not_a_lost_link(tmp_path: Path) -> None:
    prof = make_profile(HOLD)
    started: list[subprocess.Popen[bytes]] = []
    with stand(seed=5) as (emu, board):
        # the Board's own wall-clock watchdog (2 s) is not under test here
        board.link_timeout = 60.0

        def progress(p: Progress) -> None:
            if not started and p.t_board_s > 1.0:
                started.append(freezer(emu.pid, os.getpid(), EMU_ONLY_S, FREEZE_S))

        try:
            res = run_profile(board, prof, tmp_path / "frozen.csv", calibration=None,
                              confirm=True, progress=progress)
        finally:
            for f in started:
                f.wait()
        st = emu.stats()
    assert started, "the run ended before the freeze started"
    assert res.aborted is None, res.aborted
    # the emulator saw the freeze as one long turn of its loop
    assert st["loop_gap_max_s"] >= FREEZE_S + EMU_ONLY_S - 0.05, st
    # the whole hold was recorded: 2 s of LOADCELL at 80 Hz
    hold = read_run(tmp_path / "frozen.csv").columns["phase"].count("hold")
    assert hold >= 150, hold


def test_an_emulator_without_cpu_is_reported_as_what_the_host_saw(tmp_path: Path) -> None:
    """The emulator alone stops for longer than the link timeout while the
    host keeps running and asking: the host does not tell that from a lost
    link, so the run ends (link), and the detail says what the host saw."""
    prof = make_profile(HOLD)
    started: list[subprocess.Popen[bytes]] = []
    with stand(seed=6) as (emu, board):
        board.link_timeout = 60.0

        def progress(p: Progress) -> None:
            if not started and p.t_board_s > 1.0:
                started.append(freezer(emu.pid, 0, 1.6, 0.0))

        try:
            with pytest.raises(RunAborted) as exc:
                run_profile(board, prof, tmp_path / "stopped.csv", calibration=None,
                            confirm=True, progress=progress)
        finally:
            for f in started:
                f.wait()
        st = emu.stats()
    assert exc.value.reason == "link", exc.value
    detail = str(exc.value)
    assert "no sample from the board for 1 s of link time (nothing waiting unread;" in detail
    assert "the link is lost or the board stopped (an emulator may also have had no CPU)" \
        in detail
    # a keepalive every 0.1 s while it waited: at least the 1 s counted
    sent = int(detail.split(" keepalive frame(s) sent")[0].rsplit(" ", 1)[1])
    assert sent >= 9, detail
    assert st["loop_gap_max_s"] >= 1.5, st
