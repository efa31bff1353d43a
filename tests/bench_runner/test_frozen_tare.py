"""A load-cell reading (what `tare` and `calibrate` measure with) on a
machine that stops giving the emulator and the host the CPU.

As test_frozen_machine for a run: the emulator stops first, then this
(the host) process, for longer than the reading's link timeout and the
Board's own link watchdog (2 s); the host goes on first. The wait for a
sample (calibration.SampleWait, shared with the runner) counts a look that
came late as one slice, so the reading goes on when the board does. Before
the fix (wall time counted) this failed every time: CalibrationError "no
LOADCELL samples within 1 s".
"""

from __future__ import annotations

import os
import subprocess
from typing import Any

from benchkit import stand
from rotorlink.bench.calibration import read_counts
from test_frozen_machine import freezer

EMU_ONLY_S = 0.15
"""Wall seconds the emulator is stopped before the host is (real silence)."""
FREEZE_S = 2.3
"""Wall seconds both are stopped: more than the 1 s wait and the Board's 2 s watchdog."""
READ_S = 20.0
"""Board seconds of LOADCELL samples read (1 s of wall time at the stand's speed 20)."""


def test_a_frozen_machine_does_not_fail_a_load_cell_reading() -> None:
    started: list[subprocess.Popen[bytes]] = []
    with stand(seed=8) as (emu, board):
        # the reading starts once the cells stream: the emulated HX711 gives its
        # first sample some 60-110 ms of board time after boot (its settling at
        # 80 SPS and the driver's start), and a reading opened before that holds
        # fewer than 20 s of samples (1598 a cell once, with a loaded machine's
        # host reaching it sooner in board time); 60 s is a hang guard only
        with board.subscribe(["LOADCELL"]) as first:
            assert first.get(timeout=60.0) is not None, "no LOADCELL sample at all"
        seen = [0]

        def tap(batch: Any) -> None:
            # in the reader thread: the freeze starts once the reading is under way
            seen[0] += len(batch.select(["LOADCELL"]))
            if not started and seen[0] >= 40:
                started.append(freezer(emu.pid, os.getpid(), EMU_ONLY_S, FREEZE_S))

        remove = board.add_batch_tap(tap)
        try:
            readings = read_counts(board, [0, 1], seconds=READ_S, timeout=1.0, settle_s=0.0)
        finally:
            remove()
            for f in started:
                f.wait()
        st = emu.stats()
        board.check()  # nor did the Board's watchdog call the board lost
    assert started, "the reading ended before the freeze started"
    assert st["loop_gap_max_s"] >= FREEZE_S + EMU_ONLY_S - 0.05, st
    for ch in (0, 1):
        # every fresh sample of the 20 board seconds (the HX711 at 80 Hz): none lost
        assert readings[ch].n >= 80 * READ_S, readings
