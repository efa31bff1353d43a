"""Flashing the rotorlink board through the STM32F405 ROM bootloader (AN3155).

Library first (esptool style): :func:`rotorlink.flash.image.load_image` and
:func:`~rotorlink.flash.image.check_image` read and check an image file;
``rotorlink.flash.flasher.flash_image`` puts it on a board. The CLI
(``rotorlink flash``) only parses arguments and calls these.
"""

from rotorlink.flash.errors import (
    BoardArmedError,
    BootloaderError,
    ChipMismatchError,
    EnterBootloaderError,
    FlashError,
    ImageError,
    NackError,
    NoSyncError,
    OtherCatalogueError,
    PostFlashError,
    VerifyError,
)

# rotorlink.flash.image is loaded on first use, not here: it is also run as
# `python -m rotorlink.flash.image`, which must not find it imported already.
_LAZY = {
    "FirmwareImage": "rotorlink.flash.image",
    "ImageHeader": "rotorlink.flash.image",
    "check_image": "rotorlink.flash.image",
    "load_image": "rotorlink.flash.image",
    "stamp_file": "rotorlink.flash.image",
    "FlashResult": "rotorlink.flash.flasher",
    "flash_image": "rotorlink.flash.flasher",
}


def __getattr__(name: str) -> object:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'rotorlink.flash' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(module), name)


__all__ = [
    "BoardArmedError",
    "BootloaderError",
    "ChipMismatchError",
    "EnterBootloaderError",
    "FirmwareImage",
    "FlashError",
    "FlashResult",
    "ImageError",
    "ImageHeader",
    "NackError",
    "NoSyncError",
    "OtherCatalogueError",
    "PostFlashError",
    "VerifyError",
    "check_image",
    "flash_image",
    "load_image",
    "stamp_file",
]
