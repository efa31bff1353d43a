"""The coaxial mixer: its numbers, its validation, and its match with the
emulator's coaxial rig (what the rig's servos and ESCs do with the pulses)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import rotorlink
from rotorlink import sim
from rotorlink.fly.control import Command
from rotorlink.fly.errors import ConfigError
from rotorlink.fly.mixer import DEFAULT_MIXER, load_mixer


def test_default_mixer_numbers() -> None:
    m = load_mixer()
    assert m.motors == (0, 1)
    assert m.pulses(Command(0.2, -0.1, 0.57, 0.1)) == {0: 1575, 1: 1594, 2: 1550, 3: 1600}
    assert m.pulses(Command(0.0, 0.0, 0.0, 0.0)) == {0: 1000, 1: 1000, 2: 1500, 3: 1500}
    # clamped to the channel ranges
    assert m.pulses(Command(3.0, 3.0, 1.0, -1.0)) == {0: 1950, 1: 2000, 2: 1000, 3: 2000}
    assert m.disarmed() == {0: 1000, 1: 1000, 2: 1500, 3: 1500}


@pytest.mark.parametrize(("text", "message"), [
    ("[[channel]]\nchannel = 9\n", "channel entry 1: channel 9 not in 0..7"),
    ("[[channel]]\nchannel = 0\nkind = \"esc\"\n", "kind must be \"motor\" or \"servo\""),
    ("[[channel]]\nchannel = 0\nkind = \"motor\"\nmin_us = 1000\nmax_us = 2000\n"
     "neutral_us = 1000\nfailsafe_us = 900\ndisarmed_us = 1000\n", "failsafe_us 900 outside"),
    ("[[channel]]\nchannel = 0\nkind = \"motor\"\nmin_us = 1000\nmax_us = 2000\n"
     "neutral_us = 1000\nfailsafe_us = 1000\ndisarmed_us = 1000\ngain_us = { u_yaw = 1 }\n",
     "gain_us.u_yaw: not an input"),
    ("output_rate_hz = 400\n[[channel]]\nchannel = 0\n", "output_rate_hz must be"),
    ("colour = 1\n", "unknown key(s) colour"),
    ("[[channel\n", "not valid TOML"),
])
def test_bad_mixer_files(tmp_path: Path, text: str, message: str) -> None:
    p = tmp_path / "mix.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as ei:
        load_mixer(p)
    assert message in str(ei.value) and str(p) in str(ei.value)


def test_mixer_matches_the_emulators_coaxial_rig() -> None:
    """Roll right needs +delta_lon (L = d T sin delta_lon), nose up needs
    -delta_lat (M = -d T sin delta_lat cos delta_lon), right pedal a faster
    upper rotor (positive reaction torque): check the rig gets exactly that."""
    mix = load_mixer(DEFAULT_MIXER)
    rng = 0.26  # the rig's coaxial.servo_range_rad
    with sim.launch(rig="coaxial", seed=2, speed="real", extra_args=["--no-pty"]) as emu, \
            rotorlink.connect(emu.url) as board:
        for ch in mix.channels:
            board.configure_output(ch.channel, ch.kind.upper(), ch.min_us, ch.max_us,
                                   ch.neutral_us, ch.failsafe_us, ch.disarmed_us)
        emu.wait_board_time(2_000_000)  # the IMU healthy (ARM requires it)
        board.set_outputs(mix.disarmed())
        board.arm()

        def apply(cmd: Command) -> dict:
            t_end = time.monotonic() + 0.3
            while time.monotonic() < t_end:
                board.set_outputs(mix.pulses(cmd))
                time.sleep(0.02)
            return emu.truth()

        tr = apply(Command(u_lat=0.4, u_thr=0.1))
        assert tr["cyclic"] == pytest.approx([0.0, 0.4 * rng], abs=1e-9)
        tr = apply(Command(u_lon=0.4, u_thr=0.1))
        assert tr["cyclic"] == pytest.approx([-0.4 * rng, 0.0], abs=1e-9)
        tr = apply(Command(u_thr=0.2, u_ped=0.5))
        up, lo = tr["rotors"]
        assert up["throttle"] == pytest.approx(0.225, abs=1e-9)
        assert lo["throttle"] == pytest.approx(0.185, abs=1e-9)
        assert up["torque"] > 0 > lo["torque"]
        assert up["torque"] + lo["torque"] > 0  # net yaw moment to the right
        board.disarm()
