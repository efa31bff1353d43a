"""`rotorlink info URL`: what the board is, its firmware, sensors and counters."""

from __future__ import annotations

import argparse
import time
from typing import Any

from rotorlink.board import Board, enum_name
from rotorlink.cliutil import add_connection_args, open_session
from rotorlink.jsonutil import dumps
from rotorlink.protocol.catalogue import ENUMS

STATUS_COUNTERS = (
    "frames_ok",
    "crc_errors",
    "seq_gaps",
    "decode_errors",
    "rx_overruns",
    "tx_dropped",
    "outputs_clamped",
    "outputs_rejected",
    "failsafe_events",
    "imu_errors",
    "gps_errors",
    "range_errors",
    "loadcell_errors",
    "rc_errors",
)


def _sensor_names(mask: int) -> list[str]:
    return [n for n, bit in sorted(ENUMS["sensor_bit"].items(), key=lambda kv: kv[1])
            if mask >> bit & 1]


def board_report(board: Board, wait_status: float = 1.0) -> dict[str, Any]:
    """Identity (HELLO), the latest STATUS and the link counters, as a dict."""
    deadline = time.monotonic() + wait_status
    while board.status is None and time.monotonic() < deadline:
        board.check()
        time.sleep(0.01)
    info = board.info
    report: dict[str, Any] = {
        "url": board.transport.url,
        "board_id": f"0x{info.board_id:04x}",
        "board_serial": info.board_serial,
        "platform": info.platform,
        "firmware": info.firmware,
        "build_id": f"{info.build_id:08x}",
        "image_state": info.image_state,
        "reset_cause": info.reset_cause,
        "protocol": info.proto_version,
        "catalogue_hash": f"0x{info.catalogue_hash:08x}",
        "capabilities": sorted(info.capabilities),
        "sensors_fitted": sorted(info.sensors),
    }
    clock = board.clock
    report["clock"] = {
        "board_time_us": clock.board_time_us,
        "offset_ns": clock.offset_ns,
        "uncertainty_us": clock.uncertainty_ns / 1000,
    }
    st = board.status
    if st is not None:
        d = st.to_dict()
        present, healthy = d["sensors_present"], d["sensors_healthy"]
        report["status"] = {
            "uptime_s": d["uptime_ms"] / 1000,
            "arm_state": enum_name("arm_state", d["arm_state"]),
            "failsafe": enum_name("failsafe_state", d["failsafe"]),
            "output_source": enum_name("output_source", d["output_source"]),
            "sensors": {
                n: ("healthy" if healthy >> ENUMS["sensor_bit"][n] & 1 else "unhealthy")
                for n in _sensor_names(present)
            },
            "loop_max_us": d["loop_max_us"],
            "load_percent": round(d["load_permille"] / 10, 1),
            "battery_v": d["battery_mv"] / 1000,
            "counters": {k: d[k] for k in STATUS_COUNTERS},
        }
    else:
        report["status"] = None
    c = board.counters
    report["host_counters"] = {
        "frames_ok": c.frames_ok,
        "decode_errors": c.decode_errors,
        "seq_gaps": c.seq_gaps,
        "bytes_in": c.bytes_in,
        "bytes_out": c.bytes_out,
    }
    return report


def format_report(r: dict[str, Any]) -> str:
    lines = [
        f"board      {r['board_id']} serial {r['board_serial']} ({r['platform']}) at {r['url']}",
        f"firmware   {r['firmware']} build {r['build_id']}, image {r['image_state']}, "
        f"reset cause {r['reset_cause']}",
        f"protocol   {r['protocol']}, catalogue {r['catalogue_hash']}",
        f"fitted     {', '.join(r['sensors_fitted']) or 'none'}; "
        f"capabilities {', '.join(r['capabilities']) or 'none'}",
    ]
    lines.append(
        f"clock      board {r['clock']['board_time_us'] / 1e6:.3f} s, "
        f"aligned to +-{r['clock']['uncertainty_us']:.0f} us"
    )
    st = r["status"]
    if st is None:
        lines.append("status     no STATUS received")
    else:
        sensors = ", ".join(f"{n} {h}" for n, h in st["sensors"].items()) or "none present"
        lines += [
            f"status     up {st['uptime_s']:.1f} s, {st['arm_state']}, failsafe {st['failsafe']}, "
            f"outputs from {st['output_source']}, battery {st['battery_v']:.2f} V",
            f"sensors    {sensors}",
            f"loop       max {st['loop_max_us']} us, load {st['load_percent']} %",
            "board      " + ", ".join(f"{k} {v}" for k, v in st["counters"].items()),
        ]
    h = r["host_counters"]
    errs = ", ".join(f"{k} {v}" for k, v in h["decode_errors"].items()) or "no errors"
    lines.append(
        f"host       frames {h['frames_ok']}, seq gaps {h['seq_gaps']}, {errs}, "
        f"{h['bytes_in']} B in, {h['bytes_out']} B out"
    )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    with open_session(args) as board:
        report = board_report(board, wait_status=max(args.timeout, 0.5))
    print(dumps(report, indent=2) if args.json else format_report(report))
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("info", help="board identity, firmware, sensors and counters")
    add_connection_args(p, url_required=False)
    p.add_argument("--json", action="store_true",
                   help="print the report as JSON (strict: null for no value)")
    p.set_defaults(func=run)
