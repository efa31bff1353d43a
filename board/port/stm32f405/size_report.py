#!/usr/bin/env python3
"""Flash and static RAM of a firmware ELF against the image budget.

Flash = every byte stored in flash (vector table, header, code, constants,
padding, the .data initialisers); static RAM = .data + .bss + .noinit (the stack is
reported apart). Standard library only: reads `arm-none-eabi-size -A`.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

FLASH_SECTIONS = (".text", ".ARM.exidx", ".data")  # .text opens with vectors and header
RAM_SECTIONS = (".data", ".bss", ".noinit")
FLASH_START, FLASH_END = 0x08000000, 0x08100000
# PX4IO's image on its STM32F100 (issue 3): the peer the flash figure is compared with.
PX4IO_FLASH_BYTES = 58 * 1024


class SizeError(Exception):
    """The ELF could not be measured."""


def sections(elf: Path, size_tool: str = "arm-none-eabi-size") -> dict[str, tuple[int, int]]:
    """Section name -> (size, address) from `size -A`."""
    if not elf.is_file():
        raise SizeError(f"{elf}: no such file (run make firmware)")
    try:
        out = subprocess.run([size_tool, "-A", str(elf)], check=True, capture_output=True,
                             text=True).stdout
    except FileNotFoundError as e:
        raise SizeError(f"{size_tool} not found: install gcc-arm-none-eabi") from e
    except subprocess.CalledProcessError as e:
        raise SizeError(f"{size_tool} failed on {elf}: {e.stderr.strip()}") from e
    found: dict[str, tuple[int, int]] = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0].startswith(".") and parts[1].isdigit():
            found[parts[0]] = (int(parts[1]), int(parts[2]))
    if ".text" not in found:
        raise SizeError(f"{elf}: no .text section: not a firmware image")
    return found


def measure(elf: Path) -> tuple[int, int, int]:
    """(flash bytes, static RAM bytes, stack bytes)."""
    s = sections(elf)
    # Everything from the image start to the end of the last flash section
    # (alignment gaps included), then the .data initialisers stored after it.
    ends = [addr + size for name, (size, addr) in s.items()
            if FLASH_START <= addr < FLASH_END and name in FLASH_SECTIONS]
    flash = max(ends) - FLASH_START + s.get(".data", (0, 0))[0]
    ram = sum(s.get(n, (0, 0))[0] for n in RAM_SECTIONS)
    return flash, ram, s.get(".stack", (0, 0))[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("elf", type=Path)
    ap.add_argument("--flash-budget", type=int, required=True, help="bytes")
    ap.add_argument("--ram-budget", type=int, required=True, help="bytes")
    ap.add_argument("--check", action="store_true", help="exit 1 if over a budget")
    ap.add_argument("--bench", action="store_true", help="print the benchmark figures")
    args = ap.parse_args(argv)
    try:
        flash, ram, stack = measure(args.elf)
    except SizeError as e:
        print(f"size_report: error: {e}", file=sys.stderr)
        return 2
    fr = flash / args.flash_budget
    rr = ram / args.ram_budget
    if args.bench:
        print(f"bench fw-size: flash {flash} B = {fr:.2f}x the"
              f" {args.flash_budget // 1024} KiB goal,"
              f" {flash / PX4IO_FLASH_BYTES:.2f}x PX4IO's 58 KiB image")
        print(f"bench fw-size: static RAM {ram} B = {rr:.2f}x the"
              f" {args.ram_budget // 1024} KiB goal"
              f" (+ {stack} B stack)")
    else:
        print(f"{args.elf.name}: flash {flash} B ({flash / 1024:.1f} KiB) of"
              f" {args.flash_budget // 1024} KiB budget ({100 * fr:.0f}%);"
              f" static RAM {ram} B ({ram / 1024:.1f} KiB) of {args.ram_budget // 1024} KiB"
              f" ({100 * rr:.0f}%), stack {stack} B")
    if args.check and (flash > args.flash_budget or ram > args.ram_budget):
        print(f"size_report: {args.elf.name} is over budget: flash {flash}/{args.flash_budget} B,"
              f" RAM {ram}/{args.ram_budget} B", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
