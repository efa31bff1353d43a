"""A run on the board's clock, with a slow link: the emulator's `latency`
fault delays every link byte in board time, both ways, so a stop command
reaches the board late and OUTPUTS frames generated before the ARM arrive
after it. Zero brackets are taken only at rest, brackets that disagree are
reported (the fit refused), and pre-ARM frames are no disarm, while a real
disarm still is one. Where the runner waits for a reply under latency L
(the ARM), the emulator's pacing lead covers the round trip: board time may
run 2 L past the host's last frame, so the reply is never held back waiting
for a frame that waits for it."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from benchkit import TRUTH, calibrate_with_masses, make_profile, stand
from rotorlink.bench.errors import RunAborted, ZeroDisagrees
from rotorlink.bench.fit import fit_run
from rotorlink.bench.record import BracketStat, read_run, zero_agreement
from rotorlink.bench.runner import Progress, run_profile

# each way: the stop reaches the board 0.3 s of board time after the host saw
# the sample it answers, more than the 0.2 s steady window. (The onset is a
# 150 ms gap in what the board receives: its hold stage, not its 300 ms failsafe.)
LATENCY_MS = 150.0
STEP = [{"kind": "step", "levels": [30, 40, 50, 60], "sample_s": 0.5}]


def once_past(t_board_s: float, action: Callable[[], object]) -> Callable[[Progress], None]:
    """A run_profile progress callback that calls `action` once, at the first
    progress report past board time `t_board_s` (what a stand does mid-run)."""
    fired = False

    def progress(p: Progress) -> None:
        nonlocal fired
        if not fired and p.t_board_s > t_board_s:
            fired = True
            action()

    return progress


def test_a_late_stop_does_not_contaminate_the_zero(tmp_path: Path) -> None:
    """Before: the end bracket was read with the rotor still at 60 %
    (offset 33,500 counts against 8,000) and k_T came out 45 % low as a
    completed fit. Now the bracket waits for rest; the fit is right."""
    prof = make_profile(STEP)
    csv_path = tmp_path / "late.csv"
    with stand(seed=21) as (emu, board):
        cal = calibrate_with_masses(emu, board, tmp_path / "cal.json")
        slowed: dict[str, Any] = {}

        def progress(p: Progress) -> None:  # armed, in the first step
            if not slowed and p.throttle.get("upper", 0.0) > 0:
                slowed.update(emu.fault("latency", ms=LATENCY_MS))

        result = run_profile(board, prof, csv_path, calibration=cal, confirm=True,
                             progress=progress)
    assert slowed, "the latency was injected during the run"
    assert result.zero_ok and result.zero_check is not None
    assert result.zero_check["brackets"] == 2 and not result.zero_check["disagreements"]
    first, last = result.summary["brackets"]
    # the end bracket waited out the round trip (2 x 0.15 s) and the RPM input's
    # 0.5 s timeout before its zero
    assert last["waited_s"] > 2 * LATENCY_MS / 1000
    for k, noise in enumerate(first["noise_counts"]):
        assert abs(last["offset_counts"][k] - first["offset_counts"][k]) < 3 * noise
    run = read_run(csv_path)
    zero_rows = [i for i, ph in enumerate(run.columns["phase"]) if ph == "zero"]
    assert zero_rows and all(run.columns["rpm:upper"][i] <= 60.0 for i in zero_rows)
    assert "spindown" in run.columns["phase"]
    fit = fit_run(csv_path, plots=False)
    assert fit.zero_ok and not fit.warnings
    assert fit.rotors["upper"].k_T.value == pytest.approx(TRUTH["upper"]["k_T"], rel=0.03)


def test_brackets_that_disagree_are_reported_and_the_fit_refused(tmp_path: Path) -> None:
    """A 0.3 N load left on the thrust cell from mid-run on (a stand that
    moved): the end bracket is at rest but 12,600 counts off bracket 0 (40
    counts of noise). The run says so, the fit is refused, and accepted it
    is flagged; the CLI's exit status says it too."""
    prof = make_profile([{"kind": "step", "levels": [30, 40, 50], "sample_s": 0.5}])
    csv_path = tmp_path / "moved.csv"
    with stand(seed=23) as (emu, board):
        cal = calibrate_with_masses(emu, board, tmp_path / "cal.json")
        result = run_profile(board, prof, csv_path, calibration=cal, confirm=True,
                             progress=once_past(1.0, lambda: emu.load(0.3, 0.0)))
    assert not result.zero_ok and result.zero_check is not None
    summary = json.loads(csv_path.with_suffix(".json").read_text())
    assert summary["zero_check"]["ok"] is False
    (d,) = summary["zero_check"]["disagreements"]
    assert d["cell"] == "thrust" and d["brackets"] == [0, 1]
    assert d["diff_load"] == pytest.approx(0.3, rel=0.02)  # N, the load left on
    assert d["diff_over_noise"] > 100
    with pytest.raises(ZeroDisagrees, match="the zero brackets disagree") as exc:
        fit_run(csv_path, plots=False)
    assert "thrust zero of bracket 1" in str(exc.value) and "--accept-zero-drift" in str(exc.value)
    fit = fit_run(csv_path, plots=False, accept_zero_drift=True)
    assert not fit.zero_ok and fit.warnings
    assert fit.json_path is not None
    saved = json.loads(fit.json_path.read_text())
    assert saved["zero_check"]["ok"] is False and saved["warnings"]
    cli = [sys.executable, "-m", "rotorlink.cli", "bench", "fit", str(csv_path), "--no-plots"]
    r = subprocess.run(cli, capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "the zero brackets disagree" in r.stderr
    r = subprocess.run([*cli, "--accept-zero-drift"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 3 and "WARNING: " in r.stdout and "k_T = " in r.stdout


def test_a_stand_that_does_not_come_to_rest_aborts_without_a_zero(tmp_path: Path) -> None:
    """`rest_timeout_s` below the RPM input's 0.5 s timeout: the end bracket
    can never see the rotor at rest, so the run aborts (reason `bracket`)
    instead of reading a zero from a turning rotor; the motor is at zero."""
    prof = make_profile([{"kind": "hold", "throttle": 40, "duration_s": 1.0}],
                        run={"rest_timeout_s": 0.3})
    with stand(seed=24) as (emu, board):
        cal = calibrate_with_masses(emu, board, tmp_path / "cal.json")
        with pytest.raises(RunAborted) as exc:
            run_profile(board, prof, tmp_path / "rest.csv", calibration=cal, confirm=True)
        assert emu.truth()["rotors"][0]["throttle"] == 0.0
    err = exc.value
    assert err.reason == "bracket"
    assert "zero bracket 1: the stand did not come to rest within 0.3 s" in str(err)
    assert "rotor upper turns at" in str(err)
    brackets = err.result.summary["brackets"]  # type: ignore[attr-defined]
    assert len(brackets) == 1  # bracket 0 only: no zero from the turning rotor
    phases = read_run(tmp_path / "rest.csv").columns["phase"]
    assert phases.count("zero") == brackets[0]["samples"]


def test_outputs_from_before_the_arm_arriving_late_are_no_disarm(tmp_path: Path) -> None:
    """With 100 ms of latency each way, OUTPUTS frames generated before the
    ARM took effect arrive up to 0.2 s of board time after the host sent it.
    Before: `the board disarmed on its own ... (outputs driven by HOST)`.
    Now the arm time is the board's own (its first armed OUTPUTS)."""
    prof = make_profile([{"kind": "hold", "throttle": 30, "duration_s": 1.0}])
    with stand(seed=22, pace_lead_ms=220) as (emu, board):
        cal = calibrate_with_masses(emu, board, tmp_path / "cal.json")
        emu.fault("latency", ms=100.0)
        result = run_profile(board, prof, tmp_path / "pre.csv", calibration=cal, confirm=True)
    assert result.aborted is None
    assert read_run(tmp_path / "pre.csv").columns["phase"].count("hold") >= 70


def test_a_real_disarm_is_still_caught(tmp_path: Path) -> None:
    """The board disarmed behind the runner's back (a DISARM it did not
    send): the first OUTPUTS saying disarmed after the armed ones aborts."""
    prof = make_profile([{"kind": "hold", "throttle": 30, "duration_s": 4.0}])
    with stand(seed=25) as (emu, board):
        cal = calibrate_with_masses(emu, board, tmp_path / "cal.json")
        with pytest.raises(RunAborted) as exc:
            run_profile(board, prof, tmp_path / "dis.csv", calibration=cal, confirm=True,
                        progress=once_past(1.5, board.disarm))
        assert emu.truth()["rotors"][0]["throttle"] == 0.0
    assert exc.value.reason == "board", exc.value
    assert "the board disarmed on its own at board time" in str(exc.value)
    assert "(armed at " in str(exc.value)  # the board's own arm time, before the disarm


def _b(t: float, mean: float, noise: float = 40.0, n: int = 24) -> BracketStat:
    return BracketStat(t, (mean, 0.0), (noise, noise), n)


def test_zero_agreement_rule() -> None:
    """Drift of a few counts passes; a shift of more than 3 x the noise does
    not; short brackets need 5 standard errors; a silent cell needs a count."""
    ok = zero_agreement([_b(0, 8000), _b(10, 8010), _b(20, 7990)], 3.0, ("c", "c"), (1, 1))
    assert ok["ok"] and ok["brackets"] == 3
    bad = zero_agreement([_b(0, 8000), _b(10, 8130), _b(20, 8000)], 3.0, ("c", "c"), (1, 1))
    assert [d["brackets"] for d in bad["disagreements"]] == [[0, 1], [1, 2]]
    assert bad["disagreements"][0]["diff"] == 130 and bad["disagreements"][1]["diff"] == -130
    # two readings each: 5 standard errors (5 * 40) is the wider bound
    short = zero_agreement([_b(0, 8000, n=2), _b(1, 8150, n=2)], 3.0, ("c", "c"), (1, 1))
    assert short["ok"]
    silent = zero_agreement([_b(0, 8000, 0.0), _b(1, 8001, 0.0), _b(2, 8003, 0.0)], 3.0,
                            ("c", "c"), (1, 1))
    assert [d["brackets"] for d in silent["disagreements"]] == [[1, 2]]
