"""The ROM bootloader model alone on a pty, optionally paced at a baud rate.

For flashing tests and benchmarks that need the bootloader but not the
whole emulator, and for the independent ``stm32flash`` tool::

    python -m rotorlink.sim.bootloader_server [--baud 115200] [--flash-timing] \
        [--image fw.bin] [--dump out.bin]

prints one line on stdout, then serves until SIGTERM/SIGINT::

    rotorlink-bootloader: pty=/dev/pts/7 baud=115200 pid=4242

and, whenever GO is accepted, ``go=0x08000000`` on a line of its own; the
model then resets and waits for the autobaud byte again, as a board whose
BOOT0 pin is held high comes back to its ROM. On exit the flash content
goes to ``--dump`` if given.

Pacing (``--baud B`` > 0) models a UART: a byte the host wrote arrives
``11 / B`` seconds after the previous one (8 data bits, even parity, one
stop bit and the start bit: what the ROM bootloader uses), and the answer
goes out byte by byte at the same rate after the command is complete. With
``--flash-timing`` the model's erase and program times (DS8626 typical
values, see ``sim.bootloader``) delay the answer too. ``--baud 0`` serves as
fast as the pty allows. In Python, :class:`PtyBootloader` runs the same loop
in a thread.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import select
import signal
import sys
import threading
import time
import tty
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path

from rotorlink.sim.bootloader import PRODUCT_ID, FlashMemory, RomBootloader

BITS_PER_BYTE_8E1 = 11


class PtyBootloader:
    """Serve a :class:`RomBootloader` on a fresh pty (``self.pty`` is the path)."""

    def __init__(
        self,
        flash: FlashMemory | None = None,
        *,
        baud: int = 0,
        flash_timing: bool = False,
        on_go: Callable[[int], None] | None = None,
        product_id: int = PRODUCT_ID,
        line_fault: Callable[[bytes], bytes] | None = None,
    ) -> None:
        """``line_fault`` (tests) transforms each chunk of host bytes on the line,
        to model corruption between adapter and chip."""
        if baud < 0:
            raise ValueError(f"baud must be >= 0, got {baud}")
        self.flash = flash if flash is not None else FlashMemory()
        self.rom = RomBootloader(self.flash, product_id=product_id)
        self.line_fault = line_fault
        self.baud = baud
        self.byte_time = BITS_PER_BYTE_8E1 / baud if baud else 0.0
        self.flash_timing = flash_timing
        self.on_go = on_go
        self.go_addresses: list[int] = []
        self.bytes_in = 0
        self.bytes_out = 0
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.pty = os.ttyname(self._slave)
        self._stop_r, self._stop_w = os.pipe()
        self._thread: threading.Thread | None = None
        self._closed = False

    # ------------------------------------------------------------ lifecycle

    def start(self) -> PtyBootloader:
        self._thread = threading.Thread(target=self.serve, name="rom-bootloader", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._closed:
            return
        with contextlib.suppress(OSError):
            os.write(self._stop_w, b"x")
        if self._thread is not None:
            self._thread.join(5.0)
        self._closed = True
        for fd in (self._master, self._slave, self._stop_r, self._stop_w):
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self) -> PtyBootloader:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------ loop

    def serve(self) -> None:
        """Run until stop() (or the stop pipe) is signalled."""
        rx: deque[tuple[float, int]] = deque()  # (arrival time, byte)
        tx: deque[tuple[float, int]] = deque()  # (due time, byte)
        last_rx = 0.0
        last_tx = 0.0
        while True:
            now = time.monotonic()
            due = [q[0][0] for q in (rx, tx) if q]
            # select, not poll: poll rounds its timeout up to whole milliseconds,
            # about one byte time at 115200, which would skew the pacing.
            timeout = max(0.0, min(due) - now) if due else 0.2
            readable, _, _ = select.select([self._master, self._stop_r], [], [], timeout)
            if self._stop_r in readable:
                return
            if self._master in readable:
                try:
                    data = os.read(self._master, 4096)
                except (BlockingIOError, InterruptedError):
                    data = b""
                except OSError:
                    time.sleep(0.01)  # no client on the slave side right now
                    data = b""
                if data and self.line_fault is not None:
                    data = self.line_fault(data)
                now = time.monotonic()
                for b in data:
                    last_rx = max(now, last_rx) + self.byte_time
                    rx.append((last_rx, b))
                self.bytes_in += len(data)
            now = time.monotonic()
            if rx and rx[0][0] <= now:
                batch = bytearray()
                arrived = now
                while rx and rx[0][0] <= now:
                    arrived, b = rx.popleft()
                    batch.append(b)
                out = self.rom.feed(bytes(batch))
                busy = self.rom.take_busy_s()
                ready = arrived + (busy if self.flash_timing else 0.0)
                for b in out:
                    last_tx = max(ready, last_tx) + self.byte_time
                    tx.append((last_tx, b))
                if self.rom.go_requested is not None:
                    address = self.rom.go_requested
                    self.go_addresses.append(address)
                    if self.on_go is not None:
                        self.on_go(address)
                    self.rom.reset()
                    rx.clear()
            now = time.monotonic()
            if tx and tx[0][0] <= now:
                chunk = bytearray()
                while tx and tx[0][0] <= now:
                    chunk.append(tx.popleft()[1])
                self._write_all(bytes(chunk))

    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                n = os.write(self._master, view)
            except BlockingIOError:
                select.select([], [self._master], [], 0.05)
                continue
            self.bytes_out += n
            view = view[n:]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m rotorlink.sim.bootloader_server",
        description="the STM32F405 ROM bootloader model (AN3155) on a pty",
    )
    parser.add_argument("--baud", type=int, default=0, help="pace bytes at this rate, 8E1 (0: off)")
    parser.add_argument("--flash-timing", action="store_true", help="model erase/program time")
    parser.add_argument("--image", type=Path, help="raw .bin loaded at 0x08000000 at start")
    parser.add_argument("--dump", type=Path, help="write the flash content here on exit")
    args = parser.parse_args(argv)
    if args.baud < 0:
        parser.error(f"--baud must be >= 0, got {args.baud}")
    flash = FlashMemory()
    if args.image is not None:
        try:
            flash.load(args.image.read_bytes())
        except (OSError, ValueError) as exc:
            parser.error(f"--image {args.image}: {exc}")

    def go(address: int) -> None:
        print(f"go=0x{address:08X}", flush=True)

    server = PtyBootloader(flash, baud=args.baud, flash_timing=args.flash_timing, on_go=go)
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    server.start()
    print(f"rotorlink-bootloader: pty={server.pty} baud={args.baud} pid={os.getpid()}", flush=True)
    while not stop.wait(0.2):
        pass
    server.stop()
    if args.dump is not None:
        args.dump.write_bytes(bytes(flash.data))
    print(f"bytes_in={server.bytes_in} bytes_out={server.bytes_out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
