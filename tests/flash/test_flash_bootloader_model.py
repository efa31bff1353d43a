"""The ROM bootloader model byte by byte against AN3155 (V3.1, STM32F405)."""

from __future__ import annotations

import itertools

import pytest
from rotorlink.sim.bootloader import (
    ACK,
    NACK,
    SECTORS,
    FlashMemory,
    RomBootloader,
)


def xor(data: bytes) -> int:
    x = 0
    for b in data:
        x ^= b
    return x


def addr(a: int) -> bytes:
    raw = a.to_bytes(4, "big")
    return raw + bytes([xor(raw)])


def cmd(c: int) -> bytes:
    return bytes([c, c ^ 0xFF])


def synced() -> RomBootloader:
    rom = RomBootloader(FlashMemory())
    assert rom.feed(b"\x7f") == bytes([ACK])
    return rom


def write(rom: RomBootloader, address: int, data: bytes) -> bytes:
    block = bytes([len(data) - 1]) + data
    return rom.feed(cmd(0x31) + addr(address) + block + bytes([xor(block)]))


def read(rom: RomBootloader, address: int, n: int) -> bytes:
    return rom.feed(cmd(0x11) + addr(address) + bytes([n - 1, (n - 1) ^ 0xFF]))


def erase(rom: RomBootloader, sectors: list[int]) -> bytes:
    body = (len(sectors) - 1).to_bytes(2, "big") + b"".join(s.to_bytes(2, "big") for s in sectors)
    return rom.feed(cmd(0x44) + body + bytes([xor(body)]))


def test_sector_table_is_the_f405s() -> None:
    sizes = [size for _, size in SECTORS]
    assert sizes == [16384] * 4 + [65536] + [131072] * 7
    assert sum(sizes) == 1 << 20
    starts = [start for start, _ in SECTORS]
    assert starts[4] == 0x10000 and starts[5] == 0x20000 and starts[11] == 0xE0000
    for (s0, z0), (s1, _) in itertools.pairwise(SECTORS):
        assert s0 + z0 == s1
    assert FlashMemory.sector_of(0x0800_3FFF) == 0
    assert FlashMemory.sector_of(0x0801_0000) == 4
    assert FlashMemory.sector_of(0x080F_FFFF) == 11


def test_autobaud_ignores_noise_then_acks() -> None:
    rom = RomBootloader(FlashMemory())
    assert rom.feed(b"\x00\x55\xaa") == b""
    assert not rom.synced
    assert rom.feed(b"\x7f") == bytes([ACK])
    assert rom.synced


def test_get_get_version_get_id() -> None:
    rom = synced()
    out = rom.feed(cmd(0x00))
    assert out == bytes(
        [ACK, 11, 0x31, 0x00, 0x01, 0x02, 0x11, 0x21, 0x31, 0x44, 0x63, 0x73, 0x82, 0x92, ACK]
    )
    assert rom.feed(cmd(0x01)) == bytes([ACK, 0x31, 0x00, 0x00, ACK])
    assert rom.feed(cmd(0x02)) == bytes([ACK, 0x01, 0x04, 0x13, ACK])


def test_bad_complement_unknown_and_legacy_erase_are_nacked() -> None:
    rom = synced()
    assert rom.feed(bytes([0x00, 0x00])) == bytes([NACK])
    assert rom.feed(cmd(0x55)) == bytes([NACK])
    assert rom.feed(cmd(0x43)) == bytes([NACK])  # ERASE: not in V3.1; F4 uses 0x44
    assert rom.feed(cmd(0x02))[:1] == bytes([ACK])  # still at the prompt


def test_second_sync_byte_is_a_bad_command() -> None:
    """What stm32flash relies on to detect a ROM that is already synced."""
    rom = synced()
    assert rom.feed(b"\x7f") == b""  # taken as a command byte
    assert rom.feed(b"\x7f") == bytes([NACK])  # not its complement


def test_write_read_and_bits_only_clear() -> None:
    rom = synced()
    assert write(rom, 0x0800_0100, bytes([0xF0, 0x0F, 0xAA, 0x55])) == bytes([ACK] * 3)
    assert read(rom, 0x0800_0100, 4) == bytes([ACK, ACK, ACK, 0xF0, 0x0F, 0xAA, 0x55])
    assert write(rom, 0x0800_0100, bytes([0x0F, 0xFF, 0xFF, 0x00])) == bytes([ACK] * 3)
    assert rom.flash.read(0x0800_0100, 4) == bytes([0x00, 0x0F, 0xAA, 0x00])  # old AND new
    assert read(rom, 0x0800_0104, 4)[3:] == b"\xff" * 4  # erased neighbours


def test_full_256_byte_blocks() -> None:
    rom = synced()
    data = bytes((i * 7) & 0xFF for i in range(256))
    assert write(rom, 0x0800_4000, data) == bytes([ACK] * 3)
    assert read(rom, 0x0800_4000, 256)[3:] == data


def test_write_checks() -> None:
    rom = synced()
    assert rom.feed(cmd(0x31) + addr(0x0800_0002)) == bytes([ACK, NACK])  # unaligned
    assert rom.feed(cmd(0x31) + addr(0x0900_0000)) == bytes([ACK, NACK])  # not memory
    assert rom.feed(cmd(0x31) + addr(0x2000_0000)) == bytes([ACK, NACK])  # ROM's own RAM
    bad_cks = cmd(0x31) + addr(0x0800_0000)[:4] + b"\x00"
    assert rom.feed(bad_cks) == bytes([ACK, NACK])
    block = bytes([2, 1, 2, 3])  # 3 bytes: not a whole word in flash
    assert rom.feed(cmd(0x31) + addr(0x0800_0000) + block + bytes([xor(block)])) == bytes(
        [ACK, ACK, NACK]
    )
    block = bytes([3, 1, 2, 3, 4])
    assert rom.feed(cmd(0x31) + addr(0x0800_0000) + block + bytes([xor(block) ^ 1])) == bytes(
        [ACK, ACK, NACK]
    )
    assert rom.flash.read(0x0800_0000, 4) == b"\xff" * 4
    # crossing the end of the flash
    assert write(rom, 0x080F_FFFC, bytes(8)) == bytes([ACK, ACK, NACK])
    # SRAM above the ROM's 12 KiB works and reads back
    assert write(rom, 0x2000_4000, b"abc") == bytes([ACK] * 3)
    assert read(rom, 0x2000_4000, 3)[3:] == b"abc"


def test_read_checks() -> None:
    rom = synced()
    assert rom.feed(cmd(0x11) + addr(0x1000_0000)) == bytes([ACK, NACK])
    assert rom.feed(cmd(0x11) + addr(0x0800_0000) + bytes([3, 3])) == bytes([ACK, ACK, NACK])
    assert read(rom, 0x080F_FF80, 256) == bytes([ACK, ACK, NACK])  # runs past the flash


def test_extended_erase_sectors_and_codes() -> None:
    rom = synced()
    for a in (0x0800_0000, 0x0800_4000, 0x0802_0000):
        write(rom, a, b"\x00" * 4)
    assert erase(rom, [1, 5]) == bytes([ACK, ACK])
    assert rom.flash.read(0x0800_4000, 4) == b"\xff" * 4
    assert rom.flash.read(0x0802_0000, 4) == b"\xff" * 4
    assert rom.flash.read(0x0800_0000, 4) == b"\x00" * 4  # sector 0 untouched
    assert rom.flash.erase_counts[:6] == [0, 1, 0, 0, 0, 1]
    assert erase(rom, [12]) == bytes([ACK, NACK])  # no sector 12 on the F405
    body = b"\x00\x00\x00\x01"
    assert rom.feed(cmd(0x44) + body + bytes([xor(body) ^ 0xFF])) == bytes([ACK, NACK])
    assert rom.feed(cmd(0x44) + b"\xff\xfe\x01") == bytes([ACK, NACK])  # bank 1: one bank
    assert rom.feed(cmd(0x44) + b"\xff\xff\x01") == bytes([ACK, NACK])  # bad checksum
    assert rom.feed(cmd(0x44) + b"\xff\xff\x00") == bytes([ACK, ACK])  # mass erase
    assert rom.flash.read(0x0800_0000, 4) == b"\xff" * 4
    assert rom.take_busy_s() == pytest.approx(0.25 + 1.0 + 8.0 + 3 * 16e-6)
    assert rom.take_busy_s() == 0.0


def test_write_protect_unprotect_reset() -> None:
    rom = synced()
    assert rom.feed(cmd(0x63) + bytes([0, 2, 0 ^ 2])) == bytes([ACK, ACK])
    assert not rom.synced  # the ROM resets after changing option bytes
    assert rom.feed(cmd(0x00)) == b""  # nothing answers before the autobaud byte
    assert rom.feed(b"\x7f") == bytes([ACK])
    assert erase(rom, [2]) == bytes([ACK, NACK])
    assert write(rom, 0x0800_8000, b"\x00" * 4) == bytes([ACK] * 3)  # ACKed, not written
    assert rom.flash.read(0x0800_8000, 4) == b"\xff" * 4
    assert rom.feed(cmd(0x73)) == bytes([ACK, ACK])
    rom.feed(b"\x7f")
    assert erase(rom, [2]) == bytes([ACK, ACK])


def test_readout_protect_and_unprotect() -> None:
    rom = synced()
    write(rom, 0x0800_0000, b"\x12\x34\x56\x78")
    assert rom.feed(cmd(0x82)) == bytes([ACK, ACK])
    assert rom.feed(b"\x7f") == bytes([ACK])
    for c in (0x11, 0x31, 0x21, 0x44, 0x63, 0x73, 0x82):
        assert rom.feed(cmd(c)) == bytes([NACK]), hex(c)
    assert rom.feed(cmd(0x02))[:1] == bytes([ACK])
    assert rom.feed(cmd(0x92)) == bytes([ACK, ACK])  # unprotect: mass erase + reset
    rom.feed(b"\x7f")
    assert read(rom, 0x0800_0000, 4)[3:] == b"\xff" * 4


def test_go() -> None:
    rom = synced()
    assert rom.feed(cmd(0x21) + addr(0x1FFF_0000)) == bytes([ACK, NACK])
    assert rom.go_requested is None
    assert rom.feed(cmd(0x21) + addr(0x0800_0000) + cmd(0x00)) == bytes([ACK, ACK])
    assert rom.go_requested == 0x0800_0000
    assert rom.feed(b"\x7f" + cmd(0x00)) == b""  # the ROM has jumped away
    rom.reset()
    assert rom.go_requested is None
    assert rom.feed(b"\x7f") == bytes([ACK])


def test_flash_load_keeps_content_across_reset() -> None:
    flash = FlashMemory()
    flash.load(b"\x01\x02\x03\x04", 0x0800_0010)
    rom = RomBootloader(flash)
    rom.feed(b"\x7f")
    assert read(rom, 0x0800_0010, 4)[3:] == b"\x01\x02\x03\x04"
    with pytest.raises(ValueError, match="do not fit"):
        flash.load(b"\x00" * 8, 0x080F_FFFC)
