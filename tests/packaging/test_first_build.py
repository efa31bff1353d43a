"""In a checkout the emulator library is built by make on first use, with a
progress line; later uses are silent. Run on a copy of the sources (the
shared build/ folder is never removed)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_first_build_says_so_then_is_silent(tmp_path: Path) -> None:
    tree = tmp_path / "checkout"
    tree.mkdir()
    shutil.copy(ROOT / "Makefile", tree)
    for d in ("mk", "board", "sim", "hardware", "protocol", "tools"):
        shutil.copytree(ROOT / d, tree / d, symlinks=True,
                        ignore=shutil.ignore_patterns("__pycache__", "_lib"))
    code = ("import importlib.util, sys\n"
            "spec = importlib.util.spec_from_file_location('checkout_lib', sys.argv[1])\n"
            "lib = importlib.util.module_from_spec(spec); spec.loader.exec_module(lib)\n"
            "assert lib.CHECKOUT, lib.ROOT\n"
            "print(lib.build())\n")
    first = subprocess.run([sys.executable, "-c", code, str(tree / "sim" / "lib.py")],
                           capture_output=True, text=True, timeout=600, check=False)
    assert first.returncode == 0, first.stderr
    built = tree / "build" / "sim" / "librotorlink_sim.so"
    assert first.stdout.strip() == str(built) and built.is_file()
    lines = first.stderr.strip().splitlines()
    assert len(lines) == 1, first.stderr
    assert lines[0].startswith("rotorlink: building the emulator library "
                               "build/sim/librotorlink_sim.so (first use, make sim-lib) ... done (")
    again = subprocess.run([sys.executable, "-c", code, str(tree / "sim" / "lib.py")],
                           capture_output=True, text=True, timeout=600, check=False)
    assert again.returncode == 0 and again.stderr == "", again.stderr
