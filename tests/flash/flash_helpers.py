"""Helpers shared by the flasher's tests: real ARM images from the cross
compiler (tests/flash/fw_fixture.c) and objcopy conversions."""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
CC = "arm-none-eabi-gcc"
OBJCOPY = "arm-none-eabi-objcopy"

Builder = Callable[..., Path]


def _need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        pytest.fail(f"{tool} is not installed (tools/bootstrap.sh installs gcc-arm-none-eabi)")
    return path


def build_elf(out_dir: Path, name: str, fill: int = 1024, board_id: int = 0x0405) -> Path:
    """Compile and link tests/flash/fw_fixture.c for the STM32F405 (unstamped)."""
    elf = out_dir / f"{name}.elf"
    subprocess.run(
        [
            _need(CC),
            "-mcpu=cortex-m4",
            "-mthumb",
            "-Os",
            "-nostdlib",
            "-ffreestanding",
            f"-DFW_FILL={fill}",
            f"-DFW_BOARD_ID={board_id}",
            "-T",
            str(HERE / "fw_fixture.ld"),
            str(HERE / "fw_fixture.c"),
            "-o",
            str(elf),
        ],
        check=True,
        capture_output=True,
    )
    return elf


def objcopy(elf: Path, fmt: str) -> Path:
    """``.bin`` (gaps as 0xFF) or ``.hex`` from an ELF, with the real objcopy."""
    out = elf.with_suffix("." + fmt)
    args = ["-O", "binary", "--gap-fill", "0xff"] if fmt == "bin" else ["-O", "ihex"]
    subprocess.run([_need(OBJCOPY), *args, str(elf), str(out)], check=True, capture_output=True)
    return out


