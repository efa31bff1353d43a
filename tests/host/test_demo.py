"""`python -m rotorlink.demo` (what `make demo` runs), end to end."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path


def test_demo_fits_the_emulated_rotor(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    r = subprocess.run(
        [sys.executable, "-m", "rotorlink.demo", "--out", str(out)],
        capture_output=True, text=True, timeout=240,
    )
    assert r.returncode == 0, r.stderr
    m = re.search(r"k_T = ([0-9.e+-]+) N s\^2 \(95 % CI ([0-9.e+-]+) \.\. ([0-9.e+-]+)\)", r.stdout)
    assert m, r.stdout
    k_t, lo, hi = (float(g) for g in m.groups())
    assert lo <= k_t <= hi
    assert abs(k_t / 2.26e-5 - 1) < 0.02  # the stand rig's default upper rotor
    assert re.search(r"k_Q = [0-9.e+-]+ N m s\^2", r.stdout)
    for name in ("step.csv", "step.json", "step.fit.json"):
        assert (out / name).stat().st_size > 0
    assert list(out.glob("*.png"))
