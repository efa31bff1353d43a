"""`rotorlink fly - --sim coaxial MISSION`, run as a user runs it (a real
subprocess, the real emulator): no parameter file, no pacing options; the
figures it prints agree with its log."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.fly.conftest import held_height_errors, rms, short_mission

EXE = str(Path(sys.executable).with_name("rotorlink"))


def _fly(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([EXE, "fly", *args], capture_output=True, text=True, timeout=600,
                          cwd=cwd)


@pytest.mark.timeout(900)
def test_sim_flight_prints_its_figures_and_writes_the_truth(tmp_path: Path) -> None:
    m = short_mission(tmp_path)
    r = _fly("-", "--sim", "coaxial", str(m), "--seed", "2", cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    d = tmp_path / "flight-short"  # the default log dir: flight-MISSION
    summary = json.loads((d / "summary.json").read_text())
    assert summary["outcome"] == "completed"
    landed = re.search(r"^landed (\d+\.\d\d) m from home \(true position\)$", r.stdout, re.M)
    assert landed, r.stdout
    assert float(landed[1]) == pytest.approx(summary["landed_from_home_m"], abs=0.005)
    assert float(landed[1]) < 1.0
    # the one waypoint of the mission (file line 4, 6 m, held 3 s)
    wp = re.findall(r"^waypoint line (\d+): height (\d+\.\d) m, (\d+\.\d{3}) m RMS "
                    r"\(true position\)$", r.stdout, re.M)
    assert [(a, b) for a, b, _ in wp] == [("4", "6.0")], r.stdout
    errs = held_height_errors(d)
    assert sorted(errs) == ["1"] and len(errs["1"]) >= 25  # 3 s, truth every 5th step
    assert float(wp[0][2]) == pytest.approx(rms(errs["1"]), abs=0.0005)
    assert summary["height_rms_m"] == pytest.approx([rms(errs["1"])], rel=1e-9)
    # with --sim the log also holds the emulator's truth, as the README says
    assert (d / "truth.csv").read_text().startswith("t_us,truth_t_us,north,east,down,")
    assert (d / "board.rlog").stat().st_size > 100_000


@pytest.mark.parametrize(("args", "error"), [
    (["-", "M"], "URL '-' needs --sim coaxial (or give the board's URL)"),
    (["-", "M", "--sim", "stand"], "--sim stand: fly needs the coaxial helicopter (--sim coaxial)"),
    (["socket://127.0.0.1:9", "M", "--sim", "coaxial"],
     "give URL '-' with --sim (not 'socket://127.0.0.1:9')"),
    (["socket://127.0.0.1:9", "M", "--seed", "3"],
     "--seed, --speed and --fault configure the emulator: use them with --sim coaxial"),
    (["-", "M", "--sim", "coaxial", "--speed", "fast"],
     "--speed 'fast': expected real, max or a factor > 0"),
])
def test_sim_arguments_checked_before_anything_starts(tmp_path: Path, args: list[str],
                                                      error: str) -> None:
    m = short_mission(tmp_path)
    r = _fly(*[str(m) if a == "M" else a for a in args], cwd=tmp_path)
    assert r.returncode == 1
    assert r.stderr.strip() == f"rotorlink: error: {error}"
    assert r.stdout == ""
    assert not (tmp_path / "flight-short").exists()
