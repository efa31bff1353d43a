"""`rotorlink decode FILE`: a recorded log to CSV (one file per message type,
SI units in the header) or to NumPy `.npz` (one per message type).

Decoding is `rotorlink.protocol.batch.decode_log` (vectorised, no Python per
frame); the columns are built with numpy, so a log decodes at batch speed.

Columns: `t_host_ns` (host receive time, when decoded from a log),
`t_board_us` (the message's board timestamp unwrapped to 64 bits, for
messages that carry one), `seq`, then every field in SI units (`raw * scale
+ offset` in the catalogue's unit), arrays as `name[i]`, enums by name in
CSV (raw values in .npz), the TEXT tail as text."""

from __future__ import annotations

import argparse
import csv
import io
import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rotorlink.errors import RotorlinkError
from rotorlink.protocol.batch import Capture, decode_log
from rotorlink.protocol.catalogue import ENUMS, message_spec
from rotorlink.protocol.log import MAGIC

_WRAP = 1 << 32
FORMATS = ("csv", "npz", "parquet", "mcap", "tlog")
ONE_FILE_FORMATS = ("mcap", "tlog")


class DecodeFailed(RotorlinkError):
    """The input cannot be decoded, or the output cannot be written."""


@dataclass(frozen=True)
class Column:
    name: str
    unit: str
    values: np.ndarray
    enum: str | None = None

    @property
    def header(self) -> str:
        return f"{self.name} ({self.unit})" if self.unit else self.name


def unwrap_us(t32: np.ndarray) -> np.ndarray:
    """u32 microseconds -> int64, unwrapping every step back of over 2^31."""
    t = t32.astype(np.int64)
    if len(t) < 2:
        return t
    d = np.diff(t)
    d[d < -(1 << 31)] += _WRAP
    d[d > (1 << 31)] -= _WRAP
    out = np.empty_like(t)
    out[0] = t[0]
    np.cumsum(d, out=out[1:])
    out[1:] += t[0]
    return out


def _field(rows: np.ndarray, name: str, attr: str) -> np.ndarray:
    """A field's column; the batch decoder names reserved ones by attribute."""
    names = rows.dtype.names or ()
    return rows[name if name in names else attr]


def columns(capture: Capture, name: str) -> list[Column]:
    """The SI columns of one message type."""
    spec = message_spec(name)
    rows = capture[name]
    cols: list[Column] = []
    if capture.host_time:
        cols.append(Column("t_host_ns", "ns", rows["t_host_ns"]))
    for tname in ("t_us", "t0_us"):
        if tname in spec.by_name:
            cols.append(Column("t_board_us", "us", unwrap_us(rows[tname])))
    cols.append(Column("seq", "", rows["seq"]))
    for f in spec.fields:
        if f.is_tail:
            raw = _field(rows, f.name, f.attr)
            lens = _field(rows, f.name + "_len", f.attr + "_len")
            text = np.array(
                [bytes(b[:n]).decode("utf-8", "replace") for b, n in zip(raw, lens, strict=True)],
                dtype=object,
            )
            cols.append(Column(f.name, "", text))
            continue
        raw = _field(rows, f.name, f.attr)
        scaled = f.scale != 1.0 or f.offset != 0.0
        values = raw * f.scale + f.offset if scaled else raw
        if f.is_array:
            for i in range(f.count):
                cols.append(Column(f"{f.name}[{i}]", f.unit, values[:, i], f.enum))
        else:
            cols.append(Column(f.name, f.unit, values, f.enum))
    return cols


def _enum_names(enum: str, values: np.ndarray) -> list[str]:
    names = {v: k for k, v in ENUMS[enum].items()}
    return [names.get(int(v), str(int(v))) for v in values.tolist()]


def write_csv(capture: Capture, out_dir: Path, stem: str) -> list[Path]:
    """One CSV per message type present: `<stem>.<NAME>.csv`."""
    paths = []
    for name in capture.names():
        cols = columns(capture, name)
        lists: list[list[Any]] = []
        fmts: list[str] = []
        for c in cols:
            if c.enum:
                lists.append(_enum_names(c.enum, c.values))
                fmts.append("%s")
            elif c.values.dtype.kind == "f":
                lists.append(c.values.tolist())
                fmts.append("%.9g")
            elif c.values.dtype == object:
                lists.append(c.values.tolist())
                fmts.append("%s")
            else:
                lists.append(c.values.tolist())
                fmts.append("%d")
        path = out_dir / f"{stem}.{name}.csv"
        needs_quoting = any(c.values.dtype == object for c in cols)
        try:
            with open(path, "w", newline="") as fh:
                if needs_quoting:
                    w = csv.writer(fh)
                    w.writerow([c.header for c in cols])
                    w.writerows(zip(*lists, strict=True))
                else:
                    fh.write(",".join(c.header for c in cols) + "\n")
                    line = ",".join(fmts) + "\n"
                    buf = io.StringIO()
                    for row in zip(*lists, strict=True):
                        buf.write(line % row)
                    fh.write(buf.getvalue())
        except OSError as exc:
            raise DecodeFailed(f"cannot write {path}: {exc.strerror or exc}") from exc
        paths.append(path)
    return paths


def write_npz(capture: Capture, out_dir: Path, stem: str) -> list[Path]:
    """One .npz per message type present: `<stem>.<NAME>.npz`, one array per
    field (SI; arrays 2-D), plus `units` (JSON of field -> unit)."""
    paths = []
    for name in capture.names():
        spec = message_spec(name)
        rows = capture[name]
        arrays: dict[str, np.ndarray] = {}
        units: dict[str, str] = {}
        if capture.host_time:
            arrays["t_host_ns"] = rows["t_host_ns"]
            units["t_host_ns"] = "ns"
        for tname in ("t_us", "t0_us"):
            if tname in spec.by_name:
                arrays["t_board_us"] = unwrap_us(rows[tname])
                units["t_board_us"] = "us"
        arrays["seq"] = rows["seq"]
        for f in spec.fields:
            if f.is_tail:
                arrays[f.name] = _field(rows, f.name, f.attr)
                arrays[f.name + "_len"] = _field(rows, f.name + "_len", f.attr + "_len")
                continue
            raw = _field(rows, f.name, f.attr)
            scaled = f.scale != 1.0 or f.offset != 0.0
            arrays[f.name] = raw * f.scale + f.offset if scaled else raw
            units[f.name] = f.unit
        arrays["units"] = np.array(json.dumps(units))
        path = out_dir / f"{stem}.{name}.npz"
        try:
            np.savez(path, **arrays)  # type: ignore[arg-type]
        except OSError as exc:
            raise DecodeFailed(f"cannot write {path}: {exc.strerror or exc}") from exc
        paths.append(path)
    return paths


def load(path: Path, raw: bool = False, messages: Iterable[str] | None = None) -> Capture:
    """Decode a rotorlink log (or with `raw`, a bare byte capture)."""
    try:
        if raw:
            return decode_log(path.read_bytes(), messages=messages)
        with open(path, "rb") as fh:
            head = fh.read(len(MAGIC))
    except OSError as exc:
        raise DecodeFailed(f"cannot read {path}: {exc.strerror or exc}") from exc
    if head != MAGIC:
        raise DecodeFailed(
            f"{path} is not a rotorlink log (written by `rotorlink log`); "
            "for a bare byte capture pass --raw"
        )
    return decode_log(path, messages=messages)


def decode_file(
    path: Path,
    out_dir: Path | None = None,
    fmt: str = "csv",
    raw: bool = False,
    messages: Iterable[str] | None = None,
) -> tuple[Capture, list[Path]]:
    """Decode `path` and write one file per message type next to it (or in
    `out_dir`); the capture and the paths written."""
    capture = load(path, raw, messages)
    out = out_dir or path.parent
    out.mkdir(parents=True, exist_ok=True)
    stem = path.stem
    if fmt == "csv":
        return capture, write_csv(capture, out, stem)
    if fmt == "npz":
        return capture, write_npz(capture, out, stem)
    if fmt == "parquet":
        from rotorlink.export.parquet import write_parquet

        return capture, write_parquet(capture, out, stem)
    if fmt == "mcap":
        from rotorlink.export.mcapfile import log_to_mcap

        dst = out / f"{stem}.mcap"
        log_to_mcap(path, dst, raw=raw)
        return capture, [dst]
    if fmt == "tlog":
        from rotorlink.export.tlog import log_to_tlog

        dst = out / f"{stem}.tlog"
        log_to_tlog(path, dst, raw=raw)
        return capture, [dst]
    raise DecodeFailed(f"unknown output format {fmt!r} ({', '.join(FORMATS)})")


def run(args: argparse.Namespace) -> int:
    messages = [m.strip().upper() for m in args.messages.split(",")] if args.messages else None
    capture, paths = decode_file(
        Path(args.file), Path(args.out) if args.out else None, args.format, args.raw, messages
    )
    c = capture.counters
    errors = {k: v for k, v in c.items() if k not in ("frames_ok", "seq_gaps") and v}
    print(
        f"{c['frames_ok']} frames, seq gaps {c['seq_gaps']}, rejected "
        + (", ".join(f"{k} {v}" for k, v in errors.items()) or "none")
    )
    if args.format in ONE_FILE_FORMATS:
        print(f"{len(capture)} messages of {len(capture.names())} types -> {paths[0]}")
        return 0
    for name, path in zip(capture.names(), paths, strict=True):
        print(f"{name}: {len(capture[name])} rows -> {path}")
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("decode", help="a recorded log to CSV, .npz or Parquet per message type, "
                       "or to one MCAP file or MAVLink tlog")
    p.add_argument("file", metavar="FILE", help="log written by `rotorlink log`")
    p.add_argument("--format", choices=FORMATS, default="csv",
                   help="csv, npz, parquet: one file per message type; mcap (Foxglove, "
                        "PlotJuggler), tlog (MAVLink, as the forwarder sends it): one file")
    p.add_argument("-o", "--out", metavar="DIR", help="output directory (default: beside FILE)")
    p.add_argument("--messages", metavar="A,B", help="only these message types")
    p.add_argument("--raw", action="store_true", help="FILE is a bare byte capture, not a log")
    p.set_defaults(func=run)
