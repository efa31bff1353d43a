"""`rotorlink ports`: the serial ports, and which of them answer HELLO."""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from dataclasses import dataclass

from serial.tools import list_ports

from rotorlink.board import Board, BoardInfo
from rotorlink.errors import RotorlinkError
from rotorlink.transport import DEFAULT_BAUD, open_transport

PROBE_TIMEOUT = 0.3


@dataclass(frozen=True)
class PortReport:
    """One serial port: what the OS says, and what answered HELLO on it."""

    device: str
    description: str
    hwid: str
    board: BoardInfo | None
    problem: str | None
    """Why no board was found (no answer, permission, catalogue mismatch...)."""


def probe(device: str, timeout: float = PROBE_TIMEOUT, baudrate: int = DEFAULT_BAUD) -> BoardInfo:
    """Open `device`, do the HELLO handshake, close it; the board's identity.
    Raises the transport's or the handshake's error."""
    transport = open_transport(device, baudrate=baudrate)
    try:
        board = Board(transport, timeout=timeout)
    except BaseException:
        transport.close()
        raise
    try:
        assert board.info is not None
        return board.info
    finally:
        board.close()


def scan(
    extra: Iterable[str] = (), timeout: float = PROBE_TIMEOUT, baudrate: int = DEFAULT_BAUD
) -> list[PortReport]:
    """Every serial port the OS lists (plus `extra` device paths), probed."""
    found = [(p.device, p.description or "", p.hwid or "") for p in list_ports.comports()]
    known = {d for d, _, _ in found}
    found += [(d, "given on the command line", "") for d in extra if d not in known]
    reports = []
    for device, description, hwid in sorted(found):
        try:
            info: BoardInfo | None = probe(device, timeout, baudrate)
            problem = None
        except RotorlinkError as exc:
            info, problem = None, str(exc)
        reports.append(PortReport(device, description, hwid, info, problem))
    return reports


def format_report(r: PortReport) -> str:
    if r.board is not None:
        b = r.board
        what = (
            f"rotorlink board 0x{b.board_id:04x} serial {b.board_serial} on {b.platform}, "
            f"firmware {b.firmware} build {b.build_id:08x}"
        )
    else:
        what = f"no board ({r.problem})"
    desc = f" [{r.description}]" if r.description and r.description != "n/a" else ""
    return f"{r.device}{desc}: {what}"


def run(args: argparse.Namespace) -> int:
    reports = scan(args.extra, args.timeout, args.baud)
    if not reports:
        print("no serial ports found")
        return 0
    for r in reports:
        print(format_report(r))
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("ports", help="list serial ports and which answer HELLO")
    p.add_argument("extra", nargs="*", metavar="DEVICE", help="also probe these (ptys, ...)")
    p.add_argument("--timeout", type=float, default=PROBE_TIMEOUT, help="seconds per port")
    p.add_argument("--baud", type=int, default=DEFAULT_BAUD)
    p.set_defaults(func=run)
