"""`rotorlink.bench`: thrust/torque stand tests over a `rotorlink.Board`.

The documented sequence (what `python -m rotorlink.demo` uses)::

    from rotorlink.bench import load_profile, load_calibration, run_profile, fit_run
    profile = load_profile("step.toml")                   # validated before anything moves
    with rotorlink.connect(url) as board:
        tare(board, "cal.json"); calibrate(board, 0.5, 0, "cal.json", ready=...)
        result = run_profile(board, profile, "run.csv",
                             calibration=load_calibration("cal.json"), confirm=True)
    fit = fit_run(result.csv_path, temperature_c=20, pressure_pa=101325)
    print(format_fit(fit))

`run_demo()` does all of it on the emulator's stand rig. Modules:
`profile` (TOML profiles and shortcuts), `calibration` (tare, known-mass
calibration, the calibration file), `runner` (the run), `record` (CSV and
summary), `fit` (coefficients, intervals, plots, emulator parameters),
`progress`, `cli` (`rotorlink bench ...`), `errors`.
Imports are lazy: `import rotorlink.bench` loads nothing heavy.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "calibrate",
    "fit_run",
    "format_fit",
    "load_calibration",
    "load_profile",
    "run_demo",
    "run_profile",
    "tare",
]

_WHERE = {
    "calibrate": "calibration",
    "tare": "calibration",
    "load_calibration": "calibration",
    "fit_run": "fit",
    "format_fit": "fit",
    "load_profile": "profile",
    "run_profile": "runner",
    "run_demo": "demo",
}


def __getattr__(name: str) -> Any:
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f"module 'rotorlink.bench' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(f"rotorlink.bench.{mod}"), name)
