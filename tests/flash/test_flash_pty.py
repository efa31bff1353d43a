"""The flasher against the ROM bootloader model over a real pty, and the model
against the independent stm32flash tool."""

from __future__ import annotations

import contextlib
import os
import select
import shutil
import signal
import subprocess
import sys
import threading
import tty
from pathlib import Path

import pytest
import serial
from flash_helpers import CutAt, OnlyFirst, double_flip, objcopy, read_exactly
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from rotorlink.flash import (
    ChipMismatchError,
    EnterBootloaderError,
    FlashError,
    ImageError,
    NackError,
    NoSyncError,
    OtherCatalogueError,
    VerifyError,
)
from rotorlink.flash.an3155 import Bootloader
from rotorlink.flash.flasher import flash_image, open_bootloader_port, sectors_for
from rotorlink.flash.image import FLASH_BASE, load_image
from rotorlink.protocol import Encoder, StreamDecoder
from rotorlink.sim.bootloader import FlashMemory
from rotorlink.sim.bootloader_server import PtyBootloader

PY = sys.executable


def flash_content(server: PtyBootloader, n: int) -> bytes:
    return bytes(server.flash.data[:n])


def test_flash_elf_only_needed_sectors(rom: PtyBootloader, firmware) -> None:
    elf = firmware(version=(1, 4, 2), fill=40000)
    img = load_image(elf)
    assert img.span > 0x8000  # spans sectors 0-2
    seen: list[tuple[str, int, int]] = []
    result = flash_image(
        elf, rom.pty, enter="bootloader", confirm=False,
        progress=lambda p, d, t: seen.append((p, d, t)),
    )
    assert flash_content(rom, img.span) == img.contiguous()
    assert rom.flash.data[img.span : img.span + 64] == b"\xff" * 64
    assert result.sectors == (0, 1, 2) == tuple(sectors_for(img))
    assert rom.flash.erase_counts == [1, 1, 1] + [0] * 9
    assert rom.go_addresses == [FLASH_BASE]
    assert result.header.version == (1, 4, 2) and result.board is None
    assert result.image_bytes == img.span
    assert 0 < result.bytes_sent <= img.span + 3
    phase, done, total = seen[-1]
    assert phase == "verify" and done == total == img.span + (-img.span % 4)
    assert {p for p, _, _ in seen} == {"erase", "write", "verify"}


def test_hex_and_bin_flash_the_same_bytes(firmware) -> None:
    elf = firmware(version=(2, 0, 0), fill=9000)
    want = load_image(elf).contiguous()
    for fmt in ("hex", "bin"):
        with PtyBootloader() as server:
            flash_image(objcopy(elf, fmt), server.pty, enter="bootloader", confirm=False)
            assert flash_content(server, len(want)) == want


def test_auto_finds_a_fresh_or_synced_rom(rom: PtyBootloader, firmware) -> None:
    elf = firmware(fill=2000)
    assert flash_image(elf, rom.pty, confirm=False).entered == "fresh"
    port = open_bootloader_port(rom.pty)
    client = Bootloader(port)
    assert client.sync() == "fresh"
    assert client.get_id() == 0x413
    port.close()
    result = flash_image(elf, rom.pty, confirm=False)  # no autobaud byte expected now
    assert result.entered == "synced"
    assert rom.go_addresses == [FLASH_BASE, FLASH_BASE]


def test_recovers_a_rom_stuck_inside_write_memory(rom: PtyBootloader, firmware) -> None:
    """An interrupted flash left WRITE MEMORY half sent: the next run completes it."""
    port = open_bootloader_port(rom.pty)
    addr = (0x0800_0400).to_bytes(4, "big")
    x = 0
    for b in addr:
        x ^= b
    port.write(b"\x7f" + bytes([0x31, 0xCE]) + addr + bytes([x, 0xFF]) + b"\x00" * 100)
    port.flush()
    assert read_exactly(port, 3) == b"\x79\x79\x79"  # sync, command, address: in the data
    port.close()
    elf = firmware(version=(1, 0, 9), fill=3000)
    img = load_image(elf)
    result = flash_image(elf, rom.pty, confirm=False)
    assert result.entered == "recovered"
    assert flash_content(rom, img.span) == img.contiguous()


def test_interrupted_flash_then_rerun_completes(firmware, tmp_path: Path) -> None:
    """Kill the flasher process mid-write; the same command again finishes the job."""
    elf = firmware(version=(3, 3, 3), fill=20000)
    img = load_image(elf)
    cut = CutAt(6000)  # the flasher is killed when the ROM has had 6000 bytes
    with PtyBootloader(baud=115200, line_fault=cut) as server:  # paced like 115200 8E1
        cmd = [PY, "-m", "rotorlink.flash", str(elf), server.pty, "--no-confirm", "-q"]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        cut.action = lambda: proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=120)
        assert cut.cut.is_set(), proc.communicate()
        assert proc.returncode == -signal.SIGKILL
        cut.release()
        written = bytes(server.flash.data[: img.span])
        assert written != img.contiguous(), "the flash finished before the kill"
        assert server.go_addresses == []  # still in the bootloader
        rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
        assert rerun.returncode == 0, rerun.stderr
        assert "firmware 3.3.3" in rerun.stdout
        assert flash_content(server, img.span) == img.contiguous()
        assert server.go_addresses == [FLASH_BASE]


class StuckBitFlash(FlashMemory):
    """A worn cell: bit 2 at ``address`` reads 0 whatever is written or erased."""

    def __init__(self, address: int) -> None:
        super().__init__()
        self.bad = address - FLASH_BASE
        self.data[self.bad] &= ~0x04

    def erase_sector(self, sector: int) -> None:
        super().erase_sector(sector)
        self.data[self.bad] &= ~0x04


def test_verify_mismatch_names_the_first_bad_address(firmware) -> None:
    elf = firmware(fill=6000)
    img = load_image(elf)
    blob = img.contiguous()
    bad = next(i for i in range(0x1000, len(blob)) if blob[i] & 0x04)
    with PtyBootloader(StuckBitFlash(FLASH_BASE + bad)) as server:
        with pytest.raises(VerifyError) as info:
            flash_image(elf, server.pty, enter="bootloader", confirm=False)
        assert info.value.address == FLASH_BASE + bad
        assert f"0x{FLASH_BASE + bad:08X}" in str(info.value)
        assert info.value.expected == blob[bad] and info.value.actual == blob[bad] & ~0x04
        assert server.go_addresses == []  # never started a bad image
        # the board stays usable: another image that keeps that bit 0 goes on fine
        port = open_bootloader_port(server.pty)
        client = Bootloader(port)
        client.sync()
        assert client.read_memory(FLASH_BASE + bad, 1) == bytes([blob[bad] & ~0x04])
        port.close()


def test_wrong_chip_is_refused(firmware) -> None:
    with PtyBootloader(product_id=0x419) as server:
        with pytest.raises(ChipMismatchError, match=r"product id 0x419, expected 0x413"):
            flash_image(firmware(fill=1000), server.pty, enter="bootloader", confirm=False)
        assert server.flash.erase_counts == [0] * 12


def test_nack_is_retried_then_bounded(firmware) -> None:
    elf = firmware(fill=4000)
    img = load_image(elf)
    hits = {"n": 0}

    def flip_once(chunk: bytes) -> bytes:
        # the first 0x31 WRITE frame's data block (N=0xFF, 256 data, checksum)
        if len(chunk) == 258 and hits["n"] == 0:
            hits["n"] += 1
            return chunk[:100] + bytes([chunk[100] ^ 0x10]) + chunk[101:]
        return chunk

    with PtyBootloader(line_fault=flip_once) as server:
        flash_image(elf, server.pty, enter="bootloader", confirm=False)
        assert hits["n"] == 1 and server.rom.nacks >= 1
        assert flash_content(server, img.span) == img.contiguous()

    def flip_always(chunk: bytes) -> bytes:
        if len(chunk) == 258:
            return chunk[:5] + bytes([chunk[5] ^ 1]) + chunk[6:]
        return chunk

    with PtyBootloader(line_fault=flip_always) as server:
        # the first block written is the header's (write_order)
        with pytest.raises(NackError, match=r"WRITE MEMORY at 0x08000200.*after 3 attempts"):
            flash_image(elf, server.pty, enter="bootloader", confirm=False, retries=2)
        server.line_fault = None  # the fault goes away: the same command completes
        flash_image(elf, server.pty, confirm=False)
        assert flash_content(server, img.span) == img.contiguous()


def test_no_bootloader_answer_names_the_three_ways(firmware) -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()

    def wire_to_nowhere() -> None:  # a line with nothing attached: bytes vanish
        while not stop.is_set():
            if select.select([master], [], [], 0.05)[0]:
                with contextlib.suppress(OSError):
                    os.read(master, 65536)

    sink = threading.Thread(target=wire_to_nowhere, daemon=True)
    sink.start()
    try:
        path = os.ttyname(slave)
        for enter in ("bootloader", "auto"):
            with pytest.raises(NoSyncError) as info:
                flash_image(firmware(fill=1000), path, enter=enter, confirm=False, timeout=0.3)
            text = str(info.value)
            assert "REBOOT to bootloader" in text
            assert "BOOT0" in text and "--enter lines" in text
            assert "press reset" in text and "8E1" in text
    finally:
        stop.set()
        sink.join(2)
        os.close(master)
        os.close(slave)


def test_a_port_that_takes_no_bytes(firmware) -> None:
    master, slave = os.openpty()  # nobody reads the master: writes stall, like CTS held
    try:
        with pytest.raises(NoSyncError, match=r"takes no bytes"):
            flash_image(
                firmware(fill=1000), os.ttyname(slave), enter="bootloader", confirm=False
            )
    finally:
        os.close(master)
        os.close(slave)


def test_bad_images_never_touch_the_board(rom: PtyBootloader, firmware, tmp_path: Path) -> None:
    bad = tmp_path / "bad.bin"
    bad.write_bytes(b"\x00" * 4096)
    with pytest.raises(ImageError, match="no rotorlink image header"):
        flash_image(bad, rom.pty, confirm=False)
    with pytest.raises(ImageError, match="outside the flash"):
        flash_image(objcopy(firmware(fill=1000), "bin"), rom.pty, base=0x2000_0000)
    assert rom.bytes_in == 0


def test_cli_reports_bad_input_with_exit_1(rom: PtyBootloader, tmp_path: Path) -> None:
    hexfile = tmp_path / "x.hex"
    hexfile.write_text(":10000000FFFFFFFFFFFFFFFFFFFFFFFFFFFFFFFF01\n:00000001FF\n")
    run = subprocess.run(
        [PY, "-m", "rotorlink.flash", str(hexfile), rom.pty, "-q"],
        capture_output=True, text=True, timeout=60, check=False,
    )
    assert run.returncode == 1
    assert run.stderr.startswith("rotorlink: error: ")
    assert "line 1 has invalid checksum" in run.stderr
    assert "Traceback" not in run.stderr
    assert rom.bytes_in == 0


# ------------------------------------------------------------------ stm32flash

STM32FLASH = shutil.which("stm32flash")
needs_stm32flash = pytest.mark.skipif(STM32FLASH is None, reason="stm32flash not installed")


def stm32flash(*args: str) -> subprocess.CompletedProcess[str]:
    assert STM32FLASH is not None
    return subprocess.run(
        [STM32FLASH, "-b", "115200", "-m", "8n1", *args],
        capture_output=True, text=True, timeout=120, check=False,
    )


@needs_stm32flash
def test_stm32flash_writes_reads_and_starts(rom: PtyBootloader, tmp_path: Path) -> None:
    payload = bytes((i * 131 + 7) & 0xFF for i in range(70_001))  # odd length, 5 sectors
    src = tmp_path / "in.bin"
    src.write_bytes(payload)
    w = stm32flash("-w", str(src), "-v", rom.pty)
    assert w.returncode == 0, w.stdout + w.stderr
    assert "Device ID    : 0x0413 (STM32F40xxx/41xxx)" in w.stdout
    assert "Version      : 0x31" in w.stdout
    assert bytes(rom.flash.data[: len(payload)]) == payload
    assert rom.flash.erase_counts == [1, 1, 1, 1, 1] + [0] * 7
    back = tmp_path / "back.bin"
    r = stm32flash("-r", str(back), "-S", f"0x08000000:{len(payload)}", rom.pty)
    assert r.returncode == 0, r.stdout + r.stderr
    assert back.read_bytes() == payload
    g = stm32flash("-g", "0x08000000", rom.pty)
    assert g.returncode == 0, g.stdout + g.stderr
    assert rom.go_addresses == [FLASH_BASE]


@needs_stm32flash
def test_stm32flash_reads_what_rotorlink_wrote(rom: PtyBootloader, firmware, tmp_path) -> None:
    elf = firmware(version=(5, 6, 7), fill=30000)
    img = load_image(elf)
    flash_image(elf, rom.pty, go=False)
    back = tmp_path / "back.bin"
    r = stm32flash("-r", str(back), "-S", f"0x08000000:{img.span}", rom.pty)
    assert r.returncode == 0, r.stdout + r.stderr
    assert back.read_bytes() == img.contiguous()


def test_bootloader_port_on_a_pty_and_a_missing_device(rom: PtyBootloader, tmp_path) -> None:
    port = open_bootloader_port(rom.pty)
    assert port.parity in (serial.PARITY_EVEN, serial.PARITY_NONE)
    port.close()
    with pytest.raises(FlashError, match="cannot open"):
        open_bootloader_port(str(tmp_path / "no-such-tty"))


def test_rotorlink_flash_cli_end_to_end(rom: PtyBootloader, firmware) -> None:
    elf = firmware(version=(6, 1, 0), fill=12000)
    img = load_image(elf)
    exe = Path(sys.executable).with_name("rotorlink")
    run = subprocess.run(
        [str(exe), "flash", str(elf), rom.pty, "--no-confirm"],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert run.returncode == 0, run.stderr
    assert "firmware 6.1.0" in run.stdout and "sectors 0" in run.stdout
    assert "write" in run.stderr and "verify" in run.stderr  # the rich progress bars
    assert "erasing 1 sector(s)" in run.stderr
    assert flash_content(rom, img.span) == img.contiguous()


def test_ctrl_c_leaves_the_rom_ready_for_a_rerun(firmware) -> None:
    elf = firmware(version=(6, 2, 0), fill=20000)
    img = load_image(elf)
    cut = CutAt(4000)  # Ctrl-C when the ROM has had 4000 bytes, the line cut there too
    with PtyBootloader(baud=115200, line_fault=cut) as server:
        cmd = [PY, "-m", "rotorlink.flash", str(elf), server.pty, "--no-confirm", "-q"]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        cut.action = lambda: proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        assert cut.cut.is_set()
        cut.release()
        assert proc.returncode == 130, err
        assert "run the same command again" in err
        assert server.go_addresses == []
        again = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
        assert again.returncode == 0, again.stderr
        assert flash_content(server, img.span) == img.contiguous()


def test_enter_by_lines_needs_a_port_with_modem_lines(rom: PtyBootloader, firmware) -> None:
    with pytest.raises(EnterBootloaderError, match="cannot drive DTR/RTS"):
        flash_image(firmware(fill=1000), rom.pty, enter="lines", confirm=False)
    with pytest.raises(FlashError, match="unknown way to enter the bootloader 'jtag'"):
        flash_image(firmware(fill=1000), rom.pty, enter="jtag", confirm=False)


@pytest.mark.xdist_group("make")  # runs `make firmware` on the shared build/
def test_the_real_firmware_image_flashes(rom: PtyBootloader, tmp_path: Path) -> None:
    """`make firmware` (the stm32 port, stamped by our tool) goes on unchanged."""
    root = Path(__file__).resolve().parents[2]
    build = subprocess.run(
        ["make", "--no-print-directory", "-s", "firmware"],
        cwd=root, capture_output=True, text=True, timeout=600, check=False,
    )
    assert build.returncode == 0, build.stdout + build.stderr
    elf = tmp_path / "rotorlink.elf"
    elf.write_bytes((root / "build" / "fw" / "rotorlink.elf").read_bytes())
    img = load_image(elf)
    assert len(img.segments) >= 1 and img.base == FLASH_BASE
    result = flash_image(elf, rom.pty, confirm=False)
    assert flash_content(rom, img.span) == img.contiguous()
    assert result.header.board_id == 0x0405


def test_readback_catches_what_the_xor_checksum_misses(firmware) -> None:
    elf = firmware(fill=5000)
    with PtyBootloader(line_fault=OnlyFirst(double_flip)) as server:
        # the first full block written is the header's, at 0x200 (write_order)
        with pytest.raises(VerifyError, match="verify failed at 0x08000209"):
            flash_image(elf, server.pty, enter="bootloader", confirm=False)
        assert server.rom.nacks == 0  # the bootloader itself saw nothing wrong
        assert server.go_addresses == []
    with pytest.raises(FlashError, match="boot-crc needs GO"):
        flash_image(elf, "/dev/null", verify="boot-crc", confirm=False)
    with pytest.raises(FlashError, match="unknown verify mode 'md5'"):
        flash_image(elf, "/dev/null", verify="md5")


class OldFirmware:
    """A board running firmware of another protocol catalogue on a pty: it
    answers HELLO_REQ with its own hash and never opens a session."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.pty = os.ttyname(self.slave)
        self.hello_reqs = 0
        self.reboots: list[tuple[int, int]] = []
        self.other_frames = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        decoder, encoder = StreamDecoder(), Encoder()
        while not self._stop.is_set():
            r, _, _ = select.select([self.master], [], [], 0.05)
            if not r:
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                continue
            for item in decoder.feed(data):
                if getattr(item, "name", None) == "HELLO_REQ":
                    self.hello_reqs += 1
                    os.write(self.master, encoder.encode(
                        "HELLO", proto_version=1, catalogue_hash=0xDEADBEEF, session_open=0,
                        fw_major=0, fw_minor=9, fw_patch=0, build_id=1, board_id=0x405,
                        board_serial=7, platform=0, capabilities=0, image_state=1,
                        reset_cause=0,
                    ))
                elif getattr(item, "name", None) == "REBOOT":
                    self.reboots.append((item.mode, item.magic))
                elif getattr(item, "name", None) is not None:
                    self.other_frames += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        os.close(self.master)
        os.close(self.slave)


def test_firmware_of_another_catalogue_gets_the_frozen_reboot(firmware) -> None:
    """REBOOT needs no session (SPEC.md 3.3): it is sent in its frozen layout;
    firmware that still does not reboot leaves BOOT0 as the way in."""
    old = OldFirmware()
    try:
        with pytest.raises(OtherCatalogueError) as info:
            flash_image(firmware(fill=1000), old.pty, timeout=0.5)
        text = str(info.value)
        assert "another protocol catalogue" in text and "BOOT0" in text and "--enter lines" in text
        assert old.hello_reqs >= 1
        assert old.reboots == [(1, 0x544F4F42)]  # BOOTLOADER with the magic, once
        assert old.other_frames == 0  # nothing else was sent
    finally:
        old.close()


@needs_stm32flash
def test_stm32flash_protection_and_erase_commands(rom: PtyBootloader, tmp_path: Path) -> None:
    """Readout protect/unprotect, write unprotect and erase-only, as stm32flash sends them."""
    payload = bytes((i * 13 + 1) & 0xFF for i in range(20_000))
    src = tmp_path / "p.bin"
    src.write_bytes(payload)
    assert stm32flash("-w", str(src), rom.pty).returncode == 0
    j = stm32flash("-j", rom.pty)  # READOUT PROTECT: ACK, ACK, system reset
    assert j.returncode == 0, j.stdout + j.stderr
    assert rom.rom.readout_protected
    blocked = stm32flash("-r", str(tmp_path / "x.bin"), "-S", "0x08000000:256", rom.pty)
    assert blocked.returncode != 0
    assert "Failed to read memory at address 0x08000000" in blocked.stdout + blocked.stderr
    k = stm32flash("-k", rom.pty)  # READOUT UNPROTECT: mass erase, reset
    assert k.returncode == 0, k.stdout + k.stderr
    assert not rom.rom.readout_protected
    assert bytes(rom.flash.data[: len(payload)]) == b"\xff" * len(payload)
    assert stm32flash("-w", str(src), rom.pty).returncode == 0
    assert stm32flash("-u", rom.pty).returncode == 0  # WRITE UNPROTECT
    o = stm32flash("-o", rom.pty)  # erase only: the whole flash
    assert o.returncode == 0, o.stdout + o.stderr
    assert bytes(rom.flash.data) == b"\xff" * (1 << 20)
    assert rom.rom.resets >= 3


def test_recovers_a_rom_stuck_reading_an_erase_list(rom: PtyBootloader, firmware) -> None:
    port = open_bootloader_port(rom.pty)
    port.write(b"\x7f\x44\xbb")  # EXTENDED ERASE accepted, its sector list never sent
    port.flush()
    assert read_exactly(port, 2) == b"\x79\x79"
    port.close()
    elf = firmware(version=(1, 0, 10), fill=3000)
    img = load_image(elf)
    result = flash_image(elf, rom.pty, enter="bootloader", confirm=False)
    assert result.entered == "recovered"
    assert flash_content(rom, img.span) == img.contiguous()


#: Stray bytes that leave the ROM inside EXTENDED ERASE with a sector count
#: taken from them: 0x44 0xBB is accepted, then 0xC0 (or 0xFF 0xEE) is the high
#: byte of N, so the ROM waits for 2 * (N + 1) + 1 bytes, up to 131041. The
#: deep sync sent at most 64 KiB and missed these (found once by a random
#: example); it now sends enough for the largest count.
ERASE_COUNT_FROM_GARBAGE = (b"\x44\xbb\xc0", b"\x44\xbb\xff\xee", b"\x44\xbb\xff\xef")


@settings(
    max_examples=25, deadline=None, derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(garbage=st.binary(max_size=300))
@example(garbage=ERASE_COUNT_FROM_GARBAGE[0])
@example(garbage=ERASE_COUNT_FROM_GARBAGE[1])
@example(garbage=ERASE_COUNT_FROM_GARBAGE[2])
@example(garbage=b"\x31\xce\x08\x00\x00\x00\x08")  # inside WRITE MEMORY's data
@example(garbage=b"\x11\xee\x08\x00\x00\x00\x08")  # READ MEMORY waiting for N
@example(garbage=b"\x82\x7d")  # READOUT PROTECT: the ROM resets to its autobaud
def test_sync_comes_back_from_any_garbage(rom: PtyBootloader, garbage: bytes) -> None:
    """Whatever state stray bytes leave the ROM in, sync() finds its prompt."""
    port = open_bootloader_port(rom.pty)
    try:
        port.write(b"\x7f" + garbage)
        port.flush()
        client = Bootloader(port, timeout=0.5)
        client.sync(timeout=0.3, deep=True)
        assert client.get_id() == 0x413
    finally:
        port.close()


@pytest.mark.parametrize("garbage", ERASE_COUNT_FROM_GARBAGE)
def test_deep_sync_sends_enough_for_the_longest_erase_list(garbage: bytes) -> None:
    """The ROM takes every byte the deep sync sends; the count shows that it
    stopped only once the longest list a stray count can announce was over."""
    with PtyBootloader() as server:
        port = open_bootloader_port(server.pty)
        try:
            port.write(b"\x7f" + garbage)
            port.flush()
            client = Bootloader(port, timeout=0.5)
            assert client.sync(timeout=0.3, deep=True) == "recovered"
            assert client.get_id() == 0x413
        finally:
            port.close()
        n = int.from_bytes((garbage[2:] + b"\x7f")[:2], "big")
        assert server.bytes_in >= 1 + len(garbage) + 2 * (n + 1) + 1 - len(garbage[2:])
        assert server.rom.nacks >= 1  # the list's checksum (sectors 0x7F7F do not exist)


def test_sync_waits_out_late_answers_on_a_paced_line() -> None:
    """At 115200 baud the NACKs for a resync burst trickle in after it; the
    sync reads until the line is quiet and probes again instead of taking
    late NACKs for a foreign line."""
    with PtyBootloader(baud=115200) as server:
        port = open_bootloader_port(server.pty)
        try:
            port.write(b"\x7f\x31\xce\x08\x00\x00\x00\x08")  # inside WRITE MEMORY
            port.flush()
            client = Bootloader(port, timeout=0.3)
            assert client.sync(timeout=0.3) == "recovered"
            assert client.get_id() == 0x413
            assert client.nacks == 0  # no command was refused: the prompt was found first
        finally:
            port.close()
    assert server.rom.commands >= 1
