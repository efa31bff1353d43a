"""Every abort path on the emulator: each limit, a stalled motor (silent RPM
while commanded), a lost link, Ctrl-C; and the bad inputs that must move
nothing. After an abort the motor is at zero (emulator truth and the
board's OUTPUTS) within one sample period of the breach, and every sample
up to it is in the CSV."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from benchkit import (
    LEAD,
    ONE_ROTOR,
    SPEED,
    THRUST_SCALE,
    TORQUE_SCALE,
    calibrate_with_masses,
    connect_to,
    make_profile,
    stand,
)
from rotorlink import sim
from rotorlink.bench.calibration import G0, calibrate, load_calibration, set_scale, tare
from rotorlink.bench.errors import BenchError, CalibrationError, RunAborted
from rotorlink.bench.record import read_run
from rotorlink.bench.runner import Progress, run_profile

SAMPLE_PERIOD_S = 1 / 80  # one LOADCELL sample
HIGH = {"thrust_n": 50.0, "torque_nm": 5.0, "current_a": 100.0, "power_w": 2000.0,
        "rpm": 50000.0, "voltage_sag_v": 10.0, "max_throttle_pct": 80.0}
RAMP = [{"kind": "ramp", "from": 20, "to": 75, "duration_s": 3.0}]
LIMITS = {  # each breached part way up the ramp (70 %: about 1.7 N, 0.077 N*m, 2.7 A)
    "thrust_n": 1.0, "torque_nm": 0.04, "current_a": 1.5, "power_w": 15.0, "rpm": 2000.0,
    "voltage_sag_v": 0.06,
}


def assert_motor_stopped(emu: sim.EmulatorProcess) -> None:
    truth = emu.truth()
    assert truth["rotors"][0]["throttle"] == 0.0
    assert truth["outputs"][0] == 1000


def test_each_limit_aborts_within_one_sample_with_the_motor_at_zero(tmp_path: Path) -> None:
    with stand(seed=11) as (emu, board):
        cal = calibrate_with_masses(emu, board, tmp_path / "cal.json")
        for name, value in LIMITS.items():
            prof = make_profile(RAMP, limits={**HIGH, name: value})
            csv_path = tmp_path / f"{name}.csv"
            with pytest.raises(RunAborted) as exc:
                run_profile(board, prof, csv_path, calibration=cal, confirm=True)
            err = exc.value
            assert err.reason == "limit"
            assert f"limit {name} exceeded" in str(err) and "disarmed" in str(err)
            ab = err.result.aborted
            assert ab["limit"] == name and ab["value"] > value
            assert ab["motors_zero_after_s"] is not None
            # from the moment the host saw the breach: within one sample period;
            # from the breaching measurement's own timestamp (POWER is sent at
            # 100 Hz with its latest sample): within one more period
            assert 0 <= ab["motors_zero_after_s"] <= SAMPLE_PERIOD_S, (name, ab)
            assert ab["motors_zero_after_sample_s"] <= 2 * SAMPLE_PERIOD_S, (name, ab)
            assert_motor_stopped(emu)
            run = read_run(csv_path)
            phases = run.columns["phase"]
            assert "ramp_up" in phases and phases[-1] == "abort"
            # every sample up to the breach is kept: the last ramp row is the
            # breaching load sample, or (power, RPM) the one next to it
            last = max(i for i, p in enumerate(phases) if p == "ramp_up")
            assert abs(ab["t_board_s"] - run.columns["t"][last]) <= SAMPLE_PERIOD_S
            summary = json.loads(csv_path.with_suffix(".json").read_text())
            assert summary["aborted"]["limit"] == name
            assert summary["rows"] == len(run)


def test_stalled_motor_rpm_silent_while_commanded_aborts(tmp_path: Path) -> None:
    prof = make_profile([{"kind": "hold", "throttle": 50, "duration_s": 6.0}])
    with stand(seed=12) as (emu, board):
        cal = calibrate_with_masses(emu, board, tmp_path / "cal.json")
        injected: dict[str, Any] = {}

        def progress(p: Progress) -> None:
            if not injected and p.t_board_s > 1.5 and p.rpm["upper"] > 1000:
                injected["t"] = p.t_board_s
                emu.fault("esc_failure", rotor=0)

        with pytest.raises(RunAborted) as exc:
            run_profile(board, prof, tmp_path / "stall.csv", calibration=cal, confirm=True,
                        progress=progress)
        assert exc.value.reason == "stall"
        assert "rotor upper: RPM sensor 0 silent" in str(exc.value)
        assert_motor_stopped(emu)
        ab = exc.value.result.aborted
        assert ab["motors_zero_after_s"] <= SAMPLE_PERIOD_S
    run = read_run(tmp_path / "stall.csv")
    assert run.columns["phase"].count("hold") > 100


def test_lost_link_aborts_and_the_board_failsafe_stops_the_motor(tmp_path: Path) -> None:
    """The link drops both ways for 1 s of board time in the middle of a
    hold. Neither side hears the other, so the board's own failsafe (300 ms,
    the default) must stop the motor: judged in board time, as the board
    does. (This test once failed now and then: a 3 s drop against a 3 s failsafe and a
    check 100 ms after the drop raced the spin-down; now the failsafe acts
    inside the drop and the check waits for the spin-down.) The host reports
    `link` either way it notices: no sample for `link_timeout_s`, or the
    board-time gap it finds when the link returns."""
    prof = make_profile([{"kind": "hold", "throttle": 45, "duration_s": 8.0}])
    with stand(seed=13) as (emu, board):
        cal = calibrate_with_masses(emu, board, tmp_path / "cal.json")
        # the host's own wall-clock silence watch is not under test: while the
        # link is down the board only moves on as this test sends frames
        board.link_timeout = 120.0
        dropped: dict[str, Any] = {}

        def progress(p: Progress) -> None:
            if not dropped and p.t_board_s > 1.5:
                dropped.update(emu.fault("link_drop", duration_ms=1000))

        with pytest.raises(RunAborted) as exc:
            run_profile(board, prof, tmp_path / "link.csv", calibration=cal, confirm=True,
                        progress=progress, link_timeout_s=1.0)
        assert exc.value.reason == "link", exc.value
        # board time follows the host's frames (pacing): harmless ones carry it
        # past the drop and 0.5 s of spin-down (100 time constants of the ESC)
        target = dropped["board_time_us"] + 1_000_000 + 500_000
        hang_guard = time.monotonic() + 120
        def status_us() -> int:
            return -1 if board.status is None else board.status.field("uptime_ms") * 1000

        while emu.board_time() < target or status_us() < target:  # a STATUS from after it
            assert time.monotonic() < hang_guard, "the emulator stopped advancing"
            board.send("TIMESYNC_REQ", host_time_ns=time.time_ns())
            time.sleep(0.001)
        assert_motor_stopped(emu)
        assert emu.truth()["rotors"][0]["omega"] < 1.0
        # the board's failsafe did it: nothing the host sent got through the drop
        assert board.board_counters["failsafe_events"] >= 1
    rows = read_run(tmp_path / "link.csv")
    assert rows.columns["phase"].count("hold") > 50
    summary = json.loads((tmp_path / "link.json").read_text())
    assert summary["aborted"]["reason"] == "link"


def test_ctrl_c_in_the_cli_stops_the_motor_and_keeps_the_samples(tmp_path: Path) -> None:
    cal = tmp_path / "cal.json"
    csv_path = tmp_path / "hold.csv"
    with sim.launch(rig="stand", seed=14, speed=SPEED, params=ONE_ROTOR,
                    extra_args=LEAD) as emu:
        with connect_to(emu) as board:
            calibrate_with_masses(emu, board, cal)
        cmd = [sys.executable, "-m", "rotorlink.cli", "bench", "hold", emu.url,
               "--throttle", "40", "--duration", "120", "--yes", "--calibration", str(cal),
               "-o", str(csv_path), "--timeout", "5"]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                if csv_path.exists() and csv_path.read_text().count(",hold,") > 80:
                    break
                time.sleep(0.1)
            assert emu.truth()["rotors"][0]["throttle"] == pytest.approx(0.4)
            os.kill(proc.pid, signal.SIGINT)
            _, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 130, err  # an interrupt's status, as every command
        assert "run aborted (interrupt): interrupted (Ctrl-C)" in err
        assert f"samples kept in {csv_path}" in err
        assert_motor_stopped(emu)
    run = read_run(csv_path)
    assert run.columns["phase"].count("hold") > 80 and run.columns["phase"][-1] == "abort"
    assert json.loads(csv_path.with_suffix(".json").read_text())["aborted"]["reason"] == \
        "interrupt"


def test_bad_inputs_move_nothing(tmp_path: Path) -> None:
    prof = make_profile()
    with stand(seed=15) as (emu, board):
        # a load cell not calibrated: only the thrust cell has a scale
        p = tmp_path / "half.json"
        tare(board, p, seconds=0.3)
        set_scale(p, 0, 1 / 42000, "test")
        with pytest.raises(CalibrationError) as exc:
            run_profile(board, prof, tmp_path / "x.csv", calibration=load_calibration(p),
                        confirm=True)
        assert "load cell 1 (torque) is not calibrated" in str(exc.value)
        assert "--raw" in str(exc.value)
        with pytest.raises(CalibrationError, match="no calibration file"):
            load_calibration(tmp_path / "none.json")
        # not confirmed
        cal = calibrate_with_masses(emu, board, tmp_path / "cal.json")
        with pytest.raises(BenchError, match="not confirmed, nothing moved"):
            run_profile(board, prof, tmp_path / "y.csv", calibration=cal,
                        confirm=lambda what: False)
        # an unknown load-cell channel, a torque calibration without its arm
        with pytest.raises(CalibrationError, match="channel 5 does not exist"):
            calibrate(board, 0.5, 5, tmp_path / "cal.json")
        with pytest.raises(CalibrationError, match="needs --arm"):
            calibrate(board, 0.5, 1, tmp_path / "cal.json")
        with pytest.raises(CalibrationError, match="positive mass"):
            calibrate(board, -1.0, 0, tmp_path / "cal.json")
        # no mass placed: the cell does not move, the calibration is refused
        with pytest.raises(CalibrationError, match="is the mass on the cell"):
            calibrate(board, 0.5, 0, tmp_path / "cal.json", seconds=0.3,
                      ready=lambda msg: None)
        status = board.status
        assert status is not None and status.field("arm_state") == 0
        assert not (tmp_path / "x.csv").exists() and not (tmp_path / "y.csv").exists()
        truth = emu.truth()
        assert truth["rotors"][0]["throttle"] == 0.0 and truth["rotors"][0]["omega"] == 0.0


def test_calibrate_with_a_known_mass(tmp_path: Path) -> None:
    """Masses hung on the emulated cells (the emulator's `load`) give back
    the cells' configured scales, with the residual and the date stored."""
    with stand(seed=16) as (emu, board):
        p = tmp_path / "cal.json"
        with pytest.raises(CalibrationError, match="has no tare"):
            calibrate(board, 0.2, 0, p, ready=lambda msg: None)
        tare(board, p, seconds=0.5)
        seen: list[str] = []

        def hang(thrust: float, torque: float) -> Callable[[str], None]:
            def ready(msg: str) -> None:
                seen.append(msg)
                emu.load(thrust, torque)
            return ready

        for m in (0.1, 0.3):
            cal = calibrate(board, m, 0, p, seconds=0.5, ready=hang(m * G0, 0.0))
        cal = calibrate(board, 0.05, 1, p, arm_m=0.1, seconds=0.5,
                        ready=hang(0.0, 0.05 * G0 * 0.1))
        emu.load(0.0, 0.0)
    assert seen[0] == "place 0.1 kg on the thrust cell (0.9807 N)"
    assert seen[2] == "place 0.05 kg on a 0.1 m arm of the torque cell (0.04903 N*m)"
    assert cal.cells[0].scale == pytest.approx(1 / THRUST_SCALE, rel=0.002)
    assert cal.cells[1].scale == pytest.approx(1 / TORQUE_SCALE, rel=0.002)
    assert len(cal.cells[0].points) == 2 and cal.cells[0].residual is not None
    assert cal.cells[0].residual < 0.002  # N, RMS of the two-point fit
    again = load_calibration(p)
    assert again.cells[1].scale == cal.cells[1].scale and again.cells[1].date


def test_vibration_limit_reads_the_board_imu_and_aborts(tmp_path: Path) -> None:
    """The optional limit: RMS of |accel| about its mean over 0.25 s. The
    emulated IMU's own noise stands in for a shaking stand: a limit below it
    must abort once the window is full, with the motor at zero after."""
    prof = make_profile([{"kind": "hold", "throttle": 30, "duration_s": 4.0}],
                        limits={**HIGH, "vibration_ms2": 1e-4})
    assert prof.limits.vibration_ms2 == 1e-4
    with stand(seed=13) as (emu, board):
        cal = calibrate_with_masses(emu, board, tmp_path / "cal.json")
        with pytest.raises(RunAborted) as exc:
            run_profile(board, prof, tmp_path / "vib.csv", calibration=cal, confirm=True)
        ab = exc.value.result.aborted
        assert exc.value.reason == "limit" and ab["limit"] == "vibration_ms2"
        assert 1e-4 < ab["value"] < 1.0  # the IMU's noise, in m/s^2 RMS
        assert "limit vibration_ms2 exceeded" in str(exc.value)
        assert_motor_stopped(emu)
