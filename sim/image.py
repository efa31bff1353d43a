"""The emulated board's flash content: the firmware image the host port's
hal_image_base() shows (header format: protocol/IMAGE.md)."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

from rotorlink.sim.errors import SimError

HEADER_OFFSET = 0x200
MAGIC = 0x4D494C52  # "RLIM"
BOARD_ID = 0x0405
LOAD_ADDRESS = 0x08000000
FLASH_SIZE = 1024 * 1024


def stamp(body: bytes, version: tuple[int, int, int], build_id: int) -> bytes:
    """``body`` with a valid 32-byte header at 0x200 (IMAGE.md), CRC included."""
    if len(body) < HEADER_OFFSET + 32:
        body = body + b"\xff" * (HEADER_OFFSET + 32 - len(body))
    length = len(body)
    header = struct.pack("<IHHBBBBIIIII", MAGIC, 1, BOARD_ID, *version, 0, length, 0,
                         build_id, LOAD_ADDRESS, 0)
    img = bytearray(body)
    img[HEADER_OFFSET:HEADER_OFFSET + 32] = header
    crc = zlib.crc32(bytes(img))  # CRC field still 0
    struct.pack_into("<I", img, HEADER_OFFSET + 16, crc)
    return bytes(img)


def default_image(version: tuple[int, int, int] = (0, 1, 0)) -> bytes:
    """What the emulator boots without --image: a stamped image of the
    emulator build (vector table area, header, and a body identifying it),
    so the firmware's self-check reports VALID."""
    body = bytearray(b"\xff" * HEADER_OFFSET)
    body += b"\0" * 32
    body += b"rotorlink host-emulator image\0".ljust(224, b"\0")
    build_id = zlib.crc32(b"rotorlink-sim %d.%d.%d" % version)
    return stamp(bytes(body), version, build_id)


def read_image(path: str | Path) -> bytes:
    """A raw .bin image for --image (loaded at 0x08000000)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise SimError(f"{p}: cannot read the image: {e.strerror or e}") from e
    if len(data) > FLASH_SIZE:
        raise SimError(f"{p}: {len(data)} bytes do not fit the 1 MiB flash")
    if not data:
        raise SimError(f"{p}: the image is empty")
    return data


def header_version(data: bytes) -> tuple[int, int, int] | None:
    """fw version of a header at 0x200, or None when there is none."""
    if len(data) < HEADER_OFFSET + 32:
        return None
    magic, = struct.unpack_from("<I", data, HEADER_OFFSET)
    if magic != MAGIC:
        return None
    return data[HEADER_OFFSET + 8], data[HEADER_OFFSET + 9], data[HEADER_OFFSET + 10]
