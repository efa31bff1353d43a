"""The bench demo: a step test on the emulated thrust stand, then the fit.

    from rotorlink.bench.demo import run_demo
    summary = run_demo(out_dir="bench-demo")      # prints as it goes; returns the figures

It starts the emulator's `stand` rig (one rotor, `sim.launch`), tares the
load cells, calibrates them with known masses hung on the emulated cells
(0.2 kg on the thrust cell, 0.05 kg on a 0.1 m torque arm), runs the shipped
`step` profile (25 % to 50 % in 5 % steps), fits it and compares the fit
with the emulator's true coefficients.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rich.console import Console

from rotorlink.bench.calibration import G0, calibrate, tare
from rotorlink.bench.fit import fit_run, format_fit
from rotorlink.bench.profile import load_profile, shipped_profiles
from rotorlink.bench.runner import run_profile

TRUTH = {"k_T": 2.26e-5, "k_Q": 9.97e-7}
"""The stand rig's default upper rotor (sim/README.md)."""
DEMO_ARGS: tuple[str, ...] = ("--no-pty",)


def run_demo(out_dir: str | Path = "bench-demo", seed: int = 1, speed: str | float = 20,
             console: Console | None = None, profile: str | Path | None = None) -> dict[str, Any]:
    """Step test on the emulator and its fit; returns the coefficients and paths."""
    from rotorlink import sim
    from rotorlink.board import connect

    console = console or Console()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    prof = load_profile(profile or shipped_profiles()["step"])
    params = {"rotor.lower.present": 0}
    cal_path = out / "calibration.json"
    with sim.launch(rig="stand", seed=seed, speed=speed, params=params,
                    extra_args=DEMO_ARGS) as emu:
        console.print(f"emulated thrust stand on {emu.url}")
        with connect(emu.url, timeout=5.0) as board:
            tare(board, cal_path, seconds=1.0)
            calibrate(board, 0.2, 0, cal_path, ready=lambda msg: emu.load(0.2 * G0, 0.0))
            cal = calibrate(board, 0.05, 1, cal_path, arm_m=0.1,
                            ready=lambda msg: emu.load(0.0, 0.05 * G0 * 0.1))
            emu.load(0.0, 0.0)
            for ch, c in sorted(cal.cells.items()):
                console.print(f"load cell {ch} ({c.quantity}): {c.scale:.5g} {c.unit}/count, "
                              f"residual {c.residual:.2g} {c.unit}")
            console.print(f"running {prof.name} ({prof.source})")
            result = run_profile(board, prof, out / "step.csv", calibration=cal, confirm=True)
    fit = fit_run(result.csv_path)
    console.print(format_fit(fit))
    rf = fit.rotors[prof.stand.rotors[0].name]
    err_t = rf.k_T.value / TRUTH["k_T"] - 1
    err_q = rf.k_Q.value / TRUTH["k_Q"] - 1
    console.print(f"emulator truth: k_T {TRUTH['k_T']:.4g}, k_Q {TRUTH['k_Q']:.4g} -> fit off by "
                  f"{err_t * 100:+.3f} % and {err_q * 100:+.3f} %")
    console.print(f"CSV {result.csv_path}\nsummary {result.summary_path}\nfit {fit.json_path}\n"
                  f"emulator parameters {fit.params_path}")
    for p in fit.plots:
        console.print(f"plot {p}")
    return {"k_T": rf.k_T.value, "k_T_ci95": rf.k_T.ci95, "k_Q": rf.k_Q.value,
            "k_Q_ci95": rf.k_Q.ci95, "csv": result.csv_path, "summary": result.summary_path,
            "fit": fit.json_path, "params": fit.params_path, "plots": fit.plots,
            "settle": result.settle}
