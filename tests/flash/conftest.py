"""Fixtures for the flasher's tests: real ARM images from the cross compiler,
the ROM bootloader model served on a real pty, and the emulator."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from flash_helpers import Builder, build_elf
from rotorlink.flash.image import stamp_file
from rotorlink.sim.bootloader_server import PtyBootloader
from rotorlink.sim.client import EmulatorProcess, launch


@pytest.fixture(scope="session")
def firmware(tmp_path_factory: pytest.TempPathFactory) -> Builder:
    """firmware(version=(1, 2, 3), fill=1024, board_id=0x0405, build_id=None,
    stamp=True) -> path of a stamped ELF (cached per arguments)."""
    cache: dict[tuple[object, ...], Path] = {}

    def make(
        version: tuple[int, int, int] = (1, 0, 0),
        fill: int = 1024,
        board_id: int = 0x0405,
        build_id: int | None = None,
        stamp: bool = True,
    ) -> Path:
        key = (version, fill, board_id, build_id, stamp)
        if key not in cache:
            out = tmp_path_factory.mktemp("fw")
            elf = build_elf(out, "fw", fill=fill, board_id=board_id)
            if stamp:
                stamp_file(elf, version=version, build_id=build_id)
            cache[key] = elf
        return cache[key]

    return make


@pytest.fixture
def rom() -> Iterator[PtyBootloader]:
    """The ROM bootloader model on a fresh pty, unpaced; ``rom.pty`` is the path."""
    server = PtyBootloader().start()
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture
def emu() -> Iterator[EmulatorProcess]:
    """The emulator's `still` rig in real time, a fresh one for every test."""
    with launch(rig="still", speed="real") as e:
        yield e
