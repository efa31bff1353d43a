"""Bad input: unknown rig, malformed parameter and scenario files (file,
line and key in the error), bad --fault specs, a port already in use."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest
from rotorlink import sim

ROTORLINK = [sys.executable, "-m", "rotorlink.cli"]


def _sim(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    sim.lib.build()
    return subprocess.run([sys.executable, "-m", "rotorlink.sim", "--no-build", "--speed", "max",
                           "--duration", "0.5", "--no-pty", *args],
                          capture_output=True, text=True, timeout=timeout)


def _fails(res: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert res.returncode != 0, res.stdout
    assert "rotorlink-sim: pty=" not in res.stdout
    for n in needles:
        assert n in res.stderr, res.stderr


def test_unknown_rig():
    _fails(_sim("--rig", "hover"), "unknown rig 'hover'", "still, stand, coaxial")


def test_rotorlink_sim_subcommand_reports_bad_rig():
    res = subprocess.run([sys.executable, "-c", "from rotorlink.cli import main; "
                          "raise SystemExit(main(['sim', '--rig', 'hover']))"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 1
    assert "rotorlink: error: unknown rig 'hover'" in res.stderr


@pytest.mark.parametrize(("text", "needles"), [
    ("[rotor.upper]\nk_T = 1e-5\nk_X = 3\n", ["p.toml:3: rotor.upper.k_X: unknown parameter"]),
    ("[rotor.upper]\nk_T = \"big\"\n", ["p.toml:2: rotor.upper.k_T: must be a number"]),
    ("[rotor.upper]\n\nk_T = -1.0\n", ["p.toml:3: rotor.upper.k_T: must be within"]),
    ("[coaxial]\nmass = 0.3\ninertia = [1, 2]\n",
     ["p.toml:3: coaxial.inertia: must be an array of 3"]),
    ("[rc]\nprotocol = \"dsm\"\n", ["p.toml:2: rc.protocol: must be one of", "'sbus'"]),
    ("[bogus]\nx = 1\n", ["p.toml:2: bogus.x: unknown parameter"]),
    ("[rotor.upper\nk_T = 1\n", ["p.toml: not valid TOML", "line 1"]),
])
def test_bad_parameter_files_name_file_line_and_key(tmp_path, text, needles):
    p = tmp_path / "p.toml"
    p.write_text(text)
    res = _sim("--rig", "stand", "--params", str(p))
    _fails(res, *needles)


def test_missing_parameter_file(tmp_path):
    res = _sim("--params", str(tmp_path / "nope.toml"))
    _fails(res, "nope.toml: cannot read the parameter file")


def test_a_good_parameter_file_is_applied(tmp_path):
    p = tmp_path / "fit.toml"
    p.write_text("[meta]\nsource = \"bench fit\"\n[rotor.upper]\nk_T = 3.0e-5\nk_Q = 1.1e-6\n")
    with sim.launch(rig="stand", params=p) as emu:
        t = emu.truth()
        assert len(t["rotors"]) == 1  # only [rotor.upper]: a one-rotor stand
    with sim.launch(rig="stand", params={"rotor": {"upper": {"k_T": 3e-5}, "lower": {}}}) as emu:
        assert len(emu.truth()["rotors"]) == 2


@pytest.mark.parametrize(("text", "needles"), [
    ("[[fault]]\nat_ms = 10\nkind = \"melt\"\n", ["s.toml:1: unknown fault kind 'melt'"]),
    ("[[fault]]\nkind = \"imu_stuck\"\n\n[[fault]]\nkind = \"gps_loss\"\n",
     ["s.toml:1: [[fault]] #1 (imu_stuck) has no 'at_ms'"]),
    ("[[fault]]\nat_ms = 1\nkind = \"corrupt\"\nrate = 2.0\n",
     ["s.toml:1: corrupt.rate: must be within 0..1"]),
    ("[[fault]]\nat_ms = 1\nkind = \"corrupt\"\nmode = \"smash\"\n",
     ["corrupt.mode: must be one of"]),
    ("[[fault]]\nat_ms = 1\nkind = \"latency\"\nspeed = 3\n",
     ["latency: unknown parameter 'speed'"]),
    ("[[fault]]\nat_ms = -5\nkind = \"latency\"\n", ["at_ms must be a number >= 0"]),
    ("[faults]\nx = 1\n", ["unknown table(s) faults"]),
])
def test_bad_scenario_files(tmp_path, text, needles):
    s = tmp_path / "s.toml"
    s.write_text(text)
    _fails(_sim("--scenario", str(s)), *needles)


@pytest.mark.parametrize(("spec", "needle"), [
    ("melt", "unknown fault kind 'melt'"),
    ("corrupt:rate", "parameter 'rate' is not key=value"),
    ("link_drop@soon", "expected NAME[:key=val,...][@START_MS[+DURATION_MS]]"),
    ("hx711_stuck:channel=3", "hx711_stuck.channel: must be within 0..1"),
])
def test_bad_fault_specs(spec, needle):
    _fails(_sim("--fault", spec), needle)


def test_bad_speed():
    _fails(_sim("--speed", "warp"), "--speed 'warp': expected real, max or a number")


def test_link_port_in_use():
    blocker = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    blocker.bind(("127.0.0.1", 0))
    blocker.listen(1)
    port = blocker.getsockname()[1]
    try:
        _fails(_sim("--tcp-port", str(port)), f"link port 127.0.0.1:{port} is already in use")
    finally:
        blocker.close()


def test_launch_reports_the_emulators_error():
    with pytest.raises(sim.SimError, match="unknown rig 'hover'"):
        sim.launch(rig="hover")
