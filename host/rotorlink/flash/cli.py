"""``rotorlink flash IMAGE URL``: a thin wrapper over :func:`flash_image`."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rotorlink.flash.flasher import (
    BOOTLOADER_BAUD,
    ENTER_MODES,
    PROTOCOL_BAUD,
    VERIFY_MODES,
    FlashResult,
    flash_image,
)
from rotorlink.flash.image import parse_int


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "flash",
        help="flash a firmware image through the STM32 ROM bootloader",
        description="Check IMAGE, put the board at URL into its ROM bootloader, erase the "
        "sectors the image needs, write, verify, start it and confirm it runs the new version. "
        "Running the same command again after an interruption completes the job.",
    )
    p.add_argument("image", help="firmware image: .elf, .hex or .bin")
    p.add_argument("url", help="serial port or URL of the board (e.g. /dev/ttyUSB0)")
    p.add_argument("--base", help=".bin only: flash address of the first byte (0x08000000)")
    p.add_argument(
        "--enter",
        choices=ENTER_MODES,
        default="auto",
        help="how to reach the bootloader: auto (ROM if it answers, else REBOOT over the "
        "protocol), reboot, lines (DTR=BOOT0, RTS=NRST), bootloader (already there)",
    )
    p.add_argument("--invert-lines", action="store_true", help="DTR/RTS wired active-low")
    p.add_argument("--baud", type=int, default=BOOTLOADER_BAUD, help="bootloader baud (8E1)")
    p.add_argument(
        "--protocol-baud", type=int, default=PROTOCOL_BAUD, help="firmware link baud (8N1)"
    )
    p.add_argument("--retries", type=int, default=3, help="repeats of a NACKed command")
    p.add_argument(
        "--verify",
        choices=VERIFY_MODES,
        default="readback",
        help="readback (read every block back, name the first bad address), boot-crc (the "
        "firmware's own CRC check after GO: faster) or none",
    )
    p.add_argument("--no-go", action="store_true", help="stay in the bootloader afterwards")
    p.add_argument("--no-confirm", action="store_true", help="do not reconnect after GO")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


@contextmanager
def _progress(enabled: bool) -> Iterator[Callable[[str, int, int], None] | None]:
    if not enabled:
        yield None
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        DownloadColumn,
        Progress,
        TaskID,
        TextColumn,
        TimeRemainingColumn,
        TransferSpeedColumn,
    )

    columns = (
        TextColumn("{task.description:>6}"),
        BarColumn(),
        DownloadColumn(),
        TransferSpeedColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=Console(stderr=True), transient=False) as bar:
        tasks: dict[str, TaskID] = {}

        erase_t0 = [0.0]

        def update(phase: str, done: int, total: int) -> None:
            if phase == "erase":  # sectors, not bytes: a line before and after
                if done == 0:
                    erase_t0[0] = time.monotonic()
                    bar.console.print(f"erasing {total} sector(s) ...")
                else:
                    bar.console.print(f"erased in {time.monotonic() - erase_t0[0]:.1f} s")
                return
            if phase not in tasks:
                tasks[phase] = bar.add_task(phase, total=total)
            bar.update(tasks[phase], completed=done)

        yield update


def _flash(
    args: argparse.Namespace, base: int | None, progress: Callable[[str, int, int], None] | None
) -> FlashResult:
    return flash_image(
        args.image,
        args.url,
        base=base,
        enter=args.enter,
        baudrate=args.baud,
        protocol_baudrate=args.protocol_baud,
        invert_lines=args.invert_lines,
        verify=args.verify,
        go=not args.no_go,
        confirm=not (args.no_confirm or args.no_go),
        retries=args.retries,
        progress=progress,
    )


def run(args: argparse.Namespace) -> int:
    base = parse_int(args.base) if args.base is not None else None
    try:
        with _progress(not args.quiet) as progress:
            result = _flash(args, base, progress)
    except KeyboardInterrupt:
        print(
            "rotorlink: interrupted: the board stays in its bootloader; run the same "
            "command again to complete the flash",
            file=sys.stderr,
        )
        return 130
    h = result.header
    line = (
        f"flashed {args.image}: firmware {h.version_str} build 0x{h.build_id:08X}, "
        f"{result.image_bytes} bytes, sectors {','.join(map(str, result.sectors))}, "
        f"bootloader {result.entered}; write {result.write_rate:.0f} B/s"
    )
    if result.entered == "reboot-unacked":
        line += " (the REBOOT's ACK was lost; the ROM bootloader answered the sync)"
    if args.verify != "none":
        line += f", write+verify ({args.verify}) {result.write_verify_rate:.0f} B/s"
    if result.board is not None:
        line += f"; board runs {result.board.firmware} (image {result.board.image_state})"
    print(line)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m rotorlink.flash``: the same command without the rotorlink CLI."""
    from rotorlink.errors import RotorlinkError

    parser = argparse.ArgumentParser(prog="python -m rotorlink.flash")
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub)
    args = parser.parse_args(["flash", *(sys.argv[1:] if argv is None else argv)])
    try:
        return int(args.func(args))
    except RotorlinkError as exc:
        print(f"rotorlink: error: {exc}", file=sys.stderr)
        return 1
