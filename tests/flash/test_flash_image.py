"""Image files: .elf/.hex/.bin reading, the header of protocol/IMAGE.md, stamp,
and every bad input the flasher must refuse before touching a board."""

from __future__ import annotations

import struct
import subprocess
import sys
import tomllib
import zlib
from pathlib import Path

import pytest
from elftools.elf.elffile import ELFFile
from flash_helpers import Builder, build_elf, objcopy
from rotorlink.errors import RotorlinkError
from rotorlink.flash import FlashError, ImageError
from rotorlink.flash.image import (
    BOARD_ID,
    FLASH_BASE,
    FLASH_SIZE,
    HEADER_MAGIC,
    HEADER_OFFSET,
    ImageHeader,
    check_image,
    image_crc,
    load_image,
    parse_version,
    stamp_file,
)

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable


def test_error_tree() -> None:
    assert issubclass(ImageError, FlashError)
    assert issubclass(FlashError, RotorlinkError)


def test_board_id_and_layout_match_the_contracts() -> None:
    cat = tomllib.loads((ROOT / "protocol" / "catalogue.toml").read_text())
    assert cat["protocol"]["board_id"] == BOARD_ID == 0x0405
    text = (ROOT / "protocol" / "IMAGE.md").read_text()
    assert "0x4D494C52" in text and HEADER_MAGIC == 0x4D494C52
    assert "offset 0x200" in text and HEADER_OFFSET == 0x200
    assert FLASH_SIZE == 1 << 20 and FLASH_BASE == 0x08000000


def test_elf_segments_by_physical_address(firmware: Builder) -> None:
    elf_path = firmware(version=(1, 2, 3), fill=3000)
    img = load_image(elf_path)
    with elf_path.open("rb") as f:
        elf = ELFFile(f)
        loads = [s for s in elf.iter_segments() if s["p_type"] == "PT_LOAD" and s["p_filesz"]]
        data_seg = [s for s in loads if s["p_vaddr"] >= 0x20000000]
        assert data_seg, "the fixture has initialised .data"
        lma = data_seg[0]["p_paddr"]
        ram_bytes = data_seg[0].data()
    assert FLASH_BASE < lma < FLASH_BASE + 0x10000  # stored in flash, not at its RAM address
    assert img.base == FLASH_BASE
    assert img.end == lma + len(ram_bytes)
    blob = img.contiguous()
    assert blob[lma - FLASH_BASE :][: len(ram_bytes)] == ram_bytes
    assert struct.unpack_from("<I", blob, lma - FLASH_BASE)[0] == 0x12345678  # `counter`


def test_stamp_fills_header_exactly(firmware: Builder) -> None:
    elf = firmware(version=(2, 5, 7), fill=5000, build_id=0xCAFEF00D)
    img = load_image(elf)
    h = check_image(img)
    blob = img.contiguous()
    assert h.version == (2, 5, 7) and h.version_str == "2.5.7"
    assert h.build_id == 0xCAFEF00D
    assert h.length == len(blob) == img.span
    assert h.load_address == FLASH_BASE and h.board_id == 0x0405 and h.header_version == 1
    zeroed = bytearray(blob)
    zeroed[HEADER_OFFSET + 16 : HEADER_OFFSET + 20] = b"\0\0\0\0"
    assert h.crc == zlib.crc32(bytes(zeroed)) == image_crc(blob)
    raw = struct.unpack_from("<IHHBBBBIIIII", blob, HEADER_OFFSET)
    assert raw == (HEADER_MAGIC, 1, 0x0405, 2, 5, 7, 0, len(blob), h.crc, 0xCAFEF00D, FLASH_BASE, 0)


def test_stamp_rewrites_only_the_header_bytes(tmp_path: Path) -> None:
    elf = build_elf(tmp_path, "only", fill=700)
    before = elf.read_bytes()
    stamp_file(elf, version=(0, 9, 1))
    after = elf.read_bytes()
    assert len(before) == len(after)
    diff = [i for i, (a, b) in enumerate(zip(before, after, strict=True)) if a != b]
    assert diff, "stamp changed nothing"
    assert max(diff) - min(diff) < 32  # one 32-byte header, nothing else


def test_default_build_id_is_the_content_crc(tmp_path: Path) -> None:
    a = build_elf(tmp_path, "a", fill=800)
    h1 = stamp_file(a, version=(1, 0, 0))
    h2 = stamp_file(a, version=(1, 0, 0))  # restamping is idempotent
    assert h1 == h2
    b = build_elf(tmp_path, "b", fill=900)
    assert stamp_file(b, version=(1, 0, 0)).build_id != h1.build_id
    blob = bytearray(load_image(a).contiguous())
    blob[HEADER_OFFSET + 16 : HEADER_OFFSET + 24] = bytes(8)  # crc and build id as 0
    assert h1.build_id == zlib.crc32(bytes(blob))


def test_bin_and_hex_from_objcopy_agree_with_the_elf(firmware: Builder) -> None:
    elf = firmware(version=(3, 1, 4), fill=20000)
    want = load_image(elf).contiguous()
    for fmt in ("bin", "hex"):
        img = load_image(objcopy(elf, fmt))
        assert img.format == fmt
        assert img.base == FLASH_BASE
        assert img.contiguous() == want
        assert check_image(img).version == (3, 1, 4)


def test_stamp_hex_and_bin_directly(tmp_path: Path) -> None:
    elf = build_elf(tmp_path, "direct", fill=1500)
    for fmt in ("bin", "hex"):
        path = objcopy(elf, fmt)
        with pytest.raises(ImageError, match="not stamped"):
            check_image(load_image(path))
        out = tmp_path / f"stamped.{fmt}"
        h = stamp_file(path, version=(4, 0, 1), output=out)
        assert check_image(load_image(out)) == h
        assert h.version == (4, 0, 1)


def test_bin_base_address(tmp_path: Path, firmware: Builder) -> None:
    binary = objcopy(firmware(fill=1200), "bin")
    assert load_image(binary, base=0x08000000).base == 0x08000000
    with pytest.raises(ImageError, match=r"starts at 0x08004000.*boots from 0x08000000"):
        check_image(load_image(binary, base=0x08004000))
    with pytest.raises(ImageError, match=r"only to \.bin"):
        load_image(firmware(fill=1200), base=0x08000000)


def test_stamp_cli_and_show(tmp_path: Path) -> None:
    elf = build_elf(tmp_path, "cli", fill=2000)
    run = subprocess.run(
        [PY, "-m", "rotorlink.flash.image", "stamp", str(elf), "--version", "7.8.9",
         "--build-id", "0x00C0FFEE"],
        capture_output=True, text=True, check=False,
    )
    assert run.returncode == 0, run.stderr
    assert "RuntimeWarning" not in run.stderr
    assert "firmware 7.8.9, build id 0x00C0FFEE" in run.stdout
    show = subprocess.run(
        [PY, "-m", "rotorlink.flash.image", "show", str(elf)], capture_output=True, text=True,
        check=False,
    )
    assert show.returncode == 0 and "firmware 7.8.9" in show.stdout
    bad = subprocess.run(
        [PY, "-m", "rotorlink.flash.image", "stamp", str(elf), "--version", "1.2"],
        capture_output=True, text=True, check=False,
    )
    assert bad.returncode == 1
    assert "expected MAJOR.MINOR.PATCH" in bad.stderr


# ------------------------------------------------------------------ bad input


def test_not_an_image(tmp_path: Path) -> None:
    text = tmp_path / "notes.txt"
    text.write_text("hello\n")
    with pytest.raises(ImageError, match="not an image"):
        load_image(text)
    junk = tmp_path / "junk.bin"
    junk.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ImageError, match=r"no rotorlink image header at offset 0x200"):
        check_image(load_image(junk))
    short = tmp_path / "short.bin"
    short.write_bytes(b"\x00" * 100)
    with pytest.raises(ImageError, match="too short"):
        check_image(load_image(short))
    empty = tmp_path / "empty.bin"
    empty.write_bytes(b"")
    with pytest.raises(ImageError, match="empty file"):
        load_image(empty)
    with pytest.raises(ImageError, match="cannot read image"):
        load_image(tmp_path / "missing.elf")


def test_elf_for_another_architecture(tmp_path: Path) -> None:
    src = tmp_path / "x.c"
    src.write_text("int main(void) { return 0; }\n")
    exe = tmp_path / "host.elf"
    subprocess.run(["gcc", str(src), "-o", str(exe)], check=True)
    with pytest.raises(ImageError, match="not ARM"):
        load_image(exe)
    broken = tmp_path / "broken.elf"
    broken.write_bytes(b"\x7fELF" + b"\x01" * 40)
    with pytest.raises(ImageError, match="not a valid ELF"):
        load_image(broken)


def test_image_for_another_board(tmp_path: Path) -> None:
    elf = build_elf(tmp_path, "other", fill=600, board_id=0x0406)
    with pytest.raises(ImageError, match=r"board id 0x0406, not this board's 0x0405"):
        check_image(load_image(elf))
    with pytest.raises(ImageError, match="board id 0x0406"):
        stamp_file(elf, version=(1, 0, 0))


def test_larger_than_flash(tmp_path: Path, firmware: Builder) -> None:
    blob = bytearray(objcopy(firmware(fill=1000), "bin").read_bytes())
    big = tmp_path / "big.bin"
    big.write_bytes(bytes(blob) + b"\x00" * (FLASH_SIZE + 4 - len(blob)))
    with pytest.raises(ImageError, match=r"holds 1048580 bytes, larger than .* 1048576 bytes"):
        check_image(load_image(big))
    with pytest.raises(ImageError, match="larger than"):
        stamp_file(big)


def test_addresses_outside_flash(tmp_path: Path, firmware: Builder) -> None:
    binary = objcopy(firmware(fill=1000), "bin")
    with pytest.raises(ImageError, match=r"0x20000000-.* outside the flash 0x08000000-0x080FFFFF"):
        check_image(load_image(binary, base=0x20000000))
    with pytest.raises(ImageError, match="outside the flash"):
        check_image(load_image(binary, base=0x080FFF00))
    # a .hex with one record in SRAM besides the flash image
    hexfile = objcopy(firmware(fill=1000), "hex")
    lines = hexfile.read_text().splitlines()
    record = bytes([4, 0x00, 0x10, 0x00, 1, 2, 3, 4])
    cks = (-sum(record)) & 0xFF
    extra = [":020000042000DA", ":" + (record + bytes([cks])).hex().upper()]
    sram_hex = tmp_path / "sram.hex"
    sram_hex.write_text("\n".join(lines[:-1] + extra + lines[-1:]) + "\n")
    with pytest.raises(ImageError, match="0x20000010-0x20000013 lie outside the flash"):
        check_image(load_image(sram_hex))


def test_corrupted_hex_line_is_named(tmp_path: Path, firmware: Builder) -> None:
    lines = objcopy(firmware(fill=3000), "hex").read_text().splitlines()
    n = 7
    bad = lines[n - 1]
    digit = "0" if bad[12] != "0" else "1"
    lines[n - 1] = bad[:12] + digit + bad[13:]  # one data digit changed: checksum fails
    path = tmp_path / "corrupt.hex"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ImageError, match=rf"line {n} has invalid checksum"):
        load_image(path)
    lines[n - 1] = "garbage"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ImageError, match=rf"invalid record at line {n}\b.*garbage"):
        load_image(path)


def test_missing_or_invalid_header(tmp_path: Path, firmware: Builder) -> None:
    good = objcopy(firmware(version=(1, 1, 1), fill=1000), "bin").read_bytes()

    def variant(name: str, patch: dict[int, bytes]) -> Path:
        blob = bytearray(good)
        for off, val in patch.items():
            blob[off : off + len(val)] = val
        p = tmp_path / f"{name}.bin"
        p.write_bytes(bytes(blob))
        return p

    h = HEADER_OFFSET
    cases = {
        "magic": ({h: b"XXXX"}, r"no rotorlink image header .*magic 0x58585858"),
        "hver": ({h + 4: b"\x02\x00"}, "header version 2, this tool reads version 1"),
        "length": ({h + 12: struct.pack("<I", len(good) + 4)}, "header says"),
        "toolong": ({h + 12: struct.pack("<I", FLASH_SIZE + 1)}, "larger than the"),
        "load": ({h + 24: struct.pack("<I", 0x08004000)}, "load address 0x08004000"),
        "reserved": ({h + 11: b"\x01"}, "reserved fields are not 0"),
        "payload": ({len(good) - 3: b"\x00"}, r"image CRC 0x[0-9A-F]{8} does not match"),
    }
    for name, (patch, message) in cases.items():
        with pytest.raises(ImageError, match=message):
            check_image(load_image(variant(name, patch)))
    truncated = tmp_path / "truncated.bin"
    truncated.write_bytes(good[:-16])
    with pytest.raises(ImageError, match="truncated or not stamped"):
        check_image(load_image(truncated))


def test_header_round_trip_and_version_parsing() -> None:
    h = ImageHeader(HEADER_MAGIC, 1, 0x0405, 1, 2, 3, 0, 100, 5, 6, FLASH_BASE, 0)
    assert ImageHeader.unpack(h.pack()) == h
    assert len(h.pack()) == 32
    assert parse_version("10.0.255") == (10, 0, 255)
    for bad in ("1.2", "1.2.3.4", "a.b.c", "1.2.256", ""):
        with pytest.raises(ImageError):
            parse_version(bad)
    with pytest.raises(ImageError, match="needs 32 bytes"):
        ImageHeader.unpack(b"\x00" * 31)
