"""`rotorlink bench` end to end as a user runs it: real subprocesses of the
CLI against the emulator's TCP link, one after the other."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from benchkit import LEAD, ONE_ROTOR, SPEED
from rotorlink import sim

G0 = 9.80665
STAND = """\
[stand]
name = "emulated stand"
[[stand.rotor]]
name = "upper"
esc_channel = 0
pitch_channel = 2
rpm_channel = 0
prop_diameter_m = 0.34
[limits]
thrust_n = 8.0
torque_nm = 0.4
current_a = 20.0
power_w = 200.0
rpm = 6000.0
voltage_sag_v = 1.5
max_throttle_pct = 80.0
[settle]
window_s = 0.2
[run]
zero_s = 0.3
failsafe_ms = 3000
"""


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rotorlink.cli", "bench", *args],
                          capture_output=True, text=True, timeout=120)


def test_tare_calibrate_step_and_fit_from_the_command_line(tmp_path: Path) -> None:
    cal = str(tmp_path / "cal.json")
    stand = tmp_path / "stand.toml"
    stand.write_text(STAND)
    with sim.launch(rig="stand", seed=31, speed=SPEED, params=ONE_ROTOR,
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
        assert "load cell 0 (thrust): scale 2.38" in r.stdout
        emu.load(0.0, 0.05 * G0 * 0.1)
        r = cli("calibrate", url, "--mass", "0.05", "--channel", "1", "--arm", "0.1", "--yes",
                "--calibration", cal, "--timeout", "5")
        assert r.returncode == 0, r.stderr
        assert "load cell 1 (torque): scale 1e-06" in r.stdout or "scale 1.00" in r.stdout
        emu.load(0.0, 0.0)
        out = tmp_path / "run.csv"
        r = cli("step", url, "--levels", "30,45,60", "--sample-s", "0.4", "--stand", str(stand),
                "--yes", "--calibration", cal, "-o", str(out), "--fit", "--timeout", "5")
        assert r.returncode == 0, r.stderr
        assert "run complete: " in r.stdout and str(out) in r.stdout
        assert r.stdout.count("settled in") == 3
        assert "k_T = 2.2" in r.stdout and "95% CI" in r.stdout
        assert emu.truth()["rotors"][0]["throttle"] == 0.0
    assert out.exists() and out.with_suffix(".json").exists()
    assert (tmp_path / "run.params.toml").exists()


def test_profiles_lists_the_shipped_ones() -> None:
    r = cli("profiles")
    assert r.returncode == 0
    for name in ("step", "ramp", "grid", "coaxial"):
        assert name in r.stdout
