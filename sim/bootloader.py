"""The STM32F405 ROM bootloader on USART1 (AN3155), with the F405's flash.

Interface for the emulator (stable; code against this)::

    from rotorlink.sim.bootloader import FlashMemory, RomBootloader

    flash = FlashMemory()              # 1 MiB at 0x08000000, all 0xFF (erased)
    flash = FlashMemory(buf, on_write) # over a shared 1 MiB buffer, told of each change
    flash.load(image_bytes)            # factory content (e.g. --image), no bit rules
    rom = RomBootloader(flash)         # waits for the 0x7F autobaud byte
    out: bytes = rom.feed(data)        # bytes from the host -> bytes to send back
    rom.go_requested                   # int address once GO was accepted, else None
    bytes(flash.data)                  # the flash content to boot after GO
    rom.reset()                        # a system reset with BOOT0 high: back to autobaud
    rom.take_busy_s()                  # modelled flash erase/program time since last call

Around it: ``sim.bootloader_server`` serves the model alone on a pty (paced
at a baud rate if asked; what ``stm32flash`` and the flashing tests talk to),
``sim.bootloader_line.PacedLine`` gives the emulator's TCP link UART timing.

``feed`` never blocks and keeps no reference to ``data``; bytes after an
accepted GO are ignored (the ROM has jumped away). The emulator uses
:class:`BoardRom`: a ``FlashMemory`` over its engine's own flash (the bytes
the firmware's image check reads at boot), so the flash survives every
reset and both sides always see the same content, half-written or not,
and a fresh ``RomBootloader`` for each entry into the ROM.

What is modelled, after AN3155 (rev 14) and AN2606 (STM32F40xxx/41xxx:
USART bootloader protocol V3.1, product id 0x413):

* autobaud: bytes before the first 0x7F are ignored; 0x7F -> ACK 0x79.
* every command is a byte and its complement; a wrong complement or an
  unknown command -> NACK 0x1F. A 0x7F sent again after the sync therefore
  starts a command and a second 0x7F is NACKed, which is how stm32flash and
  rotorlink's client recognise a bootloader that is already synced.
* GET 0x00 (version 0x31 and the 11 commands of V3.1), GET VERSION 0x01
  (0x31, option bytes 0x00 0x00), GET ID 0x02 (0x0413).
* READ MEMORY 0x11: 4 address bytes MSB first + XOR checksum, then N and ~N;
  N+1 bytes (up to 256) from flash or SRAM; a range not wholly inside one
  of them, or a bad checksum -> NACK.
* GO 0x21: address in flash or SRAM -> ACK, then ``go_requested``.
* WRITE MEMORY 0x31: address (4-byte aligned in flash), N, N+1 bytes, XOR
  checksum of N and the data; flash programming only clears bits (RM0090
  3.5.4: writing a 1 over a 0 needs an erase), so the result is old AND new;
  the length must be a multiple of 4 in flash; SRAM below 0x20003000 is the
  bootloader's own (AN2606, F40xxx: 12 KiB used by the bootloader) -> NACK.
  Writes into write-protected sectors are ACKed and change nothing (AN3155
  3.6 note: no error is returned).
* ERASE 0x43 is not a V3.1 command (it is not in GET's list): NACK, as the
  F4 ROM answers it. EXTENDED ERASE 0x44: 0xFFFF mass erase (checksum 0x00),
  the bank-erase codes 0xFFFE/0xFFFD and reserved 0xFFF0-0xFFFC -> NACK (the
  F405 has one bank), or N+1 sector numbers (0-11), 2 bytes each MSB first,
  and the XOR of all bytes; erasing a write-protected sector -> NACK.
* WRITE PROTECT 0x63 (sector list), WRITE UNPROTECT 0x73, READOUT PROTECT
  0x82, READOUT UNPROTECT 0x92 (mass erase): ACK, ACK, then a system reset
  (back to autobaud) as on the chip. With readout protection active, READ,
  WRITE, GO, ERASE, WP, WUP and RP are NACKed at the command byte.

Not modelled: reads and writes of system memory, OTP and option bytes
(addresses there are NACKed), the 0x7F sync at another baud rate than the
host's (a pty has none).

The flash: sectors 0-3 of 16 KiB, 4 of 64 KiB, 5-11 of 128 KiB (RM0090 rev
19, table 5, 3.3). Erase and program times, accumulated in ``busy_s`` for a
pacing transport, are the typical values for x32 parallelism of the
STM32F405 datasheet (DS8626, table "Flash memory programming"): 16 KiB
sector 250 ms, 64 KiB 550 ms, 128 KiB 1 s, mass erase 8 s, word 16 µs.
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass
from typing import Protocol

ACK = 0x79
NACK = 0x1F
SYNC = 0x7F

CMD_GET = 0x00
CMD_GET_VERSION = 0x01
CMD_GET_ID = 0x02
CMD_READ_MEMORY = 0x11
CMD_GO = 0x21
CMD_WRITE_MEMORY = 0x31
CMD_ERASE = 0x43
CMD_EXTENDED_ERASE = 0x44
CMD_WRITE_PROTECT = 0x63
CMD_WRITE_UNPROTECT = 0x73
CMD_READOUT_PROTECT = 0x82
CMD_READOUT_UNPROTECT = 0x92

BOOTLOADER_VERSION = 0x31  # AN2606: STM32F40xxx/41xxx USART bootloader V3.1
PRODUCT_ID = 0x0413  # AN2606 / RM0090 DBGMCU_IDCODE DEV_ID for STM32F40x/41x

#: The commands GET lists for protocol V3.1 (AN3155 table 2), in its order.
V31_COMMANDS = bytes(
    [
        CMD_GET,
        CMD_GET_VERSION,
        CMD_GET_ID,
        CMD_READ_MEMORY,
        CMD_GO,
        CMD_WRITE_MEMORY,
        CMD_EXTENDED_ERASE,
        CMD_WRITE_PROTECT,
        CMD_WRITE_UNPROTECT,
        CMD_READOUT_PROTECT,
        CMD_READOUT_UNPROTECT,
    ]
)

FLASH_BASE = 0x0800_0000
FLASH_SIZE = 0x10_0000
SRAM_BASE = 0x2000_0000
SRAM_SIZE = 0x2_0000  # SRAM1 112 KiB + SRAM2 16 KiB, contiguous (RM0090 2.3.1)
SRAM_BOOTLOADER_END = 0x2000_3000  # first 12 KiB belong to the ROM (AN2606)

#: (offset from FLASH_BASE, size) of sectors 0-11 (RM0090 table 5).
SECTORS: tuple[tuple[int, int], ...] = tuple(
    [(i * 0x4000, 0x4000) for i in range(4)]
    + [(0x1_0000, 0x1_0000)]
    + [(0x2_0000 * (i - 4), 0x2_0000) for i in range(5, 12)]
)


@dataclass(frozen=True)
class FlashTiming:
    """Typical erase and program times (DS8626, x32 parallelism), seconds."""

    erase_16k: float = 0.250
    erase_64k: float = 0.550
    erase_128k: float = 1.0
    mass_erase: float = 8.0
    program_word: float = 16e-6

    def erase(self, size: int) -> float:
        return {0x4000: self.erase_16k, 0x1_0000: self.erase_64k}.get(size, self.erase_128k)


class FlashMemory:
    """The F405's 1 MiB main flash: erased to 0xFF, programming clears bits.

    ``data`` is the storage: a fresh erased bytearray by default, or a
    writable buffer of exactly 1 MiB shared with someone else (the
    emulator passes its engine's flash, so the firmware's image check and
    this ROM see one flash). ``on_write(offset, data)`` is told of every
    change (the emulator's ``--flash FILE`` writes it through to the file).
    """

    base = FLASH_BASE
    size = FLASH_SIZE
    sectors = SECTORS

    def __init__(
        self,
        data: bytearray | memoryview | None = None,
        on_write: Callable[[int, bytes], None] | None = None,
    ) -> None:
        if data is None:
            data = bytearray(b"\xff" * FLASH_SIZE)
        elif len(data) != FLASH_SIZE:
            raise ValueError(f"a flash buffer has {FLASH_SIZE} bytes, not {len(data)}")
        self.data = data
        self.on_write = on_write
        self.erase_counts = [0] * len(SECTORS)

    def _changed(self, off: int, length: int) -> None:
        if self.on_write is not None:
            self.on_write(off, bytes(self.data[off : off + length]))

    def contains(self, address: int, length: int = 1) -> bool:
        return address >= FLASH_BASE and address + length <= FLASH_BASE + FLASH_SIZE

    @staticmethod
    def sector_of(address: int) -> int:
        off = address - FLASH_BASE
        for i, (start, size) in enumerate(SECTORS):
            if start <= off < start + size:
                return i
        raise ValueError(f"0x{address:08X} is not in the flash")

    def erase_sector(self, sector: int) -> None:
        start, size = SECTORS[sector]
        self.data[start : start + size] = b"\xff" * size
        self.erase_counts[sector] += 1
        self._changed(start, size)

    def mass_erase(self) -> None:
        for i in range(len(SECTORS)):
            self.erase_sector(i)

    def program(self, address: int, payload: bytes) -> None:
        """Program bytes: each cell becomes old AND new (bits only go 1 -> 0)."""
        if not self.contains(address, len(payload)):
            raise ValueError(f"0x{address:08X}+{len(payload)} is outside the flash")
        off = address - FLASH_BASE
        old = int.from_bytes(self.data[off : off + len(payload)], "little")
        new = old & int.from_bytes(payload, "little")
        self.data[off : off + len(payload)] = new.to_bytes(len(payload), "little")
        self._changed(off, len(payload))

    def read(self, address: int, length: int) -> bytes:
        off = address - FLASH_BASE
        return bytes(self.data[off : off + length])

    def load(self, image: bytes, address: int = FLASH_BASE) -> None:
        """Factory-load content (no erase or bit rules), e.g. the emulator's --image."""
        if not self.contains(address, len(image)):
            raise ValueError(f"{len(image)} bytes at 0x{address:08X} do not fit the flash")
        off = address - FLASH_BASE
        self.data[off : off + len(image)] = image
        self._changed(off, len(image))


class _Engine(Protocol):
    def flash_view(self) -> memoryview: ...

    def rom_entries(self) -> int: ...


class BoardRom:
    """The emulated board's ROM bootloader, over the engine's own flash.

    One flash: the ROM erases and programs the very bytes the firmware's
    image check (img.c) reads at its next boot, so whatever a reset (GO, a
    brown-out, a watchdog) interrupts, both see the same half-written
    image. One ROM session per entry into the ROM (``rom_entries()``): a
    reset in between ends the session, and the next entry waits for the
    autobaud byte again, as the chip's ROM does after a reset.

    ``feed(data)`` returns (answer bytes, GO address or None); after a GO
    the caller resets the board, which boots from the same flash.
    """

    def __init__(
        self, engine: _Engine, on_write: Callable[[int, bytes], None] | None = None
    ) -> None:
        self.engine = engine
        self.flash = FlashMemory(engine.flash_view(), on_write=on_write)
        self.rom: RomBootloader | None = None
        self.sessions = 0
        self._entry = -1

    def feed(self, data: bytes) -> tuple[bytes, int | None]:
        entry = self.engine.rom_entries()
        if self.rom is None or entry != self._entry:
            self.rom = RomBootloader(self.flash)
            self._entry = entry
            self.sessions += 1
        out = self.rom.feed(data)
        go = self.rom.go_requested
        if go is not None:
            self.rom = None
        return out, go


# A handler generator receives bytes through ``yield`` and returns True when
# the command ends in a system reset.
_Handler = Generator[None, int, bool]
_HandlerFactory = Callable[[], _Handler]


class RomBootloader:
    """Byte-level model of the ROM bootloader's USART protocol; see the module doc."""

    def __init__(
        self,
        flash: FlashMemory,
        *,
        product_id: int = PRODUCT_ID,
        timing: FlashTiming | None = None,
    ) -> None:
        self.flash = flash
        self.product_id = product_id
        self.timing = timing or FlashTiming()
        self.sram = bytearray(SRAM_SIZE)
        self.readout_protected = False
        self.write_protected: set[int] = set()
        self.go_requested: int | None = None
        self.synced = False
        self.resets = 0
        self.commands = 0
        self.nacks = 0
        self.busy_s = 0.0
        self._out = bytearray()
        self._handlers: dict[int, _HandlerFactory] = {
            CMD_GET: self._get,
            CMD_GET_VERSION: self._get_version,
            CMD_GET_ID: self._get_id,
            CMD_READ_MEMORY: self._read_memory,
            CMD_GO: self._go,
            CMD_WRITE_MEMORY: self._write_memory,
            CMD_EXTENDED_ERASE: self._extended_erase,
            CMD_WRITE_PROTECT: self._write_protect,
            CMD_WRITE_UNPROTECT: self._write_unprotect,
            CMD_READOUT_PROTECT: self._readout_protect,
            CMD_READOUT_UNPROTECT: self._readout_unprotect,
        }
        self._machine = self._run()
        next(self._machine)

    # ------------------------------------------------------------ public

    def feed(self, data: bytes) -> bytes:
        """Consume host bytes; return what the ROM sends back in answer."""
        for b in data:
            if self.go_requested is not None:
                break
            self._machine.send(b)
        out = bytes(self._out)
        self._out.clear()
        return out

    def reset(self) -> None:
        """System reset with BOOT0 high: the ROM waits for the autobaud byte again."""
        self.go_requested = None
        self.synced = False
        self.resets += 1
        self._machine = self._run()
        next(self._machine)

    def take_busy_s(self) -> float:
        """Modelled flash busy time accumulated since the last call (seconds)."""
        busy, self.busy_s = self.busy_s, 0.0
        return busy

    # ------------------------------------------------------------ machine

    def _send(self, *values: int) -> None:
        self._out.extend(values)

    def _nack(self) -> None:
        self.nacks += 1
        self._out.append(NACK)

    def _run(self) -> Generator[None, int, None]:
        while True:
            while (yield) != SYNC:
                pass
            self.synced = True
            self._send(ACK)
            while True:
                cmd = yield
                complement = yield
                self.commands += 1
                if complement != cmd ^ 0xFF:
                    self._nack()
                    continue
                handler = self._handlers.get(cmd)
                if handler is None:
                    self._nack()
                    continue
                protected = cmd not in (
                    CMD_GET,
                    CMD_GET_VERSION,
                    CMD_GET_ID,
                    CMD_READOUT_UNPROTECT,
                )
                if protected and self.readout_protected:
                    self._nack()
                    continue
                self._send(ACK)
                did_reset = yield from handler()
                if self.go_requested is not None:
                    while True:
                        yield
                if did_reset:
                    self.resets += 1
                    self.synced = False
                    break

    def _recv_address(self) -> Generator[None, int, int | None]:
        raw = []
        for _ in range(4):
            raw.append((yield))
        checksum = yield
        if raw[0] ^ raw[1] ^ raw[2] ^ raw[3] != checksum:
            self._nack()
            return None
        return int.from_bytes(bytes(raw), "big")

    def _region(self, address: int, length: int) -> str | None:
        if self.flash.contains(address, length):
            return "flash"
        if address >= SRAM_BASE and address + length <= SRAM_BASE + SRAM_SIZE:
            return "sram"
        return None

    # ------------------------------------------------------------ commands

    def _get(self) -> _Handler:
        yield from ()
        self._send(len(V31_COMMANDS), BOOTLOADER_VERSION, *V31_COMMANDS, ACK)
        return False

    def _get_version(self) -> _Handler:
        yield from ()
        self._send(BOOTLOADER_VERSION, 0x00, 0x00, ACK)
        return False

    def _get_id(self) -> _Handler:
        yield from ()
        self._send(0x01, self.product_id >> 8, self.product_id & 0xFF, ACK)
        return False

    def _read_memory(self) -> _Handler:
        address = yield from self._recv_address()
        if address is None:
            return False
        if self._region(address, 1) is None:
            self._nack()
            return False
        self._send(ACK)
        n = yield
        complement = yield
        if complement != n ^ 0xFF:
            self._nack()
            return False
        region = self._region(address, n + 1)
        if region is None:
            self._nack()
            return False
        self._send(ACK)
        if region == "flash":
            self._out.extend(self.flash.read(address, n + 1))
        else:
            off = address - SRAM_BASE
            self._out.extend(self.sram[off : off + n + 1])
        return False

    def _go(self) -> _Handler:
        address = yield from self._recv_address()
        if address is None:
            return False
        if self._region(address, 4) is None:
            self._nack()
            return False
        self._send(ACK)
        self.go_requested = address
        return False

    def _write_memory(self) -> _Handler:
        address = yield from self._recv_address()
        if address is None:
            return False
        region = self._region(address, 1)
        bad = (
            region is None
            or (region == "flash" and address % 4 != 0)
            or (region == "sram" and address < SRAM_BOOTLOADER_END)
        )
        if bad:
            self._nack()
            return False
        self._send(ACK)
        n = yield
        checksum = n
        payload = bytearray()
        for _ in range(n + 1):
            b = yield
            payload.append(b)
            checksum ^= b
        if (yield) != checksum:
            self._nack()
            return False
        region = self._region(address, n + 1)
        if region is None or (region == "flash" and len(payload) % 4 != 0):
            self._nack()
            return False
        if region == "flash":
            first = self.flash.sector_of(address)
            last = self.flash.sector_of(address + n)
            if not self.write_protected.intersection(range(first, last + 1)):
                self.flash.program(address, bytes(payload))
            self.busy_s += self.timing.program_word * (len(payload) // 4)
        else:
            off = address - SRAM_BASE
            self.sram[off : off + len(payload)] = payload
        self._send(ACK)
        return False

    def _extended_erase(self) -> _Handler:
        hi = yield
        lo = yield
        code = (hi << 8) | lo
        if code >= 0xFFF0:
            checksum = yield
            if code != 0xFFFF or checksum != hi ^ lo or self.write_protected:
                self._nack()
                return False
            self.flash.mass_erase()
            self.busy_s += self.timing.mass_erase
            self._send(ACK)
            return False
        checksum = hi ^ lo
        sectors = []
        for _ in range(code + 1):
            s_hi = yield
            s_lo = yield
            checksum ^= s_hi ^ s_lo
            sectors.append((s_hi << 8) | s_lo)
        if (yield) != checksum:
            self._nack()
            return False
        if any(s >= len(SECTORS) or s in self.write_protected for s in sectors):
            self._nack()
            return False
        for s in sectors:
            self.flash.erase_sector(s)
            self.busy_s += self.timing.erase(SECTORS[s][1])
        self._send(ACK)
        return False

    def _write_protect(self) -> _Handler:
        n = yield
        checksum = n
        sectors = []
        for _ in range(n + 1):
            s = yield
            checksum ^= s
            sectors.append(s)
        if (yield) != checksum or any(s >= len(SECTORS) for s in sectors):
            self._nack()
            return False
        self.write_protected.update(sectors)
        self._send(ACK)
        return True

    def _write_unprotect(self) -> _Handler:
        yield from ()
        self.write_protected.clear()
        self._send(ACK)
        return True

    def _readout_protect(self) -> _Handler:
        yield from ()
        self.readout_protected = True
        self._send(ACK)
        return True

    def _readout_unprotect(self) -> _Handler:
        yield from ()
        self.flash.mass_erase()
        self.busy_s += self.timing.mass_erase
        self.readout_protected = False
        self._send(ACK)
        return True


