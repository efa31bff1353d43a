"""Benchmark of the bench runner on the emulator's stand rig (`make bench-bench`).

Figures, each with its ratio to the peer or goal issue 6 names:
- sampling rate (LOADCELL samples per board second) against the 10 Hz of
  the fastest open-source stands (they sample at 2-10 Hz);
- settle time of the steady-state detector against a fixed dwell long
  enough for the slowest step (what a fixed timer must wait every step);
- abort latency (breach sample -> OUTPUTS at the disarmed value, board time)
  against the goal of one sample period (12.5 ms);
- the 95 % interval half-width of k_T and the fit's error against the
  emulator's truth (goal: within 1 %).
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

from rotorlink import sim
from rotorlink.bench.calibration import calibrate, tare
from rotorlink.bench.errors import RunAborted
from rotorlink.bench.fit import fit_run
from rotorlink.bench.profile import Profile, load_profile, profile_from_dict, shipped_profiles
from rotorlink.bench.runner import run_profile
from rotorlink.board import connect

PEER_HZ = 10.0
GOAL_ABORT_S = 1 / 80
TRUTH_KT = 2.26e-5
G = 9.80665


def main() -> int:
    prof = load_profile(shipped_profiles()["step"])
    d = abort_profile()
    out = Path(tempfile.mkdtemp(prefix="bench-bench-"))
    params = {"rotor.lower.present": 0}
    # the abort latency is the runner's reaction in board time: the board
    # waits for the runner's frames (5 ms lead), however long a loaded host takes
    with sim.launch(rig="stand", seed=1, speed=20, params=params,
                    extra_args=("--pace-lead-ms", "5", "--pace-wait-s", "60",
                                "--no-pty")) as emu:
        board = connect(emu.url, timeout=5.0)
        with board:
            cal = out / "cal.json"
            tare(board, cal, seconds=1.0)
            calibrate(board, 0.2, 0, cal, ready=lambda m: emu.load(0.2 * G, 0.0))
            c = calibrate(board, 0.05, 1, cal, arm_m=0.1,
                          ready=lambda m: emu.load(0.0, 0.05 * G * 0.1))
            emu.load(0.0, 0.0)
            w0 = time.monotonic()
            res = run_profile(board, prof, out / "step.csv", calibration=c, confirm=True)
            wall = time.monotonic() - w0
            lat = []
            for _ in range(3):
                try:
                    run_profile(board, d, out / "abort.csv", calibration=c, confirm=True)
                except RunAborted as exc:
                    lat.append(exc.result.aborted["motors_zero_after_s"])
    board_s = res.summary["board_seconds"]
    rate = res.rows / board_s
    settles = [s["settle_s"] for s in res.settle if s["settled"]]
    fit = fit_run(res.csv_path, plots=False).rotors["upper"]
    half = (fit.k_T.ci95[1] - fit.k_T.ci95[0]) / 2 / fit.k_T.value
    err = fit.k_T.value / TRUTH_KT - 1
    print(f"bench-bench: step profile {board_s:.1f} board s in {wall:.1f} wall s "
          f"({board_s / wall:.1f}x real time)")
    print(f"  sampling {rate:.1f} Hz; ratio to a 10 Hz open-source stand: {rate / PEER_HZ:.1f}")
    print(f"  settle mean {statistics.mean(settles):.3f} s, max {max(settles):.3f} s over "
          f"{len(settles)} steps; ratio to a fixed dwell of the max: "
          f"{statistics.mean(settles) / max(settles):.2f}")
    print(f"  abort latency (breach -> motor at zero) max {max(lat) * 1000:.1f} ms over "
          f"{len(lat)} aborts; ratio to the 12.5 ms goal: {max(lat) / GOAL_ABORT_S:.2f}")
    waits = [b["waited_s"] for b in res.summary["brackets"]]
    print(f"  zero brackets: waited for rest {', '.join(f'{w:.3f}' for w in waits)} s "
          f"(the RPM input's 0.5 s timeout and the {prof.settle.window_s:g} s steady window "
          f"after the stop); ratio of the longest to that floor: "
          f"{max(waits) / (0.5 + prof.settle.window_s):.2f}")
    print(f"  k_T {fit.k_T.value:.5g} (truth {TRUTH_KT:.4g}): error {err * 100:+.4f} %, "
          f"95 % half-width {half * 100:.3f} %; ratio of the error to the 1 % goal: "
          f"{abs(err) / 0.01:.3f}")
    return 0


def abort_profile() -> Profile:
    """The step stand with a thrust limit a ramp crosses."""
    import tomllib

    data = tomllib.loads(shipped_profiles()["step"].read_text(encoding="utf-8"))
    data["limits"]["thrust_n"] = 0.8
    data["segment"] = [{"kind": "ramp", "from": 30, "to": 70, "duration_s": 2.0}]
    return profile_from_dict(data, "abort benchmark")


if __name__ == "__main__":
    sys.exit(main())
