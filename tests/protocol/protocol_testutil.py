"""Helpers shared by the protocol tests: vectors, event canonical forms."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType
from typing import Any

from rotorlink.protocol import MESSAGES, Capture, DecodeError, Message

ROOT = Path(__file__).resolve().parents[2]
VECTOR_DIR = ROOT / "protocol" / "vectors"


def load_vectors() -> list[tuple[str, dict[str, Any]]]:
    """(file:name, vector) for every vector of every file."""
    out = []
    for path in sorted(VECTOR_DIR.glob("*.json")):
        doc = json.loads(path.read_text())
        out += [(f"{path.stem}:{v['name']}", v) for v in doc["vectors"]]
    return out


def load_make_vectors() -> ModuleType:
    """protocol/make_vectors.py as a module (its independent encoder and reference receiver)."""
    spec = importlib.util.spec_from_file_location("rotorlink_make_vectors",
                                                  ROOT / "protocol" / "make_vectors.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _json_value(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.hex()
    if isinstance(v, tuple):
        return list(v)
    return v


def event_json(e: Message | DecodeError) -> dict[str, Any]:
    """An event in the vectors' JSON form."""
    if isinstance(e, DecodeError):
        return {"error": e.kind.value}
    return {"message": e.name, "seq": e.seq,
            "fields": {k: _json_value(v) for k, v in e.to_dict().items()}}


def capture_events(cap: Capture) -> list[dict[str, Any]]:
    """The events of a batch-decoded capture, in stream order, in the vectors' JSON form."""
    rows: list[tuple[int, dict[str, Any]]] = []
    for name in cap.names():
        spec = MESSAGES[name]
        arr = cap[name]
        tails = cap.tails(name) if spec.tail is not None else []
        for i in range(len(arr)):
            fields: dict[str, Any] = {}
            for f in spec.fields:
                if f.is_tail:
                    fields[f.name] = tails[i].hex()
                elif f.is_array:
                    fields[f.name] = arr[f.attr][i].tolist()
                else:
                    fields[f.name] = arr[f.attr][i].item()
            rows.append((int(arr["offset"][i]),
                         {"message": name, "seq": int(arr["seq"][i]), "fields": fields}))
    rows += [(int(e["offset"]), {"error": str(e["kind"])}) for e in cap.errors]
    rows.sort(key=lambda r: r[0])
    return [r[1] for r in rows]
