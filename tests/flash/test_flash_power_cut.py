"""Issue 14.7: one flash, persistent. A power cut (the emulator's brown-out)
at chosen points of a real flash: the firmware's image check and the ROM see
the same half-written flash, a half-written image is reported as such and
never armed, the ROM stays reachable and the same command completes the
flash. ``--flash FILE`` keeps the flash across emulator processes."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest
import rotorlink.board as rb
from flash_helpers import hello
from rotorlink.errors import CommandRefused, RotorlinkError
from rotorlink.flash.flasher import blocks_for, flash_image, write_order
from rotorlink.flash.image import load_image
from rotorlink.info import board_report
from rotorlink.sim.client import EmulatorProcess, launch
from rotorlink.sim.image import FLASH_SIZE, default_image

PY = sys.executable
ROTORLINK = str(Path(sys.executable).with_name("rotorlink"))


class PowerCut(Exception):
    """Raised by the progress callback right after the brown-out: the flasher
    stops there, as a host on the same supply would."""


class Cutter:
    """A flash_image progress callback that cuts the board's power once the
    flash reaches ``point``: "erase" (erase ACKed, nothing written), or
    ("write", n): the n-th block ACKed (the flash holds blocks 1..n)."""

    def __init__(self, emu: EmulatorProcess, point: str | tuple[str, int]) -> None:
        self.emu = emu
        self.point = point
        self.blocks = 0

    def __call__(self, phase: str, done: int, total: int) -> None:
        if phase == "write":
            self.blocks += 1
        hit = (self.point == "erase" and phase == "erase" and done == total) or (
            isinstance(self.point, tuple) and phase == "write" and self.blocks == self.point[1]
        )
        if hit:
            self.emu.fault("brownout")
            raise PowerCut(self.point)


def cut_flash(emu: EmulatorProcess, elf: Path, point: str | tuple[str, int]) -> None:
    with pytest.raises(PowerCut):
        flash_image(elf, emu.url, progress=Cutter(emu, point))
    assert emu.stats()["brownouts"] == 1


def assert_refuses_to_arm(url: str) -> None:
    with rb.connect(url) as board:
        assert board.info is not None and board.info.image_state == "INVALID"
        board.configure_arming([])  # only the image rule is left to refuse
        board.set_outputs({0: 1000})
        with pytest.raises(CommandRefused) as refused:
            board.arm()
        assert refused.value.detail_name == "IMAGE_INVALID"


def n_blocks(elf: Path) -> int:
    return len(blocks_for(load_image(elf)))


@pytest.mark.parametrize("where", ["mid-write", "before-last-block"])
def test_power_cut_during_write_is_reported_and_reflash_completes(
    emu: EmulatorProcess, firmware, where: str
) -> None:
    before = hello(emu.url)
    assert before.image_state == "VALID"
    elf = firmware(version=(9, 1, 0), fill=40_000)  # 160 blocks over sectors 0-2
    n = n_blocks(elf)
    cut_flash(emu, elf, ("write", n // 2 if where == "mid-write" else n - 1))
    # the firmware boots from the flash the ROM was writing: vectors and header
    # are there, the CRC over the whole length is not; before issue 14.7 it
    # still saw the old image (VALID, the previous version)
    truth = emu.truth()
    assert truth["mode"] == "firmware" and truth["reset_cause"] == 3  # BROWNOUT
    info = hello(emu.url)
    assert info.image_state == "INVALID"
    assert info.reset_cause == "BROWNOUT"
    assert_refuses_to_arm(emu.url)
    with rb.connect(emu.url) as board:
        assert board_report(board)["image_state"] == "INVALID"  # what `rotorlink info` prints
    # the ROM is reachable (REBOOT from the firmware that refuses to arm) and
    # the same command completes the flash
    result = flash_image(elf, emu.url)
    assert result.entered in ("reboot", "reboot-unacked")
    assert result.board is not None and result.board.fw_version == (9, 1, 0)
    assert result.board.image_state == "VALID"
    assert emu.stats()["bootloader_entries"] == 2


def written_blocks(elf: Path, n: int) -> list[int]:
    """Addresses of the first ``n`` blocks in the order the flasher writes them."""
    img = load_image(elf)
    return [b.address for b in write_order(img, blocks_for(img))[:n]]


@pytest.mark.parametrize("n", [1, 2, 3, 40])
def test_a_cut_after_any_block_never_leaves_an_image_that_may_arm(
    emu: EmulatorProcess, firmware, n: int
) -> None:
    """Cut after the n-th block written: the header's block goes first, so
    the board either has no vector table yet (nothing starts: the ROM) or
    has a header whose CRC fails (INVALID, arming refused); never an erased
    header over a started image, which the firmware would take for an
    unstamped build (UNCHECKED, allowed to arm)."""
    elf = firmware(version=(9, 6, 0), fill=12_000)
    assert written_blocks(elf, 2) == [0x0800_0200, 0x0800_0000]
    cut_flash(emu, elf, ("write", n))
    if n == 1:  # the header only: vectors still erased
        assert emu.stats()["empty_flash_boots"] == 1
        assert emu.truth()["mode"] == "bootloader"
    else:
        assert_refuses_to_arm(emu.url)
    result = flash_image(elf, emu.url)
    assert result.board is not None and result.board.image_state == "VALID"
    assert result.board.fw_version == (9, 6, 0)


def test_power_cut_after_erase_comes_up_in_the_rom(emu: EmulatorProcess, firmware) -> None:
    """Erased sector 0 has no vector table: nothing starts (the F405 would
    lock up until BOOT0 is held high; the emulator comes up in its ROM)."""
    elf = firmware(version=(9, 2, 0), fill=20_000)
    cut_flash(emu, elf, "erase")
    stats = emu.stats()
    assert stats["empty_flash_boots"] == 1
    assert emu.truth()["mode"] == "bootloader"
    with pytest.raises(RotorlinkError):
        rb.connect(emu.url, timeout=0.3)  # no firmware answers: none was started
    result = flash_image(elf, emu.url)
    assert result.entered == "fresh"  # a ROM after a reset waits for its autobaud
    assert result.board is not None and result.board.fw_version == (9, 2, 0)
    assert result.board.image_state == "VALID"
    assert result.board.reset_cause == "BOOTLOADER_RETURN"


def test_power_cut_while_the_rom_waits_starts_a_fresh_rom_session(
    emu: EmulatorProcess, firmware
) -> None:
    """A brown-out while the ROM sits at its prompt, image intact: the board
    boots the image; the next entry into the ROM is a new session (autobaud)."""
    elf = firmware(version=(9, 3, 0), fill=3000)
    flash_image(elf, emu.url, go=False)  # written and verified, no GO: the ROM waits
    assert emu.truth()["mode"] == "bootloader"
    emu.fault("brownout")
    info = hello(emu.url)
    assert info.fw_version == (9, 3, 0) and info.image_state == "VALID"
    assert info.reset_cause == "BROWNOUT"
    result = flash_image(firmware(version=(9, 3, 1), fill=3000), emu.url)
    assert result.entered == "reboot"  # synced freshly: no leftover state of the old session
    assert result.board is not None and result.board.fw_version == (9, 3, 1)


# ---------------------------------------------------------------- --flash FILE


def test_flash_file_keeps_the_flash_across_emulator_processes(
    firmware, tmp_path: Path
) -> None:
    store = tmp_path / "board.flash"
    elf = firmware(version=(9, 4, 0), fill=12_000)
    img = load_image(elf)
    with launch(rig="still", speed="real", extra_args=["--flash", str(store)]) as first:
        assert store.stat().st_size == FLASH_SIZE  # created from the default image
        assert store.read_bytes()[: len(default_image())] == default_image()
        result = flash_image(elf, first.url)
        assert result.board is not None and result.board.fw_version == (9, 4, 0)
    data = store.read_bytes()
    assert data[: img.span] == img.contiguous()
    with launch(rig="still", speed="real", extra_args=["--flash", str(store)]) as second:
        info = hello(second.url)
        assert info.fw_version == (9, 4, 0) and info.image_state == "VALID"
        assert info.build_id == result.board.build_id
        assert info.reset_cause == "POWER_ON"


def test_flash_file_after_a_killed_emulator_holds_the_half_written_image(
    firmware, tmp_path: Path
) -> None:
    """Power cut mid-write, then the emulator process itself is killed: the
    next process starts from the half-written flash, reports it INVALID,
    refuses to arm, and the re-flash completes and reaches the file."""
    store = tmp_path / "board.flash"
    elf = firmware(version=(9, 5, 0), fill=30_000)
    img = load_image(elf)
    first = launch(rig="still", speed="real", extra_args=["--flash", str(store)])
    try:
        cut_flash(first, elf, ("write", n_blocks(elf) // 2))
    finally:
        first.proc.send_signal(signal.SIGKILL)
        first.stop()
    half = store.read_bytes()
    assert half[: img.span] != img.contiguous()
    assert half[:256] == img.contiguous()[:256]  # the first block made it
    with launch(rig="still", speed="real", extra_args=["--flash", str(store)]) as second:
        assert hello(second.url).image_state == "INVALID"
        assert_refuses_to_arm(second.url)
        info_cli = subprocess.run(
            [ROTORLINK, "info", second.url], capture_output=True, text=True, timeout=60,
            check=False,
        )
        assert info_cli.returncode == 0, info_cli.stderr
        assert "image INVALID" in info_cli.stdout
        result = flash_image(elf, second.url)
        assert result.board is not None and result.board.image_state == "VALID"
    assert store.read_bytes()[: img.span] == img.contiguous()


def test_flash_file_bad_input_is_a_clear_error(tmp_path: Path) -> None:
    short = tmp_path / "short.flash"
    short.write_bytes(b"\xff" * 1000)
    run = subprocess.run(
        [PY, "-m", "rotorlink.sim", "--no-build", "--flash", str(short), "--duration", "0.1"],
        capture_output=True, text=True, timeout=60, check=False,
    )
    assert run.returncode == 1
    assert f"--flash {short}: 1000 bytes, but a flash file holds exactly 1048576" in run.stderr
    assert "Traceback" not in run.stderr
    full = tmp_path / "full.flash"
    full.write_bytes(b"\xff" * FLASH_SIZE)
    image = tmp_path / "fw.bin"
    image.write_bytes(default_image())
    run = subprocess.run(
        [PY, "-m", "rotorlink.sim", "--no-build", "--flash", str(full), "--image", str(image),
         "--duration", "0.1"],
        capture_output=True, text=True, timeout=60, check=False,
    )
    assert run.returncode == 1
    assert "already holds a flash: --image would replace it" in run.stderr
    assert "Traceback" not in run.stderr
    missing_dir = tmp_path / "no" / "such" / "dir" / "x.flash"
    run = subprocess.run(
        [PY, "-m", "rotorlink.sim", "--no-build", "--flash", str(missing_dir), "--duration",
         "0.1"],
        capture_output=True, text=True, timeout=60, check=False,
    )
    assert run.returncode == 1
    assert "cannot create the flash file" in run.stderr
