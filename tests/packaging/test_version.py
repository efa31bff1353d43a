"""One version: the package's, the firmware's defaults and build, and what
the emulated board reports in HELLO are the same number."""

from __future__ import annotations

import importlib.metadata
import re
from pathlib import Path

import rotorlink
from rotorlink import sim

ROOT = Path(__file__).resolve().parents[2]


def _triple(version: str) -> tuple[int, int, int]:
    major, minor, patch = (int(x) for x in version.split("."))
    return major, minor, patch


def test_package_and_firmware_versions_agree() -> None:
    assert rotorlink.__version__ == rotorlink.FIRMWARE_VERSION
    assert importlib.metadata.version("rotorlink") == rotorlink.__version__
    want = _triple(rotorlink.FIRMWARE_VERSION)
    cfg = (ROOT / "board/core/core_cfg.h").read_text()
    got = tuple(int(re.search(rf"#define CFG_FW_VERSION_{p} (\d+)", cfg).group(1))  # type: ignore[union-attr]
                for p in ("MAJOR", "MINOR", "PATCH"))
    assert got == want, "board/core/core_cfg.h"
    mk = (ROOT / "mk/stm32.mk").read_text()
    got = tuple(int(re.search(rf"^FW_{p}\s*:=\s*(\d+)", mk, re.M).group(1))  # type: ignore[union-attr]
                for p in ("MAJOR", "MINOR", "PATCH"))
    assert got == want, "mk/stm32.mk"


def test_the_emulated_board_reports_it() -> None:
    with sim.launch(rig="still", speed="max") as emu, rotorlink.connect(emu.url) as board:
        assert board.info.firmware == rotorlink.FIRMWARE_VERSION
