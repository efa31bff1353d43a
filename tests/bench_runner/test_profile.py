"""Profiles are validated completely before anything moves; errors name the
file, the line and the field."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from benchkit import stand_toml
from rotorlink.bench.errors import ProfileError
from rotorlink.bench.profile import load_profile, shipped_profiles

# the errors below name lines of this text: `name = "t"` is line 1, so the
# stand's lines are stand_toml's plus one
GOOD = 'name = "t"\n' + stand_toml(name="s", max_throttle_pct=60.0, settle_and_run=False) + """\
[[segment]]
kind = "ramp"
from = 30
to = 50
duration_s = 2.0
[[segment]]
kind = "step"
levels = [25, 30, 35]
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "p.toml"
    p.write_text(text, encoding="utf-8")
    return p


def error_of(tmp_path: Path, text: str) -> str:
    with pytest.raises(ProfileError) as exc:
        load_profile(write(tmp_path, text))
    return str(exc.value)


def test_shipped_profiles_load_and_are_the_papers_tests() -> None:
    shipped = shipped_profiles()
    assert {"step", "ramp", "grid", "coaxial"} <= set(shipped)
    step = load_profile(shipped["step"])
    assert [p.throttle["upper"] for p in step.segments[0].points] == [25, 30, 35, 40, 45, 50]
    ramp = load_profile(shipped["ramp"]).segments[0]
    assert (ramp.ramp_from, ramp.ramp_to, ramp.up_and_down) == (40, 80, True)
    grid = load_profile(shipped["grid"]).segments[0]
    assert len(grid.points) == 4 * 3
    coax = load_profile(shipped["coaxial"])
    assert [r.name for r in coax.stand.rotors] == ["upper", "lower"]
    # each rotor in turn: the first half drives only the upper rotor
    assert [set(p.throttle) for p in coax.segments[0].points[:4]] == [{"upper"}] * 4


def test_good_profile_values(tmp_path: Path) -> None:
    p = load_profile(write(tmp_path, GOOD))
    assert p.limits.max_throttle_pct == 60.0
    assert p.stand.rotors[0].esc_us(25) == 1250
    assert p.stand.rotors[0].servo_us(0.5) == 1750
    assert p.segments[1].points[2].throttle == {"upper": 35.0}


def test_throttle_over_the_configured_max_names_line_and_field(tmp_path: Path) -> None:
    msg = error_of(tmp_path, GOOD.replace("levels = [25, 30, 35]", "levels = [25, 30, 65]"))
    assert msg.endswith("p.toml:24: segment[1].levels[2]: 65 % is above "
                        "limits.max_throttle_pct (60 %)"), msg
    msg = error_of(tmp_path, GOOD.replace("to = 50", "to = 70"))
    assert "p.toml:20: segment[0].to: 70 % is above" in msg


def test_unknown_channel_and_rotor(tmp_path: Path) -> None:
    msg = error_of(tmp_path, GOOD.replace("esc_channel = 0", "esc_channel = 9"))
    assert "p.toml:6: stand.rotor[0].esc_channel: must be within 0..7, got 9" in msg
    msg = error_of(tmp_path, GOOD.replace("rpm_channel = 0", "rpm_channel = 2"))
    assert "p.toml:8: stand.rotor[0].rpm_channel: must be within 0..1, got 2" in msg
    msg = error_of(tmp_path, GOOD.replace("pitch_channel = 2", "pitch_channel = 0"))
    assert "p.toml:7: stand.rotor[0].pitch_channel: output channel 0 is already" in msg
    msg = error_of(tmp_path, GOOD + 'rotors = ["lower"]\n')
    assert "p.toml:25: segment[1].rotors[0]: unknown rotor 'lower' (the stand has upper)" in msg


def test_missing_limit_wrong_type_unknown_field(tmp_path: Path) -> None:
    msg = error_of(tmp_path, GOOD.replace("rpm = 6000.0\n", ""))
    assert "p.toml:9: limits.rpm: is required" in msg
    msg = error_of(tmp_path, GOOD.replace("current_a = 20.0", 'current_a = "lots"'))
    assert "p.toml:12: limits.current_a: must be a number, got str 'lots'" in msg
    msg = error_of(tmp_path, GOOD.replace("duration_s = 2.0", "duration_s = 2.0\nlevels = [1]"))
    assert "p.toml:22: segment[0].levels: not a field of a ramp segment" in msg
    msg = error_of(tmp_path, GOOD.replace('kind = "ramp"', 'kind = "sweep"'))
    assert "p.toml:18: segment[0].kind: must be one of step, ramp, grid, hold" in msg
    msg = error_of(tmp_path, GOOD.replace("[limits]", "[limit]"))
    assert "p.toml:9: limit: unknown field" in msg


def test_pitch_needs_a_pitch_servo_and_toml_errors(tmp_path: Path) -> None:
    msg = error_of(tmp_path, GOOD.replace("pitch_channel = 2\n", "") + "pitch = 0.5\n")
    assert "segment[1].pitch: rotor 'upper' has no pitch_channel" in msg
    msg = error_of(tmp_path, GOOD.replace("[stand]", "[stand"))
    assert "not valid TOML" in msg
    with pytest.raises(ProfileError, match="cannot read the profile"):
        load_profile(tmp_path / "missing.toml")


def test_cli_shortcut_over_max_throttle_moves_nothing(tmp_path: Path) -> None:
    """The shortcut is validated before any connection is attempted: the URL
    here does not even exist."""
    r = subprocess.run([sys.executable, "-m", "rotorlink.cli", "bench", "step",
                        "socket://127.0.0.1:1", "--levels", "25,90", "--yes", "--raw"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert "segment[0].levels[1]: 90 % is above limits.max_throttle_pct (80 %)" in r.stderr
    r = subprocess.run([sys.executable, "-m", "rotorlink.cli", "bench", "step",
                        "socket://127.0.0.1:1", "--levels", "25", "--rotor", "lower", "--raw"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "unknown rotor 'lower'" in r.stderr
