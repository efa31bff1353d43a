"""A recorded log as a MAVLink telemetry log (``.tlog``): the MAVLink 2
stream the forwarder would have sent for it (:mod:`rotorlink.forward.mavlink`),
each packet behind its host receive time as 8 big-endian bytes of
microseconds since the Unix epoch: the format MAVProxy writes and
``mavlogdump.py``, Mission Planner and QGroundControl replay."""

from __future__ import annotations

import os
import struct
from collections.abc import Callable
from pathlib import Path

from rotorlink.board import Sample
from rotorlink.forward.mavlink import HEARTBEAT_PERIOD_NS, MavlinkTranslator
from rotorlink.protocol.codec import DecodeError, StreamDecoder
from rotorlink.protocol.log import LogReader

from .errors import ExportError
from .schema import time_field

_T = struct.Struct(">Q")
_WRAP = 1 << 32


def _everything(_name: str) -> bool:
    return True


def log_to_tlog(src: str | os.PathLike[str], dst: str | os.PathLike[str], raw: bool = False,
                imu: str = "SCALED_IMU", want: Callable[[str], bool] = _everything) -> int:
    """Write ``dst`` from the log ``src`` (or, with ``raw``, a bare byte capture, stamped
    from time 0); returns the number of MAVLink packets written."""
    src, dst = Path(src), Path(dst)
    if dst.is_dir():
        raise ExportError(f"{dst}: is a directory; give the tlog a file name")
    try:
        records = ([(0, src.read_bytes())] if raw
                   else ((r.t_ns, r.data) for r in LogReader(src)))
        out = open(dst, "xb")  # noqa: SIM115 (closed below)
    except FileExistsError:
        raise ExportError(f"{dst}: already exists (choose another name)") from None
    except OSError as e:
        raise ExportError(f"cannot convert {src} to {dst}: {e.strerror or e}") from e
    translator = MavlinkTranslator(imu=imu)
    decoder = StreamDecoder()
    last32: dict[str, int] = {}
    high: dict[str, int] = {}
    packets = 0
    next_heartbeat: int | None = None
    with out:
        try:
            for t_ns, data in records:
                stamp = _T.pack(max(0, t_ns) // 1000)
                chunk = bytearray()
                # HEARTBEAT at 1 Hz of host time, as the forwarder's timer sends it
                if next_heartbeat is None or t_ns >= next_heartbeat:
                    next_heartbeat = (t_ns if next_heartbeat is None else next_heartbeat) \
                        + HEARTBEAT_PERIOD_NS
                    if want("HEARTBEAT"):
                        chunk += stamp
                        chunk += translator.heartbeat()
                        packets += 1
                for ev in decoder.feed(data):
                    if isinstance(ev, DecodeError):
                        continue
                    tf = time_field(ev.spec)
                    t_board = None
                    if tf is not None:
                        t32 = int(ev.field(tf))
                        # unwrap per stream: a step back of over half the range is a wrap
                        prev = last32.get(ev.name)
                        if prev is not None and t32 < prev - (_WRAP >> 1):
                            high[ev.name] = high.get(ev.name, 0) + _WRAP
                        last32[ev.name] = t32
                        t_board = t32 + high.get(ev.name, 0)
                    for _name, packet in translator.translate(Sample(ev, t_board, t_ns), want,
                                                              t_ns):
                        chunk += stamp
                        chunk += packet
                        packets += 1
                out.write(chunk)
        except OSError as e:
            raise ExportError(f"{dst}: write failed: {e.strerror or e}") from e
    return packets


__all__ = ["log_to_tlog"]
