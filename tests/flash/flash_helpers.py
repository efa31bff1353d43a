"""Helpers shared by the flasher's tests: real ARM images from the cross
compiler (tests/flash/fw_fixture.c) and objcopy conversions."""

from __future__ import annotations

import shutil
import socket
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import rotorlink.board as rb
import serial
from rotorlink.sim.bootloader_line import LinkProxy, shut_down

HERE = Path(__file__).resolve().parent
CC = "arm-none-eabi-gcc"
OBJCOPY = "arm-none-eabi-objcopy"

Builder = Callable[..., Path]


def _need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        pytest.fail(f"{tool} is not installed (tools/bootstrap.sh installs gcc-arm-none-eabi)")
    return path


def build_elf(out_dir: Path, name: str, fill: int = 1024, board_id: int = 0x0405) -> Path:
    """Compile and link tests/flash/fw_fixture.c for the STM32F405 (unstamped)."""
    elf = out_dir / f"{name}.elf"
    subprocess.run(
        [
            _need(CC),
            "-mcpu=cortex-m4",
            "-mthumb",
            "-Os",
            "-nostdlib",
            "-ffreestanding",
            f"-DFW_FILL={fill}",
            f"-DFW_BOARD_ID={board_id}",
            "-T",
            str(HERE / "fw_fixture.ld"),
            str(HERE / "fw_fixture.c"),
            "-o",
            str(elf),
        ],
        check=True,
        capture_output=True,
    )
    return elf


def objcopy(elf: Path, fmt: str) -> Path:
    """``.bin`` (gaps as 0xFF) or ``.hex`` from an ELF, with the real objcopy."""
    out = elf.with_suffix("." + fmt)
    args = ["-O", "binary", "--gap-fill", "0xff"] if fmt == "bin" else ["-O", "ihex"]
    subprocess.run([_need(OBJCOPY), *args, str(elf), str(out)], check=True, capture_output=True)
    return out


def double_flip(chunk: bytes) -> bytes:
    """Flip bit 0 of two data bytes of a full WRITE MEMORY block (N = 0xFF,
    256 data bytes, checksum): the XOR checksum cannot see it."""
    if len(chunk) == 258 and chunk[0] == 0xFF:
        out = bytearray(chunk)
        out[10] ^= 0x01
        out[20] ^= 0x01
        return bytes(out)
    return chunk


class OnlyFirst:
    """Apply a chunk transform to the first chunk it changes, then pass all."""

    def __init__(self, fault: Callable[[bytes], bytes]) -> None:
        self.fault = fault
        self.hits = 0

    def __call__(self, chunk: bytes) -> bytes:
        if self.hits:
            return chunk
        out = self.fault(chunk)
        if out != chunk:
            self.hits += 1
        return out


class SlowProxy(LinkProxy):
    """A TCP proxy in front of the emulator's socket: host-to-board bytes at
    ``rate`` bytes/s (None: as fast as they come), optionally transformed by
    ``fault`` (a line that corrupts), so a test can interrupt or corrupt a
    flash. ``url`` is what the client opens; ``forwarded`` counts host bytes
    passed on."""

    def __init__(
        self,
        upstream: str,
        rate: float | None = None,
        fault: Callable[[bytes], bytes] | None = None,
    ) -> None:
        super().__init__(upstream)
        self.rate = rate
        self.fault = fault
        self.forwarded = 0
        self.start()

    def _relay(self, client: socket.socket, board: socket.socket) -> None:
        for a, b, slow in ((client, board, True), (board, client, False)):
            threading.Thread(target=self._pump, args=(a, b, slow), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket, slow: bool) -> None:
        try:
            while True:
                data = src.recv(64 if slow and self.rate else 65536)
                if not data:
                    break
                if slow:
                    if self.rate:
                        time.sleep(len(data) / self.rate)
                    if self.fault is not None:
                        data = self.fault(data)
                    self.forwarded += len(data)
                dst.sendall(data)
        except OSError:
            pass
        finally:
            shut_down(src, dst)


class RebootLine(LinkProxy):
    """A TCP proxy in front of the emulator that loses one thing around the
    REBOOT frame, as a real line (or a firmware that resets too early) does.

    ``lose="ack"``: once a connection's host side has sent REBOOT, every board
    byte on that connection is dropped (the ACK and the telemetry behind it);
    ``lose="reboot"``: the chunk carrying the REBOOT frame is not forwarded, so
    the firmware never sees it; ``lose="all"``: after the REBOOT no board byte
    reaches the host on any connection (a board that resets and is silent).
    Host bytes are decoded before they are forwarded, so the board's answer
    can never slip through first.
    ``stray``: bytes sent to the board at the start of every connection
    opened after the REBOOT, ahead of anything from the host (a 0x7F leaves
    the ROM already synced when the flasher first talks to it)."""

    def __init__(self, upstream: str, lose: str, stray: bytes = b"") -> None:
        if lose not in ("ack", "reboot", "all"):
            raise ValueError(f"lose must be 'ack', 'reboot' or 'all', not {lose!r}")
        super().__init__(upstream)
        self.lose = lose
        self.stray = stray
        self.reboots = 0  # REBOOT frames seen from the host
        self.dropped = 0  # bytes not forwarded
        self.start()

    def _relay(self, client: socket.socket, board: socket.socket) -> None:
        if self.reboots and self.stray:
            board.sendall(self.stray)
        rebooted = threading.Event()
        threading.Thread(target=self._host_to_board, args=(client, board, rebooted),
                         daemon=True).start()
        threading.Thread(target=self._board_to_host, args=(board, client, rebooted),
                         daemon=True).start()

    def _host_to_board(self, src: socket.socket, dst: socket.socket,
                       rebooted: threading.Event) -> None:
        from rotorlink.protocol import StreamDecoder

        decoder = StreamDecoder()
        try:
            while data := src.recv(65536):
                names = [getattr(m, "name", None) for m in decoder.feed(data)]
                if "REBOOT" in names:
                    self.reboots += 1
                    if self.lose == "reboot":
                        self.dropped += len(data)
                        continue
                    rebooted.set()
                dst.sendall(data)
        except OSError:
            pass
        finally:
            shut_down(src, dst)

    def _board_to_host(self, src: socket.socket, dst: socket.socket,
                       rebooted: threading.Event) -> None:
        try:
            while data := src.recv(65536):
                if rebooted.is_set() or (self.lose == "all" and self.reboots):
                    self.dropped += len(data)
                    continue
                dst.sendall(data)
        except OSError:
            pass
        finally:
            shut_down(src, dst)


class CutAt:
    """A PtyBootloader ``line_fault`` that, once ``limit`` host bytes have
    reached the ROM, calls ``action`` (kill or interrupt the flasher) from the
    ROM's own thread and drops every later byte until ``release()``: the flash
    stops at that byte count however late the test process gets the CPU."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.action: Callable[[], None] | None = None
        self.seen = 0
        self.cut = threading.Event()
        self._dropping = False

    def __call__(self, chunk: bytes) -> bytes:
        if self._dropping:
            return b""
        room = self.limit - self.seen
        self.seen += len(chunk)
        if room > len(chunk):
            return chunk
        self._dropping = True
        if self.action is not None:
            self.action()
        self.cut.set()
        return chunk[: max(room, 0)]

    def release(self) -> None:
        self._dropping = False
        self.limit = 1 << 62


def hello(url: str) -> rb.BoardInfo:
    """The HELLO of a fresh session on ``url`` (what the board reports now)."""
    with rb.connect(url) as board:
        assert board.info is not None
        return board.info


def read_exactly(port: serial.SerialBase, n: int, limit_s: float = 30.0) -> bytes:
    """``n`` bytes from ``port``; the generous limit only stops a broken run
    (a loaded machine may take long to deliver, never to be wrong)."""
    end = time.monotonic() + limit_s
    got = bytearray()
    while len(got) < n and time.monotonic() < end:
        got += port.read(n - len(got))
    return bytes(got)
