"""The fit's 95 % intervals against the emulator's truth over 20 seeds, and
`bench fit` on files that are not bench runs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from benchkit import TRUTH, calibrate_with_masses, make_profile, stand
from rotorlink.bench.errors import NotABenchRun
from rotorlink.bench.fit import air_density, fit_run
from rotorlink.bench.runner import run_profile

SEEDS = range(1, 21)


def test_95_percent_intervals_contain_the_truth_in_17_of_20_seeds(tmp_path: Path) -> None:
    prof = make_profile([{"kind": "step", "levels": [30, 45, 60], "sample_s": 0.4}],
                        settle={"window_s": 0.2}, run={"zero_s": 0.3})
    hits_t = hits_q = 0
    worst = 0.0
    worst_seed: tuple[object, ...] = ()
    for seed in SEEDS:
        with stand(seed=seed) as (emu, board):
            cal = calibrate_with_masses(emu, board, tmp_path / f"cal{seed}.json")
            res = run_profile(board, prof, tmp_path / f"run{seed}.csv", calibration=cal,
                              confirm=True)
        r = fit_run(res.csv_path, plots=False).rotors["upper"]
        err = max(abs(r.k_T.value / TRUTH["upper"]["k_T"] - 1),
                  abs(r.k_Q.value / TRUTH["upper"]["k_Q"] - 1))
        if err > worst:
            worst, worst_seed = err, (seed, r.k_T.value, r.k_Q.value, cal.cells[0].scale,
                                      cal.cells[1].scale, res.settle, res.summary["brackets"])
        lo, hi = r.k_T.ci95
        hits_t += lo <= TRUTH["upper"]["k_T"] <= hi
        lo, hi = r.k_Q.ci95
        hits_q += lo <= TRUTH["upper"]["k_Q"] <= hi
    print(f"k_T interval hits {hits_t}/20, k_Q {hits_q}/20, worst error {worst * 100:.3f} %")
    assert hits_t >= 17 and hits_q >= 17, (hits_t, hits_q)
    assert worst < 0.01, worst_seed


def fit_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rotorlink.cli", "bench", "fit", *args],
                          capture_output=True, text=True, timeout=120)


def test_a_csv_that_is_not_a_bench_run(tmp_path: Path) -> None:
    other = tmp_path / "other.csv"
    other.write_text("a,b,c\n1,2,3\n")
    r = fit_cli(str(other))
    assert r.returncode == 1
    assert "not a bench run: the first line is 'a,b,c'" in r.stderr
    with pytest.raises(NotABenchRun, match="cannot read it"):
        fit_run(tmp_path / "missing.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("# rotorlink-bench-csv 1\n# meta {\"stand\": {\"rotors\": [{\"name\": "
                   "\"upper\"}]}}\nt_board (s),thrust (N)\n1,2\n")
    with pytest.raises(NotABenchRun, match=r"bad.csv:3: columns do not match"):
        fit_run(bad)
    newer = tmp_path / "newer.csv"
    newer.write_text("# rotorlink-bench-csv 7\n")
    with pytest.raises(NotABenchRun, match="version 7, this tool reads 1"):
        fit_run(newer)
    rcb = tmp_path / "rcb.csv"
    rcb.write_text("Time (s),ESC signal (µs),Thrust (kgf)\n0,1000,0\n")
    with pytest.raises(NotABenchRun, match="RCbenchmark-style header without"):
        fit_run(rcb)


def test_fit_cli_prints_coefficients_and_writes_files(tmp_path: Path) -> None:
    prof = make_profile([{"kind": "step", "levels": [35, 50, 65], "sample_s": 0.4}])
    with stand(seed=21) as (emu, board):
        cal = calibrate_with_masses(emu, board, tmp_path / "cal.json")
        res = run_profile(board, prof, tmp_path / "r.csv", calibration=cal, confirm=True)
    r = fit_cli(str(res.csv_path), "--temperature", "30", "--pressure", "90000", "--out",
                str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    assert "k_T = 2.2" in r.stdout and "95% CI" in r.stdout and "C_T = " in r.stdout
    rho = air_density(30, 90000)
    assert rho == pytest.approx(90000 / (287.05 * 303.15))
    assert f"air density {rho:.4f}" in r.stdout
    for name in ("r.fit.json", "r.params.toml", "r.fit.png", "r.throttle.png"):
        assert (tmp_path / "out" / name).exists(), name
    r = fit_cli(str(res.csv_path), "--pressure", "5", "--no-plots")
    assert r.returncode == 1 and "is not an air pressure" in r.stderr
