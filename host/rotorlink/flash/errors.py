"""The flasher's exception tree, rooted at :class:`rotorlink.errors.RotorlinkError`.

``FlashError`` is the root of this package. Errors about the file come
before anything touches a board (:class:`ImageError`); errors about the
conversation with the ROM bootloader are :class:`BootloaderError`; a
read-back that differs from the image is :class:`VerifyError`.
"""

from __future__ import annotations

from rotorlink.errors import RotorlinkError


class FlashError(RotorlinkError):
    """Root of every error rotorlink.flash raises on purpose."""


class ImageError(FlashError):
    """The file is not a usable rotorlink image (format, addresses, header, CRC)."""


class BootloaderError(FlashError):
    """The STM32 ROM bootloader did not behave as AN3155 specifies."""


class NoSyncError(BootloaderError):
    """Nothing answered the 0x7F autobaud sync: the board is not in its bootloader."""


class NackError(BootloaderError):
    """The bootloader kept refusing (NACK 0x1F) a command after every retry."""


class ChipMismatchError(BootloaderError):
    """GET ID returned another product id than the STM32F405's 0x413."""


class EnterBootloaderError(FlashError):
    """The running firmware could not be sent to its bootloader (e.g. it is armed)."""


class BoardArmedError(EnterBootloaderError):
    """The firmware refused REBOOT to bootloader because the board is armed."""


class OtherCatalogueError(EnterBootloaderError):
    """The firmware speaks another protocol catalogue: no session, so no REBOOT."""


class VerifyError(FlashError):
    """Read-back differs from the image; ``address`` is the first bad byte."""

    def __init__(self, address: int, expected: int, actual: int) -> None:
        self.address = address
        self.expected = expected
        self.actual = actual
        super().__init__(
            f"verify failed at 0x{address:08X}: wrote 0x{expected:02X}, read back 0x{actual:02X}"
        )


class PostFlashError(FlashError):
    """After GO the board did not come back running the image just written."""
