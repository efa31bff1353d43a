"""An AN3155 client: the STM32 ROM bootloader's USART protocol over pyserial.

Why not the ``stm32loader`` package (0.7.1, PyPI)? It was evaluated as a
library and not kept: it is not a dependency of this project (not installed
here), and its ``Stm32Bootloader`` does not do what this flasher needs on top
of the bare commands: recognising a ROM that is already synced or stuck in
the middle of an interrupted WRITE MEMORY (the recovery path), bounded
retries with a resync after a NACK or a lost byte, long erase timeouts per
sector, errors in rotorlink's exception tree, and a progress callback the
CLI renders with rich. Wrapping it would leave us writing those parts anyway
around its own exceptions and printing, so the protocol (a few dozen lines
of framing) is implemented here once.

The wire (AN3155 rev 14): ACK 0x79, NACK 0x1F; a command is its byte and
the byte's complement; addresses are 4 bytes MSB first followed by their
XOR; a data block is N-1, the N bytes and the XOR of both.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

import serial

from rotorlink.flash.errors import BootloaderError, ChipMismatchError, NackError, NoSyncError

ACK = 0x79
NACK = 0x1F
SYNC = 0x7F

CMD_GET = 0x00
CMD_GET_VERSION = 0x01
CMD_GET_ID = 0x02
CMD_READ_MEMORY = 0x11
CMD_GO = 0x21
CMD_WRITE_MEMORY = 0x31
CMD_EXTENDED_ERASE = 0x44

F405_PRODUCT_ID = 0x0413  # AN2606 table "Bootloader device-dependent parameters"
BLOCK = 256  # the largest READ/WRITE MEMORY block (AN3155 3.4, 3.6)
#: Resync: 0x7F bytes sent at most, in chunks between listens. The longest
#: command a ROM can be stuck in is an EXTENDED ERASE whose sector count N
#: came from stray bytes: its 2 count bytes, N+1 <= 0xFFF0 sector numbers of
#: 2 bytes each (0xFFF0-0xFFFF are the special codes) and the checksum, 131043
#: bytes after the command was accepted (AN3155 3.8).
RECOVERY_BYTES = 2 + 2 * 0xFFF0 + 1
RECOVERY_CHUNK = 4096
#: After a resync burst the ROM still answers the 0x7F bytes in flight (one
#: NACK per two): rounds of "read until quiet, probe" before giving up.
SETTLE_ROUNDS = 8

#: Sector erase time, worst case for any parallelism (DS8626, "Flash memory
#: programming": 128 KiB sector up to 4 s at x8); used as the ACK timeout.
ERASE_TIMEOUT_PER_SECTOR_S = 4.0

ENTER_ADVICE = (
    "the board's ROM bootloader does not answer the 0x7F sync. Enter it one of "
    "three ways: (1) with the firmware running, let rotorlink send REBOOT to "
    "bootloader (`rotorlink flash IMAGE URL`, board disarmed, link at the "
    "firmware's baud); (2) with BOOT0 wired to the adapter, drive BOOT0 high "
    "and pulse NRST (`--enter lines`, DTR=BOOT0, RTS=NRST); (3) by hand: hold "
    "BOOT0 high (jumper to 3.3 V) and press reset, then run the command again "
    "(`--enter bootloader`). Check also USART1 wiring (adapter TX to PA10, RX "
    "to PA9, GND) and 8E1 on the adapter"
)


class Port(Protocol):
    """The part of pyserial's ``Serial`` the client uses.

    ``read`` should return within a short time (the port's own timeout, e.g.
    50 ms); the client keeps its own deadlines and never changes the port's
    settings (on a Linux pty, reconfiguring a port opened with parity fails).
    """

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes) -> int | None: ...

    def reset_input_buffer(self) -> None: ...

    def flush(self) -> None: ...


def _xor(data: bytes) -> int:
    x = 0
    for b in data:
        x ^= b
    return x


def _address(address: int) -> bytes:
    raw = address.to_bytes(4, "big")
    return raw + bytes([_xor(raw)])


class Bootloader:
    """One conversation with an STM32 ROM bootloader on ``port``.

    ``retries`` bounds how often a command is repeated after a NACK or a
    lost answer (each repeat is preceded by a resync); ``timeout`` is the
    wait for one answer byte.
    """

    def __init__(self, port: Port, *, retries: int = 3, timeout: float = 1.0) -> None:
        if retries < 0:
            raise ValueError("retries must be >= 0")
        self.port = port
        self.retries = retries
        self.timeout = timeout
        self.version: int | None = None
        self.commands: bytes = b""
        self.nacks = 0
        self.resyncs = 0
        self.foreign = False  # set by probe(): the line carries something else
        self.stalled = False  # set by probe(): writes to the port time out
        self.answer = b""  # what the last probe() got back

    # ------------------------------------------------------------ bytes

    def _read(self, n: int, timeout: float, what: str) -> bytes:
        # The deadline is checked only after a read came back empty: bytes that
        # arrived while this process waited for the CPU are always taken first,
        # so a loaded host never gives up on an answer that is already there.
        deadline = time.monotonic() + timeout
        buf = bytearray()
        while len(buf) < n:
            chunk = self.port.read(n - len(buf))
            buf += chunk
            if not chunk and len(buf) < n and time.monotonic() >= deadline:
                raise BootloaderError(
                    f"{what}: no answer from the bootloader within {timeout:g} s "
                    f"(got {len(buf)} of {n} bytes)"
                )
        return bytes(buf)

    def _write(self, data: bytes) -> None:
        try:
            self.port.write(data)
        except (serial.SerialTimeoutException, serial.SerialException, OSError) as exc:
            raise BootloaderError(
                f"cannot send to the bootloader port ({exc}): nothing takes the bytes "
                f"(hardware flow control on the adapter? the wrong port?)"
            ) from exc

    def _expect_ack(self, what: str, timeout: float | None = None) -> None:
        b = self._read(1, self.timeout if timeout is None else timeout, what)[0]
        if b == ACK:
            return
        if b == NACK:
            self.nacks += 1
            raise NackError(f"{what}: the bootloader answered NACK (0x1F)")
        raise BootloaderError(f"{what}: unexpected answer 0x{b:02X} (neither ACK nor NACK)")

    def _command(self, cmd: int, what: str) -> None:
        self._write(bytes([cmd, cmd ^ 0xFF]))
        self._expect_ack(what)

    def _retry(self, what: str, op: Callable[[], bytes | None]) -> bytes | None:
        last: BootloaderError | None = None
        for attempt in range(self.retries + 1):
            if attempt:
                self.resync()
            try:
                return op()
            except (NackError, BootloaderError) as exc:
                if isinstance(exc, (ChipMismatchError, NoSyncError)):
                    raise
                last = exc
        assert last is not None
        if isinstance(last, NackError):
            raise NackError(f"{last} (after {self.retries + 1} attempts)") from last
        raise BootloaderError(f"{last} (after {self.retries + 1} attempts)") from last

    # ------------------------------------------------------------ sync

    def _listen(self, window: float, limit: int) -> bytes:
        """Everything that arrives within ``window`` s, stopping early past ``limit`` bytes."""
        deadline = time.monotonic() + window
        got = bytearray()
        while len(got) <= limit:
            chunk = self.port.read(512)
            got += chunk
            if not chunk and time.monotonic() >= deadline:
                break
        return bytes(got)

    def drain(self, quiet: float, limit: float) -> bytes:
        """Read until nothing has arrived for ``quiet`` s (or ``limit`` s in all).

        The ROM never sends unprompted, so what this reads is a tail: answers
        to bytes still in flight, or what a firmware queued before it reset.
        """
        end = time.monotonic() + limit
        last = time.monotonic()
        got = bytearray()
        while True:
            chunk = self.port.read(4096)
            now = time.monotonic()
            if chunk:
                got += chunk
                last = now
            if now >= end or (not chunk and now - last >= quiet):
                return bytes(got)  # quiet, or `limit` s of a line that never goes quiet

    def probe(self, timeout: float = 0.3) -> str | None:
        """Quick check: "fresh" (autobaud ACK), "synced" (already talking), or None.

        Sends 0x7F; an ACK is a fresh autobaud, a NACK a ROM that took it as a
        bad command. No answer: a second 0x7F completes the command the first
        one started, and its NACK shows a synced ROM (what stm32flash does;
        AN3155 3: a synced ROM takes 0x7F as a command byte).
        The ROM answers with exactly one byte and is then silent; a byte that
        is neither ACK nor NACK (a running firmware's telemetry) is no ROM:
        ``self.foreign`` is set and None returned. More than one ACK/NACK
        byte (answers to earlier bytes still in flight) is None, not foreign.
        ``self.answer`` keeps what came back.
        """
        self.foreign = False
        self.stalled = False
        self.answer = b""
        self.port.reset_input_buffer()
        for _ in range(2):
            try:
                self._write(bytes([SYNC]))
            except BootloaderError:
                self.stalled = True  # the port takes no bytes: nothing can answer
                return None
            got = self._listen(timeout, 1)
            self.answer += got
            if not got:
                continue
            if len(got) == 1 and got[0] == ACK:
                return "fresh"
            if len(got) == 1 and got[0] == NACK:
                return "synced"
            self.foreign = not set(got) <= {ACK, NACK}
            return None
        return None

    def _settle(self, timeout: float) -> bool:
        """After a resync burst: wait out the answers in flight, then probe.

        Each round reads until the line has been quiet for ``timeout`` and
        probes; a probe that still catches late NACKs (a loaded host or a
        slow line) is followed by another round. False if a byte that is no
        ROM answer shows up, or no round finds the prompt.
        """
        for _ in range(SETTLE_ROUNDS):
            tail = self.drain(timeout, 10 * timeout + 2.0)
            if not set(tail) <= {ACK, NACK}:
                self.foreign = True
                return False
            if self.probe(timeout) is not None:
                return True
            if self.foreign or self.stalled:
                return False
        return False

    def sync(self, timeout: float = 0.3, deep: bool = False) -> str:
        """Bring the ROM to its command prompt from any state; NoSyncError if absent.

        Beyond :meth:`probe`, a ROM stuck inside an interrupted WRITE MEMORY
        waits for up to 258 more bytes: a burst of 0x7F completes that command
        (NACKed for its checksum, or written over flash the new image's erase
        clears), after which the prompt answers again. ``deep`` (the user says
        the board is in its bootloader) goes on with up to 128 KiB of 0x7F,
        for a ROM stuck reading an EXTENDED ERASE sector list (about 12 s at
        115200, so not for a line that may hold no ROM at all).
        """
        state = self.probe(timeout)
        if state is not None:
            return state
        # only ACK/NACK bytes, more than one: answers to bytes still in flight
        if not self.foreign and not self.stalled and self.answer and self._settle(timeout):
            return "recovered"
        if self.stalled:
            raise NoSyncError("the port takes no bytes (flow control?); " + ENTER_ADVICE)
        if not self.foreign:
            # A ROM inside WRITE MEMORY needs up to 258 more bytes; one inside an
            # EXTENDED ERASE list up to RECOVERY_BYTES. Send 0x7F until something
            # answers, the short burst first.
            more = -(-RECOVERY_BYTES // RECOVERY_CHUNK) if deep else 0
            chunks = [BLOCK + 2] + [RECOVERY_CHUNK] * more
            for i, chunk in enumerate(chunks):
                try:
                    self._write(bytes([SYNC]) * chunk)
                    self.port.flush()
                except BootloaderError:
                    self.stalled = True  # the line does not drain: nobody is listening
                    break
                # a ROM answers only with ACK/NACK bytes, at most one per 2 bytes sent;
                # between deep chunks only a glance (more 0x7F after it recovers only
                # earn NACKs), the full window after the first and the last
                window = 2 * timeout if i in (0, len(chunks) - 1) else min(timeout, 0.05)
                got = self._listen(window, BLOCK)
                if not got:
                    continue
                if set(got) <= {ACK, NACK}:
                    if self._settle(timeout):
                        return "recovered"
                else:
                    self.foreign = True
                break
        if self.stalled:
            raise NoSyncError("the port takes no bytes (flow control?); " + ENTER_ADVICE)
        if self.foreign:
            raise NoSyncError(
                "the port carries data that is not a ROM bootloader's answer (is the "
                "firmware running? then use --enter auto or reboot); " + ENTER_ADVICE
            )
        raise NoSyncError(ENTER_ADVICE)

    def resync(self) -> None:
        """Back to the prompt after a failed command: what is still arriving
        (late answers, stray bytes) is read away first, then :meth:`sync`."""
        self.resyncs += 1
        self.drain(0.05, 2.0)
        self.sync()

    # ------------------------------------------------------------ commands

    def get(self) -> tuple[int, bytes]:
        """GET: (bootloader version, supported command bytes)."""

        def op() -> bytes:
            self._command(CMD_GET, "GET")
            n = self._read(1, self.timeout, "GET")[0]
            body = self._read(n + 1, self.timeout, "GET")
            self._expect_ack("GET")
            return body

        body = self._retry("GET", op)
        assert body is not None
        self.version, self.commands = body[0], body[1:]
        return self.version, self.commands

    def get_version(self) -> int:
        def op() -> bytes:
            self._command(CMD_GET_VERSION, "GET VERSION")
            body = self._read(3, self.timeout, "GET VERSION")
            self._expect_ack("GET VERSION")
            return body

        body = self._retry("GET VERSION", op)
        assert body is not None
        return body[0]

    def get_id(self) -> int:
        """GET ID: the product id (0x0413 for the STM32F405)."""

        def op() -> bytes:
            self._command(CMD_GET_ID, "GET ID")
            n = self._read(1, self.timeout, "GET ID")[0]
            body = self._read(n + 1, self.timeout, "GET ID")
            self._expect_ack("GET ID")
            return body

        body = self._retry("GET ID", op)
        assert body is not None
        return int.from_bytes(body, "big")

    def check_chip(self, product_id: int = F405_PRODUCT_ID) -> None:
        """GET and GET ID; ChipMismatchError unless it is the expected chip."""
        _, commands = self.get()
        needed = {CMD_READ_MEMORY, CMD_WRITE_MEMORY, CMD_GO, CMD_EXTENDED_ERASE}
        missing = needed - set(commands)
        if missing:
            names = ", ".join(f"0x{c:02X}" for c in sorted(missing))
            raise BootloaderError(
                f"the bootloader does not offer command(s) {names}: readout protection "
                f"active or not an STM32F4 ROM"
            )
        pid = self.get_id()
        if pid != product_id:
            raise ChipMismatchError(
                f"GET ID answered product id 0x{pid:03X}, expected 0x{product_id:03X} "
                f"(STM32F405/F407): wrong board or wrong serial port"
            )

    def read_memory(self, address: int, length: int) -> bytes:
        if not 1 <= length <= BLOCK:
            raise ValueError(f"READ MEMORY reads 1-{BLOCK} bytes, not {length}")
        what = f"READ MEMORY at 0x{address:08X}"

        def op() -> bytes:
            self._command(CMD_READ_MEMORY, what)
            self._write(_address(address))
            self._expect_ack(what)
            self._write(bytes([length - 1, (length - 1) ^ 0xFF]))
            self._expect_ack(what)
            return self._read(length, self.timeout, what)

        data = self._retry(what, op)
        assert data is not None
        return data

    def write_memory(self, address: int, data: bytes) -> None:
        if not 1 <= len(data) <= BLOCK:
            raise ValueError(f"WRITE MEMORY writes 1-{BLOCK} bytes, not {len(data)}")
        what = f"WRITE MEMORY at 0x{address:08X}"
        block = bytes([len(data) - 1]) + data
        frame = block + bytes([_xor(block)])

        def op() -> None:
            self._command(CMD_WRITE_MEMORY, what)
            self._write(_address(address))
            self._expect_ack(what)
            self._write(frame)
            self._expect_ack(what)

        self._retry(what, op)

    def extended_erase(self, sectors: list[int]) -> None:
        """EXTENDED ERASE of the given sector numbers (not a mass erase)."""
        if not sectors or len(sectors) > 0xFFF0:
            raise ValueError("extended erase needs 1 to 65520 sectors")
        what = "EXTENDED ERASE of sector(s) " + ",".join(str(s) for s in sectors)
        body = (len(sectors) - 1).to_bytes(2, "big") + b"".join(
            s.to_bytes(2, "big") for s in sectors
        )
        frame = body + bytes([_xor(body)])
        wait = 1.0 + ERASE_TIMEOUT_PER_SECTOR_S * len(sectors)

        def op() -> None:
            self._command(CMD_EXTENDED_ERASE, what)
            self._write(frame)
            self._expect_ack(what, timeout=wait)

        self._retry(what, op)

    def go(self, address: int) -> bool:
        """GO: True once ACKed; False if the ACK never came (the ROM may have
        jumped anyway, so the caller checks the board instead of retrying)."""
        what = f"GO 0x{address:08X}"
        for attempt in range(self.retries + 1):
            if attempt:
                self.resync()
            try:
                self._command(CMD_GO, what)
                self._write(_address(address))
                self._expect_ack(what)
                return True
            except NackError:
                continue
            except BootloaderError:
                return False
        raise NackError(f"{what}: the bootloader answered NACK (after {self.retries + 1} attempts)")
