"""What the emulated board starts from a flash left half-written by a tool
that writes in address order (stm32flash), and from an unstamped build.

The image header sits at 0x200, between the vector table and the code. A
cut after the vector blocks but before the header's block leaves vectors
whose reset handler points at erased flash: a real F405 faults on the first
fetch and locks up (PM0214 2.4.1), so no firmware runs that could take the
erased header for an unstamped build and allow arming. The emulator comes up
in its ROM bootloader instead (the user holding BOOT0). A complete image
whose header area is erased (a build made without our header) does start,
as UNCHECKED."""

from __future__ import annotations

from pathlib import Path

import rotorlink.board as rb
from rotorlink.flash.image import load_image
from rotorlink.sim.client import launch
from rotorlink.sim.image import FLASH_SIZE

HEADER_OFFSET = 0x200


def flash_file(tmp_path: Path, content: bytes) -> Path:
    path = tmp_path / "flash.bin"
    path.write_bytes(content + b"\xff" * (FLASH_SIZE - len(content)))
    return path


def test_vectors_without_code_start_nothing(firmware, tmp_path: Path) -> None:
    img = load_image(firmware(version=(7, 1, 0), fill=4000)).contiguous()
    assert img[HEADER_OFFSET:HEADER_OFFSET + 4] == b"RLIM"
    # stm32flash's first two 256-byte blocks: the vector table, nothing after
    cut = img[:HEADER_OFFSET]
    assert cut[:4] != b"\xff" * 4 and cut[4:8] != b"\xff" * 4  # SP and reset vector set
    with launch(rig="still", extra_args=["--flash", str(flash_file(tmp_path, cut))]) as emu:
        assert emu.truth()["mode"] == "bootloader"
        assert emu.stats()["empty_flash_boots"] == 1


def test_an_unstamped_complete_image_starts_unchecked(firmware, tmp_path: Path) -> None:
    img = bytearray(load_image(firmware(version=(7, 2, 0), fill=4000)).contiguous())
    img[HEADER_OFFSET:HEADER_OFFSET + 32] = b"\xff" * 32  # the header area left erased
    with launch(rig="still", extra_args=["--flash", str(flash_file(tmp_path, bytes(img)))]) as emu:
        assert emu.truth()["mode"] == "firmware"
        assert emu.stats()["empty_flash_boots"] == 0
        with rb.connect(emu.url) as board:
            assert board.info is not None and board.info.image_state == "UNCHECKED"
