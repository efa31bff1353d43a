"""Put an image on a board: check, enter the ROM bootloader, erase, write,
verify, GO, and confirm the board runs what was written.

Library first (the CLI only calls these)::

    from rotorlink.flash.flasher import flash_image
    result = flash_image("build/fw.elf", "/dev/ttyUSB0")
    print(result.header.version_str, result.write_rate)

Entering the bootloader (``enter=``):

* ``"auto"`` (default): a ROM that already answers the sync is used as it
  is (recovery after an interrupted flash); a silent line is resynced (a ROM
  stuck inside an interrupted command); a line carrying telemetry is a
  running firmware, which gets REBOOT to bootloader over the protocol;
* ``"reboot"``: only the protocol's REBOOT (refused while armed);
* ``"lines"``: the adapter's DTR drives BOOT0 and RTS drives NRST (asserted
  = BOOT0 high / NRST low; ``invert_lines`` for the opposite wiring);
* ``"bootloader"``: the board is already in its ROM bootloader.

The flash is written in 256-byte blocks, the one holding the image header
first (see :func:`write_order`: what a power cut mid-flash leaves); blocks
that are all 0xFF are not sent (the sector erase left them so) but are
verified like every other.
Only the sectors the image touches are erased.
"""

from __future__ import annotations

import logging
import os
import stat
import termios
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import serial

from rotorlink.board import BoardInfo, connect
from rotorlink.errors import BoardLost, CommandRefused, CommandTimeout, LinkLost, RotorlinkError
from rotorlink.flash.an3155 import BLOCK, ENTER_ADVICE, Bootloader
from rotorlink.flash.errors import (
    BoardArmedError,
    EnterBootloaderError,
    FlashError,
    NoSyncError,
    OtherCatalogueError,
    PostFlashError,
    VerifyError,
)
from rotorlink.flash.image import (
    FLASH_BASE,
    HEADER_OFFSET,
    FirmwareImage,
    ImageHeader,
    check_image,
    load_image,
)
from rotorlink.protocol import Encoder
from rotorlink.protocol._catalogue import CATALOGUE
from rotorlink.protocol.errors import CatalogueMismatch

log = logging.getLogger("rotorlink.flash")

#: The ROM bootloader's line: it autobauds up to 115200 on the F4 (AN2606,
#: USART bootloader: 1200-115200 baud), 8 data bits, even parity, 1 stop bit.
BOOTLOADER_BAUD = 115200
#: The bootloader port's read timeout: the client polls with its own deadlines.
PORT_READ_TIMEOUT = 0.02
#: The firmware's protocol link (protocol/SPEC.md section 5).
PROTOCOL_BAUD = 921600

#: (start address, size) of the STM32F405's flash sectors 0-11 (RM0090
#: rev 19, 3.3, table 5): four of 16 KiB, one of 64 KiB, seven of 128 KiB.
SECTORS: tuple[tuple[int, int], ...] = tuple(
    [(FLASH_BASE + i * 0x4000, 0x4000) for i in range(4)]
    + [(FLASH_BASE + 0x1_0000, 0x1_0000)]
    + [(FLASH_BASE + 0x2_0000 * (i - 4), 0x2_0000) for i in range(5, 12)]
)

ENTER_MODES = ("auto", "reboot", "lines", "bootloader")

#: How the written bytes are checked: "readback" reads every block back
#: through READ MEMORY and names the first bad address (the default: it needs
#: nothing from the image); "boot-crc" trusts the firmware's own CRC-32 check
#: of its whole image at boot, reported in HELLO.image_state after GO, with
#: the build id and version (half the line traffic, but a corrupted image
#: that does not start needs BOOT0 to recover, and no address is named);
#: "none" checks nothing beyond the bootloader's ACKs.
VERIFY_MODES = ("readback", "boot-crc", "none")

Progress = Callable[[str, int, int], None]
"""progress(phase, done, total): phase is "erase", "write" or "verify"; bytes
(sectors for erase)."""


def sectors_for(image: FirmwareImage) -> list[int]:
    """The sector numbers the image's bytes touch, ascending."""
    needed = []
    for i, (start, size) in enumerate(SECTORS):
        end = start + size
        if any(seg.address < end and seg.end > start for seg in image.segments):
            needed.append(i)
    return needed


@dataclass(frozen=True)
class Block:
    address: int
    data: bytes


def blocks_for(image: FirmwareImage) -> list[Block]:
    """The image in 256-byte blocks aligned to the image base, padded to 4 bytes."""
    data = image.contiguous()
    out = []
    for off in range(0, len(data), BLOCK):
        chunk = data[off : off + BLOCK]
        if len(chunk) % 4:
            chunk += b"\xff" * (4 - len(chunk) % 4)
        out.append(Block(image.base + off, chunk))
    return out


@dataclass(frozen=True)
class FlashResult:
    """What flash_image did, with timings for the throughput figure."""

    header: ImageHeader
    image_bytes: int
    bytes_sent: int
    sectors: tuple[int, ...]
    # "fresh", "synced", "recovered" (the ROM state found), "reboot", "reboot-unacked"
    # (REBOOT's ACK never came, and the ROM answered) or "lines"
    entered: str
    erase_s: float
    write_s: float
    verify_s: float  # read-back time, or GO to confirmed HELLO for "boot-crc"
    board: BoardInfo | None  # what HELLO said after GO (None without the check)
    verify: str = "readback"

    @property
    def write_rate(self) -> float:
        """Image bytes written per second (write phase only)."""
        return self.image_bytes / self.write_s if self.write_s else 0.0

    @property
    def write_verify_rate(self) -> float:
        """Image bytes written and verified per second (write + verify phases)."""
        t = self.write_s + self.verify_s
        return self.image_bytes / t if t else 0.0


# ---------------------------------------------------------------- ports


def is_pty(path: str) -> bool:
    """True for a Unix98 pseudo-terminal slave (/dev/pts/N, majors 136-143)."""
    try:
        st = os.stat(path)
    except OSError:
        return False
    return stat.S_ISCHR(st.st_mode) and 136 <= os.major(st.st_rdev) <= 143


def open_bootloader_port(url: str, baudrate: int = BOOTLOADER_BAUD) -> serial.SerialBase:
    """Open ``url`` at the ROM's line settings: 8 data bits, even parity, 1 stop bit.

    A Linux pty has no parity: the kernel clears PARENB and, once the pty
    has been configured, refuses the request with EINVAL. There (only there:
    the emulator, which cannot observe parity) the port is opened 8N1. A real
    adapter must run 8E1 or the ROM ignores every byte.
    """
    settings: dict[str, Any] = {
        "baudrate": baudrate,
        "bytesize": serial.EIGHTBITS,
        "stopbits": serial.STOPBITS_ONE,
        "timeout": PORT_READ_TIMEOUT,
        "write_timeout": 5.0,
    }
    try:
        if "://" in url:
            return serial.serial_for_url(url, parity=serial.PARITY_EVEN, **settings)
        try:
            return serial.Serial(url, parity=serial.PARITY_EVEN, exclusive=True, **settings)
        except (serial.SerialException, termios.error) as exc:
            if not is_pty(url):
                raise
            log.debug("%s is a pty, which has no parity (%s): opening 8N1", url, exc)
            return serial.Serial(url, parity=serial.PARITY_NONE, exclusive=True, **settings)
    except (serial.SerialException, termios.error, OSError, ValueError) as exc:
        raise FlashError(f"cannot open {url} for the bootloader ({baudrate} 8E1): {exc}") from exc


@dataclass(frozen=True)
class Reboot:
    """What sending REBOOT(BOOTLOADER) gave: the firmware's HELLO (None for
    firmware of another catalogue, sent the frozen frame without a session)
    and whether its ACK came back."""

    info: BoardInfo | None
    acked: bool


#: Background TIMESYNC interval for the REBOOT session: never, in effect. A
#: TIMESYNC sent while the REBOOT's ACK is awaited would reach the ROM.
_NO_BACKGROUND_SYNC_S = 3600.0


def reboot_to_bootloader(
    url: str, baudrate: int = PROTOCOL_BAUD, timeout: float = 1.0
) -> Reboot:
    """Send REBOOT(BOOTLOADER) to the running firmware.

    EnterBootloaderError if the board refuses (armed) or nothing answers the
    handshake. A REBOOT whose ACK does not come is not an error here: the
    board may have reset before its ACK got out (or the ACK was lost on the
    line), so the caller looks for the ROM (``acked`` False) before it gives up.
    """
    try:
        board = connect(url, baudrate=baudrate, timeout=timeout,
                        sync_interval=_NO_BACKGROUND_SYNC_S)
    except CatalogueMismatch as exc:
        # REBOOT needs no session and its id and layout are frozen (SPEC.md
        # 3.3), so firmware of any catalogue understands this one frame.
        log.warning("%s; sending the frozen REBOOT to bootloader without a session", exc)
        send_frozen_reboot(url, baudrate)
        return Reboot(None, acked=False)
    except RotorlinkError as exc:
        raise EnterBootloaderError(
            f"no rotorlink firmware answers on {url} ({exc}); " + ENTER_ADVICE
        ) from exc
    acked = True
    try:
        info = board.info
        try:
            board.reboot("BOOTLOADER")
        except CommandRefused as exc:
            if exc.error_name == "REFUSED_SAFETY" and exc.detail_name == "ARMED":
                raise BoardArmedError(
                    "the board is armed and refuses REBOOT to bootloader: disarm it "
                    "(stop the bench run or `rotorlink` session that armed it) and retry"
                ) from exc
            raise EnterBootloaderError(f"the board refused REBOOT to bootloader: {exc}") from exc
        except (CommandTimeout, BoardLost, LinkLost) as exc:
            log.info("REBOOT to bootloader got no ACK (%s): looking for the ROM", exc)
            acked = False
        except RotorlinkError as exc:
            raise EnterBootloaderError(f"REBOOT to bootloader failed: {exc}") from exc
    finally:
        # No DISARM on the way out: those bytes would go to the ROM's autobaud.
        board.close(disarm=False)
    return Reboot(info, acked)


def send_frozen_reboot(url: str, baudrate: int = PROTOCOL_BAUD) -> None:
    """Send REBOOT(BOOTLOADER) as a bare frame, for firmware we cannot open a session with."""
    frame = b"\x00" + Encoder().encode(
        "REBOOT",
        mode=CATALOGUE["enum"]["reboot_mode"]["BOOTLOADER"],
        magic=CATALOGUE["protocol"]["reboot_magic"],
    )
    try:
        if "://" in url:
            port = serial.serial_for_url(url, baudrate=baudrate, timeout=0.5)
        else:
            port = serial.Serial(url, baudrate=baudrate, timeout=0.5, exclusive=True)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise EnterBootloaderError(f"cannot open {url} to send REBOOT: {exc}") from exc
    try:
        port.write(frame)
        port.flush()
        time.sleep(0.05)  # the board ACKs (in its own catalogue) and resets
    except (serial.SerialException, OSError) as exc:
        raise EnterBootloaderError(f"cannot send REBOOT on {url}: {exc}") from exc
    finally:
        port.close()


def _other_catalogue_no_rom(url: str) -> OtherCatalogueError:
    return OtherCatalogueError(
        f"the board on {url} runs firmware of another protocol catalogue; the frozen REBOOT "
        f"to bootloader was sent without a session but no ROM bootloader answered, so enter "
        f"it with BOOT0: `--enter lines` if DTR/RTS are wired, or hold BOOT0 high, press "
        f"reset and use `--enter bootloader`"
    )


def pulse_lines(port: serial.SerialBase, invert: bool = False) -> None:
    """BOOT0 high (DTR), NRST pulsed low (RTS), then NRST released: the ROM runs."""
    on, off = (not invert), invert
    try:
        port.dtr = on  # BOOT0 high
        port.rts = on  # NRST low
        time.sleep(0.05)
        port.rts = off  # NRST released: the chip boots its ROM (BOOT0 = 1)
        time.sleep(0.1)
    except (serial.SerialException, OSError) as exc:
        raise EnterBootloaderError(
            f"cannot drive DTR/RTS on this port ({exc}): enter the bootloader another way"
        ) from exc


def release_lines(port: serial.SerialBase, invert: bool = False) -> None:
    """BOOT0 low again, so the next reset boots the firmware."""
    try:
        port.dtr = invert
    except (serial.SerialException, OSError):
        return


# ---------------------------------------------------------------- steps


def enter_bootloader(
    url: str,
    enter: str = "auto",
    *,
    baudrate: int = BOOTLOADER_BAUD,
    protocol_baudrate: int = PROTOCOL_BAUD,
    invert_lines: bool = False,
    retries: int = 3,
    timeout: float = 1.0,
) -> tuple[serial.SerialBase, Bootloader, str]:
    """Get the board to its ROM bootloader's prompt: (port, client, how)."""
    if enter not in ENTER_MODES:
        raise FlashError(f"unknown way to enter the bootloader {enter!r}: one of {ENTER_MODES}")
    port = open_bootloader_port(url, baudrate)
    try:
        rom = Bootloader(port, retries=retries, timeout=timeout)
        if enter == "auto":
            state = rom.probe()
            if state is not None:
                return port, rom, state
            if not rom.foreign:
                # silence: our firmware always streams STATUS, so this is most likely a
                # ROM inside an interrupted command; bring it back before any protocol
                # bytes reach it
                try:
                    return port, rom, rom.sync()
                except NoSyncError:
                    pass
            port.close()
            try:
                reboot = reboot_to_bootloader(url, protocol_baudrate, timeout)
            except (BoardArmedError, OtherCatalogueError):
                raise
            except EnterBootloaderError as exc:
                raise NoSyncError(
                    f"neither a ROM bootloader nor rotorlink firmware answers on {url} "
                    f"({exc.__cause__ or exc}); " + ENTER_ADVICE
                ) from exc
            return _sync_after_reboot(url, reboot, baudrate, retries, timeout)
        if enter == "reboot":
            port.close()
            reboot = reboot_to_bootloader(url, protocol_baudrate, timeout)
            return _sync_after_reboot(url, reboot, baudrate, retries, timeout)
        if enter == "lines":
            pulse_lines(port, invert_lines)
            rom.sync()
            return port, rom, "lines"
        return port, rom, rom.sync(deep=True)
    except BaseException:
        port.close()
        raise


#: After REBOOT: how long the line must stay quiet before the first 0x7F (the
#: ROM never talks unprompted, so anything read is what the firmware queued
#: before its reset, still in an adapter's or the emulator's buffer), at most
#: how long one such drain lasts, and how many drain-and-sync rounds a line
#: that still carries data gets before the verdict "the firmware runs on".
AFTER_REBOOT_QUIET_S = 0.1
AFTER_REBOOT_DRAIN_S = 2.0
AFTER_REBOOT_ROUNDS = 3


def _sync_after_reboot(
    url: str, reboot: Reboot, baudrate: int, retries: int, timeout: float
) -> tuple[serial.SerialBase, Bootloader, str]:
    time.sleep(0.2)  # the reset, and the ROM's start (a few ms on the chip)
    port = open_bootloader_port(url, baudrate)
    try:
        rom = Bootloader(port, retries=retries, timeout=timeout)
        seen = 0
        for _ in range(AFTER_REBOOT_ROUNDS):
            seen += len(rom.drain(AFTER_REBOOT_QUIET_S, AFTER_REBOOT_DRAIN_S))
            try:
                rom.sync()
            except NoSyncError as exc:
                if rom.foreign:
                    continue  # more stale bytes, or the firmware still streaming
                raise _no_rom_after_reboot(url, reboot, rom, seen) from exc
            if not reboot.acked:
                log.warning(
                    "REBOOT to bootloader got no ACK, but the ROM bootloader answers: going on"
                )
            return port, rom, "reboot" if reboot.acked else "reboot-unacked"
        raise _no_rom_after_reboot(url, reboot, rom, seen)
    except BaseException:
        port.close()
        raise


def _no_rom_after_reboot(url: str, reboot: Reboot, rom: Bootloader, seen: int) -> FlashError:
    """The error after REBOOT when no ROM answers: says what the line showed."""
    if reboot.info is None:  # firmware of another catalogue that did not reboot
        return _other_catalogue_no_rom(url)
    sent = (
        "REBOOT to bootloader was ACKed"
        if reboot.acked
        else "REBOOT to bootloader got no ACK"
    )
    if rom.stalled:
        found = "the port then took no bytes (hardware flow control on the adapter?)"
    elif rom.foreign:
        state = "did not reset" if reboot.acked else "still runs (the REBOOT never reached it?)"
        found = (
            f"the line still carries data that is no ROM answer ({seen} bytes read while "
            f"waiting for it to go quiet): the firmware {state}"
        )
    else:
        found = (
            "the line then went silent and no ROM bootloader answered the 0x7F sync (as "
            "fresh: ACK, nor as already synced: NACK): the board reset but did not reach "
            "its ROM (a firmware that cannot jump to it?)"
        )
    return NoSyncError(f"{sent} on {url}; {found}. " + ENTER_ADVICE)


def write_order(image: FirmwareImage, blocks: list[Block]) -> list[Block]:
    """The blocks in the order they are written: the header's block first.

    A power cut can stop a flash after any block. The firmware's self-check
    (img.c) calls an erased header "no header" (UNCHECKED, as an unstamped
    development build, which may arm), but a header whose CRC does not match
    the bytes INVALID (arming refused). With the header first, every cut
    leaves either an erased vector table (nothing starts: the ROM, with BOOT0
    on the chip) or a header over an incomplete image (INVALID, reported in
    HELLO, REBOOT to bootloader still works); never an image that looks like
    an unstamped build. After it the rest goes in address order.
    """
    header_at = image.base + HEADER_OFFSET
    first = [b for b in blocks if b.address <= header_at < b.address + len(b.data)]
    return first + [b for b in blocks if b not in first]


def write_and_verify(
    rom: Bootloader,
    image: FirmwareImage,
    *,
    verify: bool = True,
    progress: Progress | None = None,
) -> tuple[int, float, float, float, tuple[int, ...]]:
    """Erase the needed sectors, write, verify.

    Returns (bytes sent, erase_s, write_s, verify_s, sectors erased).
    """
    sectors = sectors_for(image)
    blocks = blocks_for(image)
    total = sum(len(b.data) for b in blocks)

    t0 = time.monotonic()
    if progress:
        progress("erase", 0, len(sectors))
    rom.extended_erase(sectors)
    if progress:
        progress("erase", len(sectors), len(sectors))
    t1 = time.monotonic()

    sent = 0
    done = 0
    for block in write_order(image, blocks):
        if block.data.count(0xFF) != len(block.data):
            rom.write_memory(block.address, block.data)
            sent += len(block.data)
        done += len(block.data)
        if progress:
            progress("write", done, total)
    t2 = time.monotonic()

    if verify:
        done = 0
        for block in blocks:
            back = rom.read_memory(block.address, len(block.data))
            if back != block.data:
                i = next(i for i, (a, b) in enumerate(zip(block.data, back, strict=True)) if a != b)
                raise VerifyError(block.address + i, block.data[i], back[i])
            done += len(block.data)
            if progress:
                progress("verify", done, total)
    t3 = time.monotonic()
    return sent, t1 - t0, t2 - t1, t3 - t2, tuple(sectors)


def confirm_running(
    url: str,
    header: ImageHeader,
    *,
    baudrate: int = PROTOCOL_BAUD,
    within: float = 10.0,
    timeout: float = 1.0,
    require_valid: bool = False,
) -> BoardInfo:
    """Reconnect after GO; PostFlashError unless HELLO reports this image.

    ``require_valid``: the firmware's own image check must say VALID (for
    the "boot-crc" verification), not only "not INVALID".
    """

    deadline = time.monotonic() + within
    last: Exception | None = None
    while time.monotonic() < deadline:
        try:
            board = connect(url, baudrate=baudrate, timeout=timeout)
        except RotorlinkError as exc:
            last = exc
            time.sleep(0.2)
            continue
        info = board.info
        board.close(disarm=False)
        if info is None:
            raise PostFlashError(f"{url}: the board answered without HELLO after GO")
        if info.image_state == "INVALID":  # checked first: its header is not to be trusted
            raise PostFlashError(
                f"the board runs {info.firmware} but its own CRC check of the image failed: "
                f"flash again with --verify readback to find the first bad address"
            )
        if tuple(info.fw_version) != header.version or info.build_id != header.build_id:
            raise PostFlashError(
                f"after GO the board runs firmware {info.firmware} build "
                f"0x{info.build_id:08X}, not the {header.version_str} build "
                f"0x{header.build_id:08X} just written"
            )
        if require_valid and info.image_state != "VALID":
            raise PostFlashError(
                f"the board runs {info.firmware} but reports its image {info.image_state}, "
                f"so boot-crc cannot verify it: flash again with --verify readback"
            )
        return info
    hint = (
        " (an image corrupted in transit may not start: hold BOOT0 high, reset, and flash "
        "again with --verify readback)"
        if require_valid
        else ""
    )
    raise PostFlashError(
        f"no rotorlink firmware answered on {url} within {within:g} s after GO ({last}); "
        f"the board may still be in its bootloader (BOOT0 high?): run the same command "
        f"again{hint}"
    )


def flash_image(
    image: str | Path | FirmwareImage,
    url: str,
    *,
    base: int | None = None,
    enter: str = "auto",
    baudrate: int = BOOTLOADER_BAUD,
    protocol_baudrate: int = PROTOCOL_BAUD,
    invert_lines: bool = False,
    verify: str = "readback",
    go: bool = True,
    confirm: bool = True,
    retries: int = 3,
    timeout: float = 1.0,
    confirm_within: float = 10.0,
    progress: Progress | None = None,
) -> FlashResult:
    """Check ``image``, flash it on the board at ``url``, start it and confirm it runs.

    Every check of the file happens before the board is touched. Running
    the same call again after an interruption completes the job (the board
    stays in its bootloader until a GO).
    """
    if verify not in VERIFY_MODES:
        raise FlashError(f"unknown verify mode {verify!r}: one of {VERIFY_MODES}")
    if verify == "boot-crc" and not (go and confirm):
        raise FlashError("--verify boot-crc needs GO and the reconnect after it")
    img = image if isinstance(image, FirmwareImage) else load_image(image, base=base)
    header = check_image(img)
    port, rom, entered = enter_bootloader(
        url,
        enter,
        baudrate=baudrate,
        protocol_baudrate=protocol_baudrate,
        invert_lines=invert_lines,
        retries=retries,
        timeout=timeout,
    )
    try:
        rom.check_chip()
        sent, erase_s, write_s, verify_s, sectors = write_and_verify(
            rom, img, verify=verify == "readback", progress=progress
        )
        if go:
            if enter == "lines":
                release_lines(port, invert_lines)
            started = rom.go(img.base)
            if not started and not confirm:
                raise FlashError(
                    f"GO 0x{img.base:08X} got no ACK: the board may or may not run the new "
                    f"image; reconnect to check, or run the same command again"
                )
    finally:
        port.close()
    info = None
    if go and confirm:
        t_go = time.monotonic()
        info = confirm_running(
            url,
            header,
            baudrate=protocol_baudrate,
            within=confirm_within,
            timeout=timeout,
            require_valid=verify == "boot-crc",
        )
        if verify == "boot-crc":
            verify_s = time.monotonic() - t_go
    return FlashResult(
        header=header,
        image_bytes=img.span,
        bytes_sent=sent,
        sectors=sectors,
        entered=entered,
        erase_s=erase_s,
        write_s=write_s,
        verify_s=verify_s,
        board=info,
        verify=verify,
    )


__all__ = [
    "BOOTLOADER_BAUD",
    "ENTER_MODES",
    "PROTOCOL_BAUD",
    "SECTORS",
    "VERIFY_MODES",
    "FlashResult",
    "NoSyncError",
    "Progress",
    "blocks_for",
    "confirm_running",
    "enter_bootloader",
    "flash_image",
    "open_bootloader_port",
    "reboot_to_bootloader",
    "sectors_for",
    "write_and_verify",
]
