"""Firmware images: read ``.bin``, ``.hex`` and ``.elf``, check the rotorlink
header of ``protocol/IMAGE.md``, and stamp it after linking.

An image is a set of byte segments at flash addresses. Reading:

* ``.elf``: every ``PT_LOAD`` program header with file bytes, placed at its
  *physical* address ``p_paddr`` (the load address; ``.data`` is stored in
  flash after ``.text`` and copied to RAM at start), ``p_filesz`` bytes;
* ``.hex``: Intel HEX records (``intelhex``); a bad record is reported with
  its line number;
* ``.bin``: raw bytes at a base address (``0x08000000`` unless told).

The *image bytes* are the span from the lowest to the highest address with
gaps filled with ``0xFF`` (erased flash), which is exactly what the flash
holds after programming, so the CRC the build computes is the CRC the
firmware computes over its own flash at boot. (``objcopy -O binary`` fills
gaps with zeros unless given ``--gap-fill 0xff``; a ``.bin`` made without it
fails the CRC check here, loudly.)

The header (32 bytes at image offset ``0x200``, all little-endian)::

    0  u32 magic 0x4D494C52 ("RLIM")    16 u32 CRC-32 (zlib), this field as 0
    4  u16 header version, 1            20 u32 build id
    6  u16 board id, 0x0405             24 u32 load address, 0x08000000
    8  u8  fw_major, minor, patch       28 u32 reserved, 0
    11 u8  reserved, 0
    12 u32 length of the image in bytes from its start

``stamp`` rewrites exactly these header bytes and nothing else in the file:

* offsets 8-10 (version), only when a version is given;
* offsets 12-15 (length) with the image span in bytes;
* offsets 20-23 (build id) with the given id, or by default the CRC-32 of the
  image bytes with the length and version filled in and the CRC and build-id
  fields read as 0 (so the id names the content and is reproducible);
* offsets 24-27 (load address) with the image's base address;
* offsets 16-19 (CRC) last, the zlib CRC-32 of the ``length`` image bytes with
  this field read as 0.

The magic, header version and board id must already be there (the firmware's
linker places the header with them, the rest zero); stamp refuses a file
without them rather than inventing a header. In an ELF the bytes are
rewritten in the file at the offset of the loadable segment that holds
``0x08000200``, so section contents and ``objcopy`` output agree with it; in a
``.hex`` the affected records are rewritten (the start address record kept);
in a ``.bin`` the bytes at file offset ``0x200``.

Command line::

    python -m rotorlink.flash.image stamp build/fw.elf --version 1.2.3 [--build-id 0x1234abcd]
    python -m rotorlink.flash.image show build/fw.bin
"""

from __future__ import annotations

import argparse
import io
import struct
import sys
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from rotorlink.flash.errors import ImageError

# STM32F405 main flash: 1 MiB at 0x08000000 (RM0090 rev 19, section 3.3,
# table 5 "Flash module organization (STM32F40x and STM32F41x)", p. 75).
FLASH_BASE = 0x0800_0000
FLASH_SIZE = 0x10_0000
FLASH_END = FLASH_BASE + FLASH_SIZE

HEADER_OFFSET = 0x200
HEADER_SIZE = 32
HEADER_MAGIC = 0x4D49_4C52  # "RLIM" little-endian
HEADER_VERSION = 1
BOARD_ID = 0x0405  # catalogue.toml [protocol] board_id; tests/flash checks they agree
CRC_FIELD_OFFSET = 16

_HEADER = struct.Struct("<IHHBBBBIIIII")
assert _HEADER.size == HEADER_SIZE

_ELF_MAGIC = b"\x7fELF"
_PT_LOAD = "PT_LOAD"


@dataclass(frozen=True)
class ImageHeader:
    """The 32-byte rotorlink image header (protocol/IMAGE.md)."""

    magic: int
    header_version: int
    board_id: int
    fw_major: int
    fw_minor: int
    fw_patch: int
    reserved0: int
    length: int
    crc: int
    build_id: int
    load_address: int
    reserved1: int

    @classmethod
    def unpack(cls, raw: bytes) -> ImageHeader:
        if len(raw) != HEADER_SIZE:
            raise ImageError(f"image header needs {HEADER_SIZE} bytes, got {len(raw)}")
        return cls(*_HEADER.unpack(raw))

    def pack(self) -> bytes:
        return _HEADER.pack(
            self.magic,
            self.header_version,
            self.board_id,
            self.fw_major,
            self.fw_minor,
            self.fw_patch,
            self.reserved0,
            self.length,
            self.crc,
            self.build_id,
            self.load_address,
            self.reserved1,
        )

    @property
    def version(self) -> tuple[int, int, int]:
        return (self.fw_major, self.fw_minor, self.fw_patch)

    @property
    def version_str(self) -> str:
        return "{}.{}.{}".format(*self.version)


@dataclass(frozen=True)
class Segment:
    """Bytes to be placed at a flash address."""

    address: int
    data: bytes

    @property
    def end(self) -> int:
        return self.address + len(self.data)


@dataclass(frozen=True)
class FirmwareImage:
    """An image as loaded from a file: sorted, non-overlapping segments."""

    source: str
    format: str  # "elf", "hex" or "bin"
    segments: tuple[Segment, ...]

    @property
    def base(self) -> int:
        return self.segments[0].address

    @property
    def end(self) -> int:
        return max(s.end for s in self.segments)

    @property
    def span(self) -> int:
        return self.end - self.base

    def contiguous(self) -> bytes:
        """The image bytes from ``base`` to ``end``, gaps as erased flash (0xFF)."""
        buf = bytearray(b"\xff" * self.span)
        for seg in self.segments:
            off = seg.address - self.base
            buf[off : off + len(seg.data)] = seg.data
        return bytes(buf)

    def header(self) -> ImageHeader:
        """The header at ``base + 0x200``; ImageError if the image is too short."""
        data = self.contiguous()
        if len(data) < HEADER_OFFSET + HEADER_SIZE:
            raise ImageError(
                f"{self.source}: {len(data)} bytes is too short to hold the rotorlink image "
                f"header at offset 0x{HEADER_OFFSET:X}: not a rotorlink image"
            )
        return ImageHeader.unpack(data[HEADER_OFFSET : HEADER_OFFSET + HEADER_SIZE])


def image_crc(data: bytes) -> int:
    """zlib CRC-32 of image bytes with the header's CRC field read as 0."""
    field = HEADER_OFFSET + CRC_FIELD_OFFSET
    if len(data) < field + 4:
        raise ImageError(f"{len(data)} bytes is too short to hold the image header")
    crc = zlib.crc32(data[:field])
    crc = zlib.crc32(b"\x00\x00\x00\x00", crc)
    return zlib.crc32(data[field + 4 :], crc)


# ---------------------------------------------------------------- reading


def _merge(source: str, fmt: str, pieces: list[Segment]) -> FirmwareImage:
    pieces = [p for p in pieces if p.data]
    if not pieces:
        raise ImageError(f"{source}: no loadable bytes in the file: not a firmware image")
    pieces.sort(key=lambda s: s.address)
    merged: list[Segment] = [pieces[0]]
    for seg in pieces[1:]:
        last = merged[-1]
        if seg.address < last.end:
            raise ImageError(
                f"{source}: segments overlap at 0x{seg.address:08X} "
                f"(0x{last.address:08X}-0x{last.end - 1:08X} and 0x{seg.address:08X}-"
                f"0x{seg.end - 1:08X})"
            )
        if seg.address == last.end:
            merged[-1] = Segment(last.address, last.data + seg.data)
        else:
            merged.append(seg)
    return FirmwareImage(source=source, format=fmt, segments=tuple(merged))


def _read_elf(path: Path, raw: bytes) -> FirmwareImage:
    from elftools.common.exceptions import ELFError
    from elftools.elf.elffile import ELFFile

    try:
        elf = ELFFile(io.BytesIO(raw))
        pieces = []
        for seg in elf.iter_segments():
            if seg["p_type"] != _PT_LOAD or seg["p_filesz"] == 0:
                continue
            pieces.append(Segment(int(seg["p_paddr"]), bytes(seg.data()[: seg["p_filesz"]])))
    except (ELFError, struct.error, ValueError) as exc:
        raise ImageError(f"{path}: not a valid ELF file: {exc}") from exc
    if elf.get_machine_arch() != "ARM":
        raise ImageError(
            f"{path}: ELF for {elf.get_machine_arch()}, not ARM: not an STM32F405 image"
        )
    return _merge(str(path), "elf", pieces)


def _read_hex(path: Path, raw: bytes) -> FirmwareImage:
    from intelhex import HexReaderError, IntelHex

    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ImageError(f"{path}: line {line}: not ASCII: not an Intel HEX file") from exc
    ih = IntelHex()
    try:
        ih.loadhex(io.StringIO(text))
    except HexReaderError as exc:
        # intelhex names the line (1-based) in its message; say which record it was
        line_no = getattr(exc, "line", None)
        where = ""
        if isinstance(line_no, int) and line_no > 0:
            lines = text.splitlines()
            if line_no <= len(lines):
                where = f" ({lines[line_no - 1].strip()[:60]!r})"
        raise ImageError(f"{path}: corrupted Intel HEX: {exc}{where}") from exc
    pieces = [Segment(lo, ih.tobinstr(start=lo, end=hi - 1)) for lo, hi in ih.segments()]
    return _merge(str(path), "hex", pieces)


def load_image(path: str | Path, base: int | None = None) -> FirmwareImage:
    """Read an image file; the format comes from its content and suffix.

    ``base`` is the flash address of a ``.bin`` file's first byte (default
    ``0x08000000``); it is refused for ``.elf`` and ``.hex``, which carry
    their own addresses.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ImageError(f"cannot read image {p}: {exc.strerror or exc}") from exc
    suffix = p.suffix.lower()
    if raw.startswith(_ELF_MAGIC):
        fmt = "elf"
    elif suffix in (".hex", ".ihex", ".ihx"):
        fmt = "hex"
    elif suffix == ".bin":
        fmt = "bin"
    elif raw.lstrip()[:1] == b":":
        fmt = "hex"
    else:
        raise ImageError(
            f"{p}: not an image: expected an ELF file, an Intel HEX file (.hex) or a raw "
            f"binary (.bin)"
        )
    if fmt != "bin" and base is not None:
        raise ImageError(f"{p}: a base address applies only to .bin files; {fmt} carries its own")
    if fmt == "elf":
        return _read_elf(p, raw)
    if fmt == "hex":
        return _read_hex(p, raw)
    start = FLASH_BASE if base is None else base
    if not raw:
        raise ImageError(f"{p}: empty file: not a firmware image")
    return FirmwareImage(source=str(p), format="bin", segments=(Segment(start, raw),))


# ---------------------------------------------------------------- checking


def check_layout(image: FirmwareImage) -> None:
    """Size within the 1 MiB flash and every byte inside 0x08000000-0x080FFFFF."""
    total = sum(len(s.data) for s in image.segments)
    if total > FLASH_SIZE:
        raise ImageError(
            f"{image.source}: image holds {total} bytes, larger than the STM32F405's "
            f"{FLASH_SIZE} bytes (1 MiB) of flash"
        )
    for seg in image.segments:
        if seg.address < FLASH_BASE or seg.end > FLASH_END:
            raise ImageError(
                f"{image.source}: bytes at 0x{seg.address:08X}-0x{seg.end - 1:08X} lie outside "
                f"the flash 0x{FLASH_BASE:08X}-0x{FLASH_END - 1:08X}"
            )
    if image.base != FLASH_BASE:
        raise ImageError(
            f"{image.source}: image starts at 0x{image.base:08X}, but the STM32F405 boots "
            f"from 0x{FLASH_BASE:08X}: the image must start there"
        )


def check_header(header: ImageHeader, source: str = "image") -> None:
    """Magic, header version, board id and reserved fields of a header."""
    if header.magic != HEADER_MAGIC:
        raise ImageError(
            f"{source}: no rotorlink image header at offset 0x{HEADER_OFFSET:X} (magic "
            f"0x{header.magic:08X}, expected 0x{HEADER_MAGIC:08X} 'RLIM')"
        )
    if header.header_version != HEADER_VERSION:
        raise ImageError(
            f"{source}: image header version {header.header_version}, this tool reads "
            f"version {HEADER_VERSION}"
        )
    if header.board_id != BOARD_ID:
        raise ImageError(
            f"{source}: image is for board id 0x{header.board_id:04X}, not this board's "
            f"0x{BOARD_ID:04X} (rotorlink-f405)"
        )
    if header.reserved0 != 0 or header.reserved1 != 0:
        raise ImageError(f"{source}: image header reserved fields are not 0: invalid header")


def check_image(image: FirmwareImage) -> ImageHeader:
    """Everything the flasher checks before touching a board; returns the header."""
    check_layout(image)
    header = image.header()
    check_header(header, image.source)
    if header.length == 0 and header.crc == 0:
        raise ImageError(
            f"{image.source}: image header not stamped (length and CRC are 0): run "
            f"`python -m rotorlink.flash.image stamp {image.source}`"
        )
    if header.length > FLASH_SIZE:
        raise ImageError(
            f"{image.source}: header length {header.length} is larger than the "
            f"{FLASH_SIZE}-byte flash"
        )
    if header.length != image.span:
        raise ImageError(
            f"{image.source}: header says {header.length} bytes, the file holds {image.span} "
            f"(from 0x{image.base:08X}): image truncated or not stamped after linking"
        )
    if header.load_address != image.base:
        raise ImageError(
            f"{image.source}: header load address 0x{header.load_address:08X} differs from "
            f"the image's 0x{image.base:08X}"
        )
    crc = image_crc(image.contiguous())
    if crc != header.crc:
        raise ImageError(
            f"{image.source}: image CRC 0x{crc:08X} does not match the header's "
            f"0x{header.crc:08X}: the file is corrupted or was changed after stamping"
        )
    return header


# ---------------------------------------------------------------- stamping


def stamped_header(
    data: bytes,
    base: int,
    version: tuple[int, int, int] | None = None,
    build_id: int | None = None,
) -> ImageHeader:
    """The header ``stamp`` writes for contiguous image bytes ``data`` at ``base``."""
    if len(data) < HEADER_OFFSET + HEADER_SIZE:
        raise ImageError(
            f"image of {len(data)} bytes is too short to hold the header at 0x{HEADER_OFFSET:X}"
        )
    header = ImageHeader.unpack(data[HEADER_OFFSET : HEADER_OFFSET + HEADER_SIZE])
    check_header(header)
    if len(data) > FLASH_SIZE:
        raise ImageError(f"image of {len(data)} bytes is larger than the {FLASH_SIZE}-byte flash")
    if version is not None:
        for part in version:
            if not 0 <= part <= 255:
                raise ImageError(f"version {version}: each part must be 0-255")
        header = replace(header, fw_major=version[0], fw_minor=version[1], fw_patch=version[2])
    header = replace(header, length=len(data), load_address=base, crc=0, build_id=0)
    if build_id is None:
        build_id = image_crc(_with_header(data, header))
    if not 0 <= build_id <= 0xFFFF_FFFF:
        raise ImageError(f"build id 0x{build_id:X} does not fit in 32 bits")
    header = replace(header, build_id=build_id)
    return replace(header, crc=image_crc(_with_header(data, header)))


def _with_header(data: bytes, header: ImageHeader) -> bytes:
    return data[:HEADER_OFFSET] + header.pack() + data[HEADER_OFFSET + HEADER_SIZE :]


def _elf_file_offset(raw: bytes, address: int, size: int, source: str) -> int:
    from elftools.elf.elffile import ELFFile

    elf = ELFFile(io.BytesIO(raw))
    for seg in elf.iter_segments():
        if seg["p_type"] != _PT_LOAD:
            continue
        start = int(seg["p_paddr"])
        if start <= address and address + size <= start + int(seg["p_filesz"]):
            return int(seg["p_offset"]) + (address - start)
    raise ImageError(f"{source}: no loadable segment holds the header at 0x{address:08X}")


def stamp_file(
    path: str | Path,
    version: tuple[int, int, int] | None = None,
    build_id: int | None = None,
    output: str | Path | None = None,
    base: int | None = None,
) -> ImageHeader:
    """Stamp the header of an ``.elf``, ``.hex`` or ``.bin`` (in place unless ``output``).

    Returns the header written. The result passes :func:`check_image`.
    """
    src = Path(path)
    dst = Path(output) if output is not None else src
    image = load_image(src, base=base)
    check_layout(image)
    data = image.contiguous()
    header = stamped_header(data, image.base, version, build_id)
    packed = header.pack()
    header_addr = image.base + HEADER_OFFSET
    raw = bytearray(src.read_bytes())
    if image.format == "elf":
        off = _elf_file_offset(bytes(raw), header_addr, HEADER_SIZE, str(src))
        raw[off : off + HEADER_SIZE] = packed
        dst.write_bytes(bytes(raw))
    elif image.format == "bin":
        raw[HEADER_OFFSET : HEADER_OFFSET + HEADER_SIZE] = packed
        dst.write_bytes(bytes(raw))
    else:
        from intelhex import IntelHex

        ih = IntelHex()
        ih.loadhex(io.StringIO(raw.decode("ascii")))
        present = ih.todict()
        for i, b in enumerate(packed):
            if header_addr + i not in present:
                raise ImageError(f"{src}: header byte 0x{header_addr + i:08X} missing")
            ih[header_addr + i] = b
        out = io.StringIO()
        ih.write_hex_file(out)
        dst.write_text(out.getvalue(), encoding="ascii")
    check_image(load_image(dst, base=base))
    return header


# ---------------------------------------------------------------- CLI


def parse_version(text: str) -> tuple[int, int, int]:
    parts = text.split(".")
    if len(parts) != 3 or not all(p.isdigit() for p in parts):
        raise ImageError(f"version {text!r}: expected MAJOR.MINOR.PATCH, e.g. 1.2.3")
    major, minor, patch = (int(p) for p in parts)
    for part in (major, minor, patch):
        if part > 255:
            raise ImageError(f"version {text!r}: each part must be 0-255")
    return (major, minor, patch)


def parse_int(text: str) -> int:
    try:
        return int(text, 0)
    except ValueError as exc:
        raise ImageError(f"{text!r} is not a number (use 0x... for hex)") from exc


def describe(image: FirmwareImage, header: ImageHeader) -> str:
    return (
        f"{image.source}: {image.format}, {image.span} bytes at 0x{image.base:08X}, "
        f"firmware {header.version_str}, build id 0x{header.build_id:08X}, "
        f"CRC 0x{header.crc:08X}, board 0x{header.board_id:04X}"
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m rotorlink.flash.image", description="rotorlink firmware image header"
    )
    sub = parser.add_subparsers(dest="cmd", required=True)
    st = sub.add_parser("stamp", help="fill length, CRC, version and build id after linking")
    st.add_argument("file", help=".elf, .hex or .bin")
    st.add_argument("--version", dest="fw_version", help="MAJOR.MINOR.PATCH (default: keep)")
    st.add_argument("--build-id", help="32-bit build id (default: CRC of the content)")
    st.add_argument("--base", help=".bin only: flash address of the first byte")
    st.add_argument("-o", "--output", help="write here instead of in place")
    sh = sub.add_parser("show", help="check an image and print its header")
    sh.add_argument("file")
    sh.add_argument("--base", help=".bin only: flash address of the first byte")
    args = parser.parse_args(argv)
    try:
        base = parse_int(args.base) if args.base is not None else None
        if args.cmd == "stamp":
            version = parse_version(args.fw_version) if args.fw_version else None
            build_id = parse_int(args.build_id) if args.build_id is not None else None
            stamp_file(args.file, version, build_id, args.output, base)
            out = args.output or args.file
            image = load_image(out, base=base)
            print("stamped " + describe(image, image.header()))
        else:
            image = load_image(args.file, base=base)
            print(describe(image, check_image(image)))
    except ImageError as exc:
        print(f"rotorlink: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
