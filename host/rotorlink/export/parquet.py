"""Board telemetry as Parquet: one file per message type, for pandas, polars
and Arrow. The columns are the ones `rotorlink decode` writes to CSV
(:func:`rotorlink.decode.columns`: SI values, arrays as ``name[i]``), typed
(integers stay integers, enums are dictionary-encoded names); each column's
unit is in its field metadata (``unit``), and the file's metadata names the
message, its id and the catalogue it was decoded with."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from rotorlink.decode import Column, columns
from rotorlink.protocol.batch import Capture
from rotorlink.protocol.catalogue import CATALOGUE_HASH, ENUMS, message_spec

from .errors import ExportError


def _array(c: Column) -> pa.Array:
    if c.enum:
        names = {v: k for k, v in ENUMS[c.enum].items()}
        values = [names.get(int(v), str(int(v))) for v in c.values.tolist()]
        return pa.array(values, pa.string()).dictionary_encode()
    if c.values.dtype == object:
        return pa.array(c.values.tolist(), pa.string())
    return pa.array(np.ascontiguousarray(c.values))


def table(capture: Capture, name: str) -> pa.Table:
    """One message type of a capture as an Arrow table with units in the field metadata."""
    cols = columns(capture, name)
    fields, arrays = [], []
    for c in cols:
        arr = _array(c)
        meta = {b"unit": c.unit.encode()} if c.unit else {}
        if c.enum:
            meta[b"enum"] = c.enum.encode()
        fields.append(pa.field(c.name, arr.type, metadata=meta or None))
        arrays.append(arr)
    spec = message_spec(name)
    schema = pa.schema(fields, metadata={b"rotorlink.message": name.encode(),
                                         b"rotorlink.msg_id": str(spec.msg_id).encode(),
                                         b"rotorlink.catalogue_hash":
                                             f"0x{CATALOGUE_HASH:08x}".encode()})
    return pa.Table.from_arrays(arrays, schema=schema)


def write_parquet(capture: Capture, out_dir: str | os.PathLike[str], stem: str) -> list[Path]:
    """One Parquet file per message type present: ``<stem>.<NAME>.parquet``."""
    out = Path(out_dir)
    paths = []
    for name in capture.names():
        path = out / f"{stem}.{name}.parquet"
        try:
            pq.write_table(table(capture, name), path)
        except OSError as e:
            raise ExportError(f"cannot write {path}: {e.strerror or e}") from e
        paths.append(path)
    return paths


__all__ = ["table", "write_parquet"]
