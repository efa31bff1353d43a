"""End to end with the emulator: REBOOT to bootloader over the protocol, flash
a stamped image through the emulator's ROM bootloader model, GO, and the
board then boots it and reports its version; interrupted flashes recover."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import rotorlink.board as rb
from flash_helpers import CutAt, OnlyFirst, RebootLine, SlowProxy, double_flip, hello
from rotorlink.errors import RotorlinkError
from rotorlink.flash import BoardArmedError, NoSyncError, PostFlashError, VerifyError
from rotorlink.flash.flasher import flash_image
from rotorlink.flash.image import check_image, load_image
from rotorlink.sim.client import EmulatorProcess

PY = sys.executable
ROTORLINK = str(Path(sys.executable).with_name("rotorlink"))


@pytest.mark.parametrize("link", ["tcp", "pty"])
def test_reboot_flash_go_reports_new_version(emu: EmulatorProcess, firmware, link: str) -> None:
    url = emu.url if link == "tcp" else emu.pty
    assert url is not None
    before = hello(emu.url)
    assert before.fw_version != (2, 3, 4)
    elf = firmware(version=(2, 3, 4), fill=30000, build_id=0x2345ABCD)
    header = check_image(load_image(elf))
    result = flash_image(elf, url)
    assert result.entered == "reboot"
    assert result.sectors == (0, 1)
    info = result.board
    assert info is not None
    assert info.fw_version == (2, 3, 4) and info.build_id == 0x2345ABCD == header.build_id
    assert info.image_state == "VALID"
    assert info.reset_cause == "BOOTLOADER_RETURN"
    after = hello(emu.url)  # an independent session sees the same
    assert after.fw_version == (2, 3, 4) and after.build_id == 0x2345ABCD
    stats = emu.stats()
    assert stats["bootloader_entries"] == 1 and stats["boots"] == 2
    info_cli = subprocess.run(
        [ROTORLINK, "info", emu.url], capture_output=True, text=True, timeout=60, check=False
    )
    assert info_cli.returncode == 0, info_cli.stderr
    assert "2.3.4" in info_cli.stdout and "2345abcd" in info_cli.stdout.lower()


def test_reflash_twice_and_downgrade(emu: EmulatorProcess, firmware) -> None:
    for version in ((3, 0, 0), (1, 9, 9)):
        result = flash_image(firmware(version=version, fill=5000), emu.url)
        assert result.board is not None and result.board.fw_version == version
    assert emu.stats()["bootloader_entries"] == 2


def test_armed_board_refuses_reboot(emu: EmulatorProcess, firmware) -> None:
    assert emu.pty is not None
    board = rb.connect(emu.url)
    stop = threading.Event()

    def keep_link() -> None:  # a host keeps the armed board fed, as a bench run does
        while not stop.is_set():
            board.set_outputs({0: 1000})
            time.sleep(0.02)

    feeder = threading.Thread(target=keep_link, daemon=True)
    try:
        board.configure_arming([])  # the rule under test is "armed", not sensor health
        board.set_outputs({0: 1000})
        board.arm()
        feeder.start()
        with pytest.raises(BoardArmedError, match="armed and refuses REBOOT to bootloader"):
            flash_image(firmware(version=(4, 0, 0), fill=2000), emu.pty)
        assert emu.stats()["bootloader_entries"] == 0
        assert emu.truth()["mode"] == "firmware"
    finally:
        stop.set()
        if feeder.is_alive():
            feeder.join(2)
        board.close()
    # disarmed (close disarms), the same command goes through
    result = flash_image(firmware(version=(4, 0, 0), fill=2000), emu.url)
    assert result.board is not None and result.board.fw_version == (4, 0, 0)


def test_killed_flash_leaves_bootloader_and_rerun_completes(
    emu: EmulatorProcess, firmware
) -> None:
    elf = firmware(version=(5, 0, 1), fill=60_000)
    # about a 230400-baud line, host to board, killed (and cut) at 20000 bytes
    cut = CutAt(20_000)
    line = SlowProxy(emu.url, rate=20_000, fault=cut)
    try:
        cmd = [PY, "-m", "rotorlink.flash", str(elf), line.url, "-q"]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        cut.action = lambda: proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=300)
        assert cut.cut.is_set(), proc.communicate()
        assert proc.returncode == -signal.SIGKILL
    finally:
        line.close()
    assert emu.truth()["mode"] == "bootloader"  # no GO: the board waits in its ROM
    with pytest.raises(RotorlinkError):
        rb.connect(emu.url, timeout=0.3)  # and the firmware is not running
    # the same command, the cable plugged straight in this time
    rerun = subprocess.run(
        [*cmd[:-2], emu.url, "-q"], capture_output=True, text=True, timeout=300, check=False
    )
    assert rerun.returncode == 0, rerun.stderr
    assert "bootloader synced" in rerun.stdout or "bootloader recovered" in rerun.stdout
    assert "board runs 5.0.1 (image VALID)" in rerun.stdout
    info = hello(emu.url)
    assert info.fw_version == (5, 0, 1) and info.reset_cause == "BOOTLOADER_RETURN"


def test_boot_crc_verification(emu: EmulatorProcess, firmware) -> None:
    elf = firmware(version=(7, 0, 0), fill=20000)
    result = flash_image(elf, emu.url, verify="boot-crc")
    assert result.verify == "boot-crc"
    assert result.board is not None and result.board.image_state == "VALID"
    assert result.board.fw_version == (7, 0, 0)
    assert result.verify_s > 0


def test_corruption_the_checksum_misses_is_caught(emu: EmulatorProcess, firmware) -> None:
    """Two flipped bits in one block pass AN3155's XOR checksum; both verify
    modes catch them, and the board stays recoverable."""
    elf = firmware(version=(7, 1, 0), fill=20000)
    line = SlowProxy(emu.url, fault=OnlyFirst(double_flip))
    try:
        with pytest.raises(PostFlashError, match="own CRC check of the image failed"):
            flash_image(elf, line.url, verify="boot-crc")
    finally:
        line.close()
    assert hello(emu.url).image_state == "INVALID"  # it booted the bad image, and says so
    line = SlowProxy(emu.url, fault=OnlyFirst(double_flip))
    try:
        # readback: the first block written is the header's (0x200), its byte 9
        # (frame byte 10 = N + 9)
        with pytest.raises(VerifyError, match=r"verify failed at 0x08000209"):
            flash_image(elf, line.url)
    finally:
        line.close()
    result = flash_image(elf, emu.url)  # a clean line: the same command completes
    assert result.board is not None and result.board.image_state == "VALID"
    assert result.board.fw_version == (7, 1, 0)


def test_enter_modes_against_running_firmware(emu: EmulatorProcess, firmware) -> None:
    elf = firmware(version=(8, 0, 0), fill=4000)
    with pytest.raises(NoSyncError, match=r"not a ROM bootloader's answer \(is the firmware"):
        flash_image(elf, emu.url, enter="bootloader", timeout=0.3)  # telemetry is no ROM
    assert hello(emu.url).fw_version != (8, 0, 0)  # untouched, still running
    result = flash_image(elf, emu.url, enter="reboot", go=False)
    assert result.entered == "reboot" and result.board is None
    assert emu.truth()["mode"] == "bootloader"  # written, not started
    done = flash_image(elf, emu.url, enter="bootloader")
    assert done.entered == "synced"
    assert done.board is not None and done.board.fw_version == (8, 0, 0)


@pytest.mark.parametrize("stray", [b"", b"\x7f"], ids=["fresh-rom", "synced-rom"])
def test_lost_reboot_ack_still_flashes_on_the_first_try(
    emu: EmulatorProcess, firmware, stray: bytes
) -> None:
    """Issue 14.5: the board enters its ROM but the REBOOT's ACK never reaches
    the host. The flasher looks for the ROM before it gives up, finds it (at
    its autobaud, or already synced by a stray 0x7F: AN3155's NACK to the
    second 0x7F) and completes the flash in the same run."""
    elf = firmware(version=(6, 1, 0), fill=8000)
    line = RebootLine(emu.url, lose="ack", stray=stray)
    try:
        result = flash_image(elf, line.url)
    finally:
        line.close()
    assert line.reboots == 1 and line.dropped > 0  # the ACK (and more) was lost
    assert result.entered == "reboot-unacked"
    assert result.board is not None and result.board.fw_version == (6, 1, 0)
    assert result.board.image_state == "VALID"
    stats = emu.stats()
    assert stats["bootloader_entries"] == 1 and stats["boots"] == 2


def test_lost_reboot_says_the_firmware_still_runs(emu: EmulatorProcess, firmware) -> None:
    """The REBOOT itself is lost: no ACK and no ROM. The error says what the
    line showed (the firmware streaming on), not that nothing answers."""
    elf = firmware(version=(6, 2, 0), fill=2000)
    line = RebootLine(emu.url, lose="reboot")
    try:
        run = subprocess.run(
            [PY, "-m", "rotorlink.flash", str(elf), line.url, "-q"],
            capture_output=True, text=True, timeout=120, check=False,
        )
    finally:
        line.close()
    assert run.returncode == 1, run.stdout
    assert line.reboots == 1
    err = run.stderr
    assert "REBOOT to bootloader got no ACK" in err, err
    assert "still carries data that is no ROM answer" in err
    assert "still runs (the REBOOT never reached it?)" in err
    assert "Traceback" not in err
    assert emu.truth()["mode"] == "firmware"
    assert emu.stats()["bootloader_entries"] == 0
    assert hello(emu.url).fw_version != (6, 2, 0)


def test_silent_board_after_reboot_is_named(emu: EmulatorProcess, firmware) -> None:
    """No ACK and no answer to the sync at all: the error says the line went
    silent (nothing answered as a fresh or as a synced ROM)."""
    line = RebootLine(emu.url, lose="all")
    try:
        with pytest.raises(NoSyncError) as err:
            flash_image(firmware(version=(6, 3, 0), fill=2000), line.url, timeout=0.5)
    finally:
        line.close()
    text = str(err.value)
    assert "REBOOT to bootloader got no ACK" in text
    assert "went silent and no ROM bootloader answered the 0x7F sync" in text
    assert "BOOT0" in text  # the three ways in follow
    assert emu.truth()["mode"] == "bootloader"  # (the ROM was there, the line deaf)
