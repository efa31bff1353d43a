"""Flashing throughput as a share of the link's line rate (issue 8).

Setup: the ROM bootloader model runs in its own process on a pty
(``python -m rotorlink.sim.bootloader_server --baud B --flash-timing``), paced like a
real UART: every byte takes 11 bit times (start, 8 data, even parity, stop)
in each direction, and the model's sector-erase and word-program times (the
STM32F405 datasheet's typical values) delay its answers. The flasher runs
unchanged in this process (``flash_image``, read-back verify) on a stamped
image of random bytes (no 0xFF blocks, so every block is sent).

Figures, each against the line rate baud/11 bytes/s:

* write: image bytes / time of the WRITE MEMORY phase;
* write+verify: image bytes / time of the write and read-back phases
  (the issue's figure; goal 0.80);
* the protocol's own ceiling for each, from the bytes AN3155 puts on the
  line per 256-byte block, so the measured share can be read against what
  any AN3155 client could reach.

Erase time is reported apart (it is the flash's, not the link's).

A second run goes end to end through the emulator (REBOOT, the emulator's
ROM model, GO, HELLO) behind ``sim.bootloader_line.PacedLine``, a TCP proxy
with the same UART timing in both directions, once with read-back verify and
once with ``--verify boot-crc`` (the firmware's own CRC of its image after
GO: the time from GO to the confirming HELLO is the verify time).
"""

from __future__ import annotations

import argparse
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rotorlink.flash.flasher import flash_image
from rotorlink.flash.image import FLASH_BASE, HEADER_MAGIC, HEADER_OFFSET, stamp_file

GOAL = 0.80
BITS_PER_BYTE = 11  # 8E1 plus the start bit


def make_image(path: Path, size: int, seed: int = 8) -> None:
    rng = random.Random(seed)
    blob = bytearray(rng.randbytes(size))
    # a vector table a chip (and the emulator) starts from: the initial SP at
    # the top of SRAM, the reset handler in programmed flash past the header
    blob[0:4] = (0x2002_0000).to_bytes(4, "little")
    blob[4:8] = (FLASH_BASE + HEADER_OFFSET + 32 + 1).to_bytes(4, "little")
    header = bytearray(32)
    header[0:4] = HEADER_MAGIC.to_bytes(4, "little")
    header[4:6] = (1).to_bytes(2, "little")
    header[6:8] = (0x0405).to_bytes(2, "little")
    header[24:28] = FLASH_BASE.to_bytes(4, "little")
    blob[HEADER_OFFSET : HEADER_OFFSET + 32] = header
    path.write_bytes(bytes(blob))
    stamp_file(path, version=(9, 9, 9))


def ceilings() -> tuple[float, float]:
    """Payload share of the line for WRITE and for WRITE + READ of 256 bytes."""
    write_host = 2 + 5 + 1 + 256 + 1  # command, address, N, data, checksum
    write_rom = 3  # three ACKs
    read_host = 2 + 5 + 2  # command, address, N and its complement
    read_rom = 3 + 256  # ACKs and the data
    write = 256 / (write_host + write_rom)
    both = 256 / (write_host + write_rom + read_host + read_rom)
    return write, both


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baud", type=int, default=115200)
    parser.add_argument("--size", type=int, default=48 * 1024, help="image bytes")
    parser.add_argument("--no-emulator", action="store_true", help="only the pty model run")
    parser.add_argument("--repeat", type=int, default=3, help="pty model runs (median shown)")
    args = parser.parse_args(argv)
    line_rate = args.baud / BITS_PER_BYTE
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        image = Path(tmp) / "bench.bin"
        make_image(image, args.size)
        server = subprocess.Popen(
            [sys.executable, "-m", "rotorlink.sim.bootloader_server", "--baud", str(args.baud),
             "--flash-timing"],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        try:
            assert server.stdout is not None
            line = server.stdout.readline()
            pty = dict(kv.split("=", 1) for kv in line.split()[1:])["pty"]
            for _ in range(args.repeat):
                t0 = time.monotonic()
                r = flash_image(image, pty, enter="auto", confirm=False)
                runs.append((r, time.monotonic() - t0))
        finally:
            server.terminate()
            server.wait(10)
    # the median run by write+verify time (the machine is shared: one run can stall)
    runs.sort(key=lambda rt: rt[0].write_s + rt[0].verify_s)
    result, total = runs[len(runs) // 2]
    spread = ", ".join(f"{r.write_verify_rate / line_rate:.3f}" for r, _ in runs)
    write_ratio = result.write_rate / line_rate
    both_ratio = result.write_verify_rate / line_rate
    cw, cb = ceilings()
    print(f"bench-flash: {args.size} B image at {args.baud} baud 8E1, line rate "
          f"{line_rate:.0f} B/s, model paced per byte; median of {len(runs)} runs "
          f"(write+verify shares {spread})")
    print(f"  erase   {result.erase_s:6.2f} s  sectors {list(result.sectors)} (flash time)")
    print(f"  write   {result.write_rate:7.0f} B/s = {write_ratio:.3f} of line rate "
          f"(AN3155 ceiling {cw:.3f}; {write_ratio / cw:.3f} of it); goal {GOAL:.2f}: "
          f"ratio to goal {write_ratio / GOAL:.2f}")
    print(f"  write+verify {result.write_verify_rate:7.0f} B/s = {both_ratio:.3f} of line rate "
          f"(AN3155 ceiling {cb:.3f} with read-back; {both_ratio / cb:.3f} of it); "
          f"goal {GOAL:.2f}: ratio to goal {both_ratio / GOAL:.2f}")
    print(f"  whole flash_image call {total:.2f} s")
    if not args.no_emulator:
        emulator_runs(args.baud, args.size, line_rate, args.repeat)
    return 0


def emulator_runs(baud: int, size: int, line_rate: float, repeat: int) -> None:
    from rotorlink.sim.bootloader_line import PacedLine
    from rotorlink.sim.client import launch

    with tempfile.TemporaryDirectory() as tmp:
        print(f"bench-flash: through the emulator behind a {baud} baud 8E1 paced line")
        with launch(rig="still", speed="real") as emu:
            mode = ModeWatch(emu)
            try:
                for n, verify in enumerate(("readback", "boot-crc")):
                    runs = []
                    for k in range(repeat):
                        image = Path(tmp) / f"emu{n}{k}.bin"
                        make_image(image, size, seed=20 + 10 * n + k)
                        # the ROM at `baud`, the firmware's protocol link at 921600
                        paced = PacedLine(emu.url, baud=lambda: baud if mode.rom else 921600)
                        with paced as line:
                            t0 = time.monotonic()
                            r = flash_image(image, line.url, verify=verify)
                            runs.append((r, time.monotonic() - t0))
                        assert r.board is not None and r.board.image_state == "VALID"
                    runs.sort(key=lambda rt: rt[0].write_s + rt[0].verify_s)
                    r, total = runs[len(runs) // 2]
                    ratio = r.write_verify_rate / line_rate
                    print(f"  {verify:9s} write {r.write_rate / line_rate:.3f}, write+verify "
                          f"{r.write_verify_rate:6.0f} B/s = {ratio:.3f} of line rate "
                          f"(verify {r.verify_s:.2f} s); goal {GOAL:.2f}: ratio to goal "
                          f"{ratio / GOAL:.2f}; whole command {total:.2f} s; median of {repeat}")
            finally:
                mode.stop()


class ModeWatch:
    """Polls the emulator's mode (firmware or ROM bootloader) every 10 ms."""

    def __init__(self, emu: object) -> None:
        import threading

        self.emu = emu
        self.rom = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.01):
            self.rom = self.emu.truth()["mode"] == "bootloader"  # type: ignore[attr-defined]

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)


if __name__ == "__main__":
    raise SystemExit(main())
