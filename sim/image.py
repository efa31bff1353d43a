"""The emulated board's flash content: the firmware image the host port's
hal_image_base() shows (header format: protocol/IMAGE.md)."""

from __future__ import annotations

import contextlib
import os
import struct
import zlib
from pathlib import Path

from rotorlink.sim.errors import SimError

HEADER_OFFSET = 0x200
MAGIC = 0x4D494C52  # "RLIM"
BOARD_ID = 0x0405
LOAD_ADDRESS = 0x08000000
FLASH_SIZE = 1024 * 1024
INITIAL_SP = 0x2002_0000  # end of SRAM1+SRAM2 (RM0090 2.3.1)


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
    # a vector table's first two words (initial SP at the top of SRAM, the reset
    # handler in the body, Thumb bit set): a chip, and the emulator, start only
    # from a flash whose vector table is programmed
    struct.pack_into("<II", body, 0, INITIAL_SP, LOAD_ADDRESS + HEADER_OFFSET + 32 + 1)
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


class FlashFile:
    """``--flash FILE``: the board's flash kept in a file across emulator runs.

    A missing FILE is created from the initial content (``--image`` or the
    default image, padded with 0xFF to the 1 MiB flash); an existing one is
    the flash content, byte for byte. Every change the ROM bootloader makes
    is written through at once (``write``), so a run that ends any way at
    all (stopped, killed, a power cut mid-flash) leaves FILE as the flash
    was at that moment.
    """

    def __init__(self, path: Path, fd: int, content: bytes, created: bool) -> None:
        self.path = path
        self.content = content
        self.created = created
        self.writes = 0
        self._fd = fd

    @classmethod
    def open(cls, path: str | Path, initial: bytes | None) -> FlashFile:
        """Opens or creates FILE; ``initial`` is what a new one holds (an
        --image given with an existing FILE is an error: which one to use?)."""
        p = Path(path)
        created = False
        try:
            fd = os.open(p, os.O_RDWR)
        except FileNotFoundError:
            try:
                fd = os.open(p, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
            except OSError as e:
                raise SimError(f"--flash {p}: cannot create the flash file: "
                               f"{e.strerror or e}") from e
            created = True
        except OSError as e:
            raise SimError(f"--flash {p}: cannot open the flash file: {e.strerror or e}") from e
        try:
            if created:
                body = initial if initial is not None else default_image()
                content = body + b"\xff" * (FLASH_SIZE - len(body))
                os.pwrite(fd, content, 0)
            else:
                if initial is not None:
                    raise SimError(f"--flash {p} already holds a flash: --image would replace "
                                   "it; drop --image to keep it, or delete the file to start "
                                   "from the image")
                size = os.fstat(fd).st_size
                if size != FLASH_SIZE:
                    raise SimError(f"--flash {p}: {size} bytes, but a flash file holds exactly "
                                   f"{FLASH_SIZE} (the 1 MiB flash); a firmware .bin goes to "
                                   "--image")
                content = os.pread(fd, FLASH_SIZE, 0)
        except OSError as e:
            os.close(fd)
            raise SimError(f"--flash {p}: cannot {'write' if created else 'read'} the flash "
                           f"file: {e.strerror or e}") from e
        except BaseException:
            os.close(fd)
            if created:
                with contextlib.suppress(OSError):
                    p.unlink()
            raise
        return cls(p, fd, content, created)

    def write(self, offset: int, data: bytes) -> None:
        """One change of the flash (an erased sector, a programmed block)."""
        os.pwrite(self._fd, data, offset)
        self.writes += 1

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
