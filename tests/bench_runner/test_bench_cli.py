"""`rotorlink bench` end to end as a user runs it: real subprocesses of the
CLI against the emulator's TCP link, one after the other."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from benchkit import LEAD, ONE_ROTOR, SPEED, THRUST_SCALE, TORQUE_SCALE, TRUTH, stand_toml
from rotorlink import sim

G0 = 9.80665
STAND = stand_toml(prop_diameter_m=0.34)


# The CLI steps are separate processes: the board time between them is the
# wall time a process takes to start (times the emulator's speed), which a
# loaded machine stretches. The cells' drift is set to zero so that what the
# test reads back depends only on the seed's noise, not on that wall time.
NO_DRIFT = {**ONE_ROTOR, "loadcell.thrust.drift_counts_per_s": 0.0,
            "loadcell.torque.drift_counts_per_s": 0.0}


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rotorlink.cli", "bench", *args],
                          capture_output=True, text=True, timeout=120)


def number_after(label: str, text: str) -> float:
    """The number printed right after `label` (the test reads the figure,
    not its rounding)."""
    m = re.search(re.escape(label) + r"\s*([-+0-9.eE]+)", text)
    assert m, f"{label!r} not in output:\n{text}"
    return float(m.group(1))


def test_tare_calibrate_step_and_fit_from_the_command_line(tmp_path: Path) -> None:
    cal = str(tmp_path / "cal.json")
    stand = tmp_path / "stand.toml"
    stand.write_text(STAND)
    with sim.launch(rig="stand", seed=31, speed=SPEED, params=NO_DRIFT,
                    extra_args=LEAD) as emu:
        url = emu.url
        r = cli("step", url, "--levels", "30,50", "--stand", str(stand), "--yes",
                "--calibration", cal, "--timeout", "5")
        assert r.returncode == 1 and "no calibration file" in r.stderr and "--raw" in r.stderr
        r = cli("tare", url, "--calibration", cal, "--timeout", "5")
        assert r.returncode == 0, r.stderr
        assert "load cell 0 (thrust): zero" in r.stdout
        r = cli("step", url, "--levels", "30,50", "--stand", str(stand), "--yes",
                "--calibration", cal, "--timeout", "5")
        assert r.returncode == 1 and "load cell 0 (thrust) is not calibrated" in r.stderr
        emu.load(0.2 * G0, 0.0)
        r = cli("calibrate", url, "--mass", "0.2", "--channel", "0", "--yes",
                "--calibration", cal, "--timeout", "5")
        assert r.returncode == 0, r.stderr
        # one point of 0.2 kg: 82,000 counts read with 40 counts of noise
        # over 80 samples, so the scale is good to about 1e-4
        scale = number_after("load cell 0 (thrust): scale", r.stdout)
        assert scale == pytest.approx(1 / THRUST_SCALE, rel=2e-3)
        emu.load(0.0, 0.05 * G0 * 0.1)
        r = cli("calibrate", url, "--mass", "0.05", "--channel", "1", "--arm", "0.1", "--yes",
                "--calibration", cal, "--timeout", "5")
        assert r.returncode == 0, r.stderr
        scale = number_after("load cell 1 (torque): scale", r.stdout)
        assert scale == pytest.approx(1 / TORQUE_SCALE, rel=2e-3)
        emu.load(0.0, 0.0)
        out = tmp_path / "run.csv"
        r = cli("step", url, "--levels", "30,45,60", "--sample-s", "0.4", "--stand", str(stand),
                "--yes", "--calibration", cal, "-o", str(out), "--fit", "--timeout", "5")
        assert r.returncode == 0, r.stderr
        assert "run complete: " in r.stdout and str(out) in r.stdout
        assert r.stdout.count("settled in") == 3
        assert "95% CI" in r.stdout
        assert number_after("k_T =", r.stdout) == pytest.approx(TRUTH["upper"]["k_T"], rel=0.02)
        assert number_after("k_Q =", r.stdout) == pytest.approx(TRUTH["upper"]["k_Q"], rel=0.03)
        assert emu.truth()["rotors"][0]["throttle"] == 0.0
    assert out.exists() and out.with_suffix(".json").exists()
    assert (tmp_path / "run.params.toml").exists()


def test_profiles_lists_the_shipped_ones() -> None:
    r = cli("profiles")
    assert r.returncode == 0
    for name in ("step", "ramp", "grid", "coaxial"):
        assert name in r.stdout


@pytest.mark.parametrize("case", ["directory", "no folder", "json"])
def test_step_checks_the_output_path_before_connecting(tmp_path: Path, case: str) -> None:
    """A bad `-o` is refused before the session opens: a listening socket
    stands in for the board and must never see a connection."""
    bad = {"directory": tmp_path, "no folder": tmp_path / "missing" / "run.csv",
           "json": tmp_path / "run.json"}[case]
    expect = {"directory": "is a directory", "no folder": "does not exist",
              "json": "ends in .json"}[case]
    stand = tmp_path / "stand.toml"
    stand.write_text(STAND)
    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        srv.setblocking(False)
        port = srv.getsockname()[1]
        r = cli("step", f"socket://127.0.0.1:{port}", "--levels", "30,50", "--stand", str(stand),
                "--yes", "--raw", "-o", str(bad), "--timeout", "5")
        with pytest.raises(BlockingIOError):
            srv.accept()  # nobody connected
    assert r.returncode == 1
    assert expect in r.stderr and f"-o {bad}" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
