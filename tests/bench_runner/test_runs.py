"""Step, ramp and grid profiles on the emulator's stand rig, fitted against
the emulator's true coefficients; the fit's parameter file goes back into
the emulator."""

from __future__ import annotations

import csv
import io
import json
import tomllib
from pathlib import Path

import pytest
from benchkit import TRUTH, calibrate_with_masses, make_profile, stand
from rotorlink import sim
from rotorlink.bench.fit import fit_run, format_fit
from rotorlink.bench.progress import ProgressPrinter
from rotorlink.bench.record import read_run
from rotorlink.bench.runner import run_profile


def rel(a: float, b: float) -> float:
    return abs(a / b - 1)


def test_step_profile_fit_within_1_percent_and_params_go_back_into_the_emulator(
        tmp_path: Path) -> None:
    prof = make_profile()
    with stand(seed=3) as (emu, board):
        cal = calibrate_with_masses(emu, board, tmp_path / "cal.json")
        res = run_profile(board, prof, tmp_path / "step.csv", calibration=cal, confirm=True)
        truth = emu.truth()
    assert truth["rotors"][0]["throttle"] == 0.0 and truth["outputs"][0] == 1000
    assert res.aborted is None and len(res.settle) == 4
    assert all(s["settled"] and 0.1 < s["settle_s"] < 2.0 for s in res.settle), res.settle
    # every row streamed: header lines + rows
    lines = (tmp_path / "step.csv").read_text().splitlines()
    assert lines[0] == "# rotorlink-bench-csv 1" and len(lines) == 3 + res.rows
    summary = json.loads(res.summary_path.read_text())
    assert summary["rows"] == res.rows and summary["aborted"] is None
    assert len(summary["brackets"]) == 2  # before and after the segment
    fit = fit_run(res.csv_path)
    r = fit.rotors["upper"]
    assert rel(r.k_T.value, TRUTH["upper"]["k_T"]) < 0.01, format_fit(fit)
    assert rel(r.k_Q.value, TRUTH["upper"]["k_Q"]) < 0.01, format_fit(fit)
    assert r.spin == 1
    assert r.k_T.ci95[0] < r.k_T.value < r.k_T.ci95[1]
    assert r.k_T_offset is not None and r.offset_T is not None
    assert rel(r.k_T_offset.value, TRUTH["upper"]["k_T"]) < 0.01
    assert abs(r.offset_T.value) < 0.01
    # aerodynamics from D = 0.34 m at 15 degC, 101325 Pa
    assert fit.rho == pytest.approx(1.2250, abs=1e-4)
    c_t = 4 * 3.14159265 ** 2 * r.k_T.value / (1.225 * 0.34 ** 4)
    assert pytest.approx(c_t, rel=1e-3) == r.C_T
    assert r.figure_of_merit is not None and 0 < r.figure_of_merit < 1
    assert r.omega_max is not None and rel(r.omega_max, 400.0) < 0.03
    assert all(p.exists() and p.stat().st_size > 10000 for p in fit.plots)
    eff = [p for p in fit.points if p["overall_g_per_W"]]
    assert len(eff) == 4 and all(0 < p["motor_efficiency"] < 1 for p in eff)
    text = fit.params_path.read_text()
    assert "[rotor.upper]" in text and "[rotor.lower]" not in text
    for rig in ("stand", "coaxial"):
        with sim.launch(rig=rig, seed=1, speed="max", params=fit.params_path,
                        extra_args=("--no-pty",)) as emu2:
            assert emu2.truth()["rig"] == rig


def test_ramp_profile_up_and_down_hysteresis(tmp_path: Path) -> None:
    prof = make_profile([{"kind": "ramp", "from": 30, "to": 60, "duration_s": 2.0,
                          "up_and_down": True}])
    with stand(seed=4) as (emu, board):
        cal = calibrate_with_masses(emu, board, tmp_path / "cal.json")
        res = run_profile(board, prof, tmp_path / "ramp.csv", calibration=cal, confirm=True)
    run = read_run(res.csv_path)
    phases = set(run.columns["phase"])
    assert {"zero", "ramp_up", "ramp_down"} <= phases
    fit = fit_run(res.csv_path)
    r = fit.rotors["upper"]
    assert rel(r.k_T.value, TRUTH["upper"]["k_T"]) < 0.01, format_fit(fit)
    assert rel(r.k_Q.value, TRUTH["upper"]["k_Q"]) < 0.01, format_fit(fit)
    h = fit.hysteresis
    assert h is not None and len(h["throttle_pct"]) >= 25
    # the motor lags the command: going up the thrust trails the way down
    assert h["mean_thrust_diff"] < 0


def test_grid_profile_pitch_scaling(tmp_path: Path) -> None:
    prof = make_profile([{"kind": "grid", "throttle": [40, 60], "pitch": [-0.5, 0.0, 0.5],
                          "sample_s": 0.4}])
    with stand(seed=5) as (emu, board):
        cal = calibrate_with_masses(emu, board, tmp_path / "cal.json")
        res = run_profile(board, prof, tmp_path / "grid.csv", calibration=cal, confirm=True)
    assert len(res.settle) == 6
    fit = fit_run(res.csv_path)
    r = fit.rotors["upper"]
    assert rel(r.k_T.value, TRUTH["upper"]["k_T"]) < 0.01, format_fit(fit)
    assert r.k_T_pitch is not None and abs(r.k_T_pitch - 0.5) < 0.02
    assert r.k_Q_pitch is not None and abs(r.k_Q_pitch - 0.5) < 0.02
    written = tomllib.loads(fit.params_path.read_text())
    assert written["rotor"]["upper"]["k_T_pitch"] == pytest.approx(r.k_T_pitch, rel=1e-5)


def test_coaxial_each_rotor_and_torque_balance(tmp_path: Path) -> None:
    prof = make_profile([{"kind": "grid", "throttle": [35, 50, 65], "sample_s": 0.4},
                         {"kind": "step", "levels": [40, 55], "sample_s": 0.4}], coaxial=True)
    with stand(seed=6, coaxial=True) as (emu, board):
        cal = calibrate_with_masses(emu, board, tmp_path / "cal.json")
        res = run_profile(board, prof, tmp_path / "coax.csv", calibration=cal, confirm=True)
    fit = fit_run(res.csv_path)
    for name in ("upper", "lower"):
        r = fit.rotors[name]
        assert rel(r.k_T.value, TRUTH[name]["k_T"]) < 0.01, format_fit(fit)
        assert rel(r.k_Q.value, TRUTH[name]["k_Q"]) < 0.01, format_fit(fit)
        assert r.spin == TRUTH[name]["spin"]
    tb = fit.torque_balance
    assert tb is not None
    assert tb["omega_ratio_lower_over_upper"] == pytest.approx(
        (9.97e-7 / 8.97e-7) ** 0.5, rel=0.01)
    text = fit.params_path.read_text()
    assert "[rotor.upper]" in text and "[rotor.lower]" in text and "spin = -1" in text
    with sim.launch(rig="coaxial", seed=1, speed="max", params=fit.params_path,
                    extra_args=("--no-pty",)) as emu2:
        assert emu2.truth()["rig"] == "coaxial"


def test_rcbenchmark_columns_open_and_fit(tmp_path: Path) -> None:
    prof = make_profile([{"kind": "step", "levels": [40, 60], "sample_s": 0.4}])
    with stand(seed=7) as (emu, board):
        cal = calibrate_with_masses(emu, board, tmp_path / "cal.json")
        res = run_profile(board, prof, tmp_path / "rcb.csv", calibration=cal, confirm=True,
                          rcbenchmark=True)
    with open(res.csv_path, newline="", encoding="utf-8") as f:
        header = next(csv.reader(f))
    assert header[:2] == ["Time (s)", "ESC signal (µs)"]
    assert {"Thrust (kgf)", "Torque (N·m)", "Voltage (V)", "Current (A)",
            "Motor Optical Speed (RPM)", "Electrical Power (W)"} <= set(header)
    fit = fit_run(res.csv_path, plots=False)
    assert rel(fit.rotors["upper"].k_T.value, TRUTH["upper"]["k_T"]) < 0.01


def test_raw_counts_run_and_plain_progress_lines(tmp_path: Path) -> None:
    """--raw records HX711 counts without a calibration (thrust and torque
    limits then cannot apply); the progress printer writes plain lines when
    its stream is not a terminal."""
    prof = make_profile([{"kind": "hold", "throttle": 40, "duration_s": 1.5}])
    buf = io.StringIO()
    printer = ProgressPrinter(stream=buf, every_s=0.0)
    with stand(seed=8) as (_emu, board):
        res = run_profile(board, prof, tmp_path / "raw.csv", calibration=None, confirm=True,
                          progress=printer)
    printer.close()
    header = (tmp_path / "raw.csv").read_text().splitlines()[2]
    assert "thrust (counts)" in header and "torque (counts)" in header
    run = read_run(res.csv_path)
    holds = [t for t, p in zip(run.columns["thrust"], run.columns["phase"], strict=True)
             if p == "hold"]
    # 40 %: k_T (160 rad/s)^2 = 0.58 N less the battery's sag, at the cell's
    # 42000 counts/N, zeroed on the bracket
    assert 0.52 * 42000 < sum(holds[-40:]) / 40 < 0.59 * 42000
    lines = buf.getvalue().splitlines()
    assert len(lines) > 20
    hold_line = next(x for x in lines if "hold" in x)
    assert "s left" in hold_line and "margin" in hold_line and "thrust" not in \
        hold_line.split("margin")[1]
    assert "current" in hold_line.split("margin")[1]
