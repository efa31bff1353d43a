"""Helpers of the bench-runner tests: the emulator's `stand` rig as a real
subprocess (`sim.launch`), a Board session on its TCP link, calibrated load
cells, and profiles built from dicts.

The emulator runs at 20x real time with the host pacing its clock
(`--pace-lead-ms 5`: board time runs at most 5 ms ahead of the host's last
frame), so a 10 s profile takes about a second and the runner's reaction
time in board time stays under one 12.5 ms sample period. The pacing holds
through a host that is silent for up to a minute (`--pace-wait-s 60`: a
loaded machine may stop the test process for a second), so the board's
default 300 ms failsafe only ever sees board time the host took part in."""

from __future__ import annotations

import contextlib
import copy
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rotorlink import sim
from rotorlink.bench.calibration import G0, Calibration, calibrate, tare
from rotorlink.bench.profile import Profile, profile_from_dict
from rotorlink.board import Board, connect

SPEED = 20
LEAD = ("--pace-lead-ms", "5", "--pace-wait-s", "60", "--no-pty")
THRUST_SCALE = 42000.0  # counts per N of the emulated thrust cell (set below)
TORQUE_SCALE = 1.0e6  # counts per N*m
ONE_ROTOR = {"rotor.lower.present": 0, "loadcell.thrust.scale": THRUST_SCALE,
             "loadcell.torque.scale": TORQUE_SCALE}
TRUTH = {"upper": {"k_T": 2.26e-5, "k_Q": 9.97e-7, "spin": 1, "k_T_pitch": 0.5},
         "lower": {"k_T": 3.15e-5, "k_Q": 8.97e-7, "spin": -1, "k_T_pitch": 0.5}}
"""The stand rig's default rotors (sim/engine/params.h, sim/README.md)."""

BASE: dict[str, Any] = {
    "name": "test",
    "stand": {"name": "emulated stand", "pwm_rate_hz": 333, "rotor": [
        {"name": "upper", "esc_channel": 0, "pitch_channel": 2, "rpm_channel": 0,
         "pulses_per_rev": 2, "prop_diameter_m": 0.34}]},
    "limits": {"thrust_n": 8.0, "torque_nm": 0.4, "current_a": 20.0, "power_w": 200.0,
               "rpm": 6000.0, "voltage_sag_v": 1.5, "max_throttle_pct": 80.0},
    "settle": {"window_s": 0.2, "timeout_s": 2.0},
    "run": {"zero_s": 0.3},  # the board's failsafe: the default 300 ms
    "segment": [{"kind": "step", "levels": [30, 40, 50, 60], "sample_s": 0.5}],
}
LOWER = {"name": "lower", "esc_channel": 1, "pitch_channel": 3, "rpm_channel": 1,
         "pulses_per_rev": 2, "prop_diameter_m": 0.34}


def stand_toml(name: str = "emulated stand", max_throttle_pct: float = 80.0,
               prop_diameter_m: float | None = None, settle_and_run: bool = True) -> str:
    """BASE's one-rotor stand as the TOML text a user writes: [stand] with the
    rotor `upper` (ESC 0, pitch servo 2, RPM input 0), [limits] and, for a
    `--stand` file, BASE's [settle] window and [run] zero time. Lines keep
    their order and count: test_profile's errors name line numbers ([stand]
    is line 1 of this text, `esc_channel` line 5, [limits] line 8 without a
    diameter)."""
    diameter = "" if prop_diameter_m is None else f"prop_diameter_m = {prop_diameter_m}\n"
    text = (f'[stand]\nname = "{name}"\n[[stand.rotor]]\nname = "upper"\n'
            "esc_channel = 0\npitch_channel = 2\nrpm_channel = 0\n" + diameter
            + "[limits]\nthrust_n = 8.0\ntorque_nm = 0.4\ncurrent_a = 20.0\npower_w = 200.0\n"
            f"rpm = 6000.0\nvoltage_sag_v = 1.5\nmax_throttle_pct = {max_throttle_pct}\n")
    if settle_and_run:
        text += "[settle]\nwindow_s = 0.2\n[run]\nzero_s = 0.3\n"
    return text


def make_profile(segments: list[dict[str, Any]] | None = None, coaxial: bool = False,
                 **tables: dict[str, Any]) -> Profile:
    d = copy.deepcopy(BASE)
    if segments is not None:
        d["segment"] = segments
    if coaxial:
        d["stand"]["rotor"].append(dict(LOWER))
    for k, v in tables.items():
        d[k] = {**d.get(k, {}), **v}
    return profile_from_dict(d, "test profile")


def connect_to(emu: sim.EmulatorProcess) -> Board:
    """A session on the emulator (one attempt: the handshake discards what
    the board queued before it, and its deadlines count only link time)."""
    return connect(emu.url, timeout=5.0)


@contextlib.contextmanager
def stand(seed: int = 1, coaxial: bool = False, faults: tuple[str, ...] = (),
          params: dict[str, Any] | None = None,
          pace_lead_ms: float = 5.0) -> Iterator[tuple[sim.EmulatorProcess, Board]]:
    """`pace_lead_ms`: a link with latency L needs more than 2 L, or a reply
    (delayed L) would wait for a host frame that waits for the reply."""
    p = dict(ONE_ROTOR)
    if coaxial:
        del p["rotor.lower.present"]
    p.update(params or {})
    with sim.launch(rig="stand", seed=seed, speed=SPEED, params=p, faults=faults,
                    extra_args=(*LEAD, "--pace-lead-ms", f"{pace_lead_ms:g}")) as emu:
        board = connect_to(emu)
        try:
            yield emu, board
        except BaseException:
            # what the emulator's pacing saw, next to the failure (pytest shows it)
            with contextlib.suppress(Exception):
                print(f"emulator stats at the failure: {json.dumps(emu.stats())}\n"
                      f"host: unread {board.transport.in_waiting()}, {board.counters}",
                      file=sys.stderr)
            raise
        finally:
            board.close()


def calibrate_with_masses(emu: sim.EmulatorProcess, board: Board, path: Path) -> Calibration:
    """Tare, then a 0.2 kg mass on the thrust cell and 0.05 kg on a 0.1 m
    torque arm, hung on the emulated cells with the emulator's `load`."""
    tare(board, path, seconds=0.5)
    calibrate(board, 0.2, 0, path, seconds=0.5, ready=lambda msg: emu.load(0.2 * G0, 0.0))
    cal = calibrate(board, 0.05, 1, path, arm_m=0.1, seconds=0.5,
                    ready=lambda msg: emu.load(0.0, 0.05 * G0 * 0.1))
    emu.load(0.0, 0.0)
    return cal
