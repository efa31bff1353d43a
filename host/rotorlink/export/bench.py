"""A bench run as Parquet, beside its CSV and JSON summary, for pandas and
polars: ``RUN.parquet`` holds the samples (the CSV's columns, typed, each
column's unit in its field metadata; the CSV's meta and the whole summary as
JSON in the file metadata), ``RUN.summary.parquet`` one row per step of the
run (settling, throttle per rotor) with the summary JSON in its metadata.
Works on native and RCbenchmark-column CSVs alike (units from the header)."""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from .errors import ExportError

_UNIT = re.compile(r"^(.*) \(([^()]*)\)$")


def _column(values: list[str]) -> pa.Array:
    try:
        ints = [int(v) for v in values]
    except ValueError:
        pass
    else:
        return pa.array(ints, pa.int64())
    try:
        return pa.array([float(v) if v != "" else float("nan") for v in values], pa.float64())
    except ValueError:
        return pa.array(values, pa.string()).dictionary_encode()


def _samples_table(csv_path: Path, summary: dict[str, Any] | None) -> pa.Table:
    try:
        text = csv_path.read_text(encoding="utf-8")
    except OSError as e:
        raise ExportError(f"cannot read {csv_path}: {e.strerror or e}") from e
    meta_lines = [ln for ln in text.splitlines() if ln.startswith("#")]
    body = "\n".join(ln for ln in text.splitlines() if not ln.startswith("#"))
    rows = list(csv.reader(io.StringIO(body)))
    if not rows or not rows[0]:
        raise ExportError(f"{csv_path}: no CSV header")
    header, data = rows[0], [r for r in rows[1:] if r]
    fields, arrays = [], []
    for i, cell in enumerate(header):
        m = _UNIT.match(cell)
        name, unit = (m.group(1), m.group(2)) if m else (cell, "")
        arr = _column([r[i] for r in data])
        fields.append(pa.field(name, arr.type, metadata={b"unit": unit.encode()} if unit
                               else None))
        arrays.append(arr)
    file_meta = {b"rotorlink.bench.csv": csv_path.name.encode()}
    for ln in meta_lines:
        if ln.startswith("# meta "):
            file_meta[b"rotorlink.bench.meta"] = ln[len("# meta "):].encode()
    if summary is not None:
        file_meta[b"rotorlink.bench.summary"] = json.dumps(summary).encode()
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=file_meta))


def _steps_table(summary: dict[str, Any]) -> pa.Table:
    steps = summary.get("settle") or []
    rotors = sorted({r for s in steps for r in (s.get("throttle") or {})})
    cols: dict[str, list[Any]] = {"segment": [], "step": [], "settled": [], "settle_s": [],
                                  "timeout_s": []}
    for r in rotors:
        cols[f"throttle {r}"] = []
    for s in steps:
        for k in ("segment", "step", "settled", "settle_s", "timeout_s"):
            cols[k].append(s.get(k))
        for r in rotors:
            cols[f"throttle {r}"].append((s.get("throttle") or {}).get(r))
    units = {"settle_s": "s", "timeout_s": "s", **{f"throttle {r}": "%" for r in rotors}}
    fields = [pa.field(k, pa.array(v).type, metadata={b"unit": units[k].encode()}
                       if k in units else None) for k, v in cols.items()]
    return pa.Table.from_arrays([pa.array(v) for v in cols.values()],
                                schema=pa.schema(fields, metadata={
                                    b"rotorlink.bench.summary": json.dumps(summary).encode()}))


def bench_to_parquet(csv_path: str | Path, summary_path: str | Path | None = None
                     ) -> list[Path]:
    """Write ``RUN.parquet`` (and ``RUN.summary.parquet`` when the summary exists)
    next to ``RUN.csv``; the paths written."""
    csv_path = Path(csv_path)
    summary_path = Path(summary_path) if summary_path else csv_path.with_suffix(".json")
    summary = None
    if summary_path.exists():
        try:
            summary = json.loads(summary_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise ExportError(f"{summary_path}: cannot read the run's summary: {e}") from e
    out = [csv_path.with_suffix(".parquet")]
    try:
        pq.write_table(_samples_table(csv_path, summary), out[0])
        if summary is not None:
            out.append(csv_path.with_suffix(".summary.parquet"))
            pq.write_table(_steps_table(summary), out[1])
    except OSError as e:
        raise ExportError(f"cannot write {out[-1]}: {e.strerror or e}") from e
    return out


__all__ = ["bench_to_parquet"]
