"""Helpers shared by the protocol tests: vectors, event canonical forms."""

from __future__ import annotations

import importlib.util
import json
import subprocess
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from rotorlink.protocol import (
    CATALOGUE_HASH,
    MESSAGES,
    PROTOCOL_VERSION,
    Capture,
    DecodeError,
    Encoder,
    Message,
    codec,
)

ROOT = Path(__file__).resolve().parents[2]
VECTOR_DIR = ROOT / "protocol" / "vectors"

BLOCK_HELPER = """
import sys

class Block:
    def find_spec(self, name, path, target=None):
        if name == "rotorlink.protocol._fastdecode":
            raise ImportError("blocked by the test")
        return None

sys.meta_path.insert(0, Block())
"""
"""The start of a script (`python -c`) that runs without the decoder's C helper."""


def fast_helper(skip: str = "not a checkout and the C helper is not installed") -> ModuleType:
    """The decoder's C helper, built first if this checkout has not built it
    yet; outside a checkout without it, the test is skipped with `skip`."""
    mod = codec._load_fast()
    if mod is None and (ROOT / "mk" / "protocol_py.mk").exists():
        res = subprocess.run(["make", "--no-print-directory", "-C", str(ROOT), "proto-ext"],
                             capture_output=True, text=True, check=False)
        assert res.returncode == 0, f"make proto-ext failed:\n{res.stdout}{res.stderr}"
        mod = codec._load_fast()
    if mod is None:
        pytest.skip(skip)
    return mod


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


ARM_MAGIC = 0x214D5241


def record_stand(ms: int, seed: int = 1, ramp_us_per_step: int = 4) -> bytes:
    """Every board-to-host byte of an emulated thrust-stand run of `ms` board ms
    (motors on), read every 250 us: a session, ARM, then a SET_OUTPUTS every 5 ms
    ramping the motors by `ramp_us_per_step` to 1400 us. Shared by the split-read
    tests, the Board intake path tests and bench_protocol.py."""
    from rotorlink.sim import image
    from rotorlink.sim.lib import Engine

    eng = Engine()
    eng.start("stand", seed)
    eng.flash_load(image.default_image())
    enc = Encoder()
    out = []
    eng.run(200_000)
    out.append(eng.link_tx())
    eng.link_rx(b"\0" + enc.encode("HELLO_REQ", proto_version=PROTOCOL_VERSION,
                                   catalogue_hash=CATALOGUE_HASH))
    eng.run(100_000)
    out.append(eng.link_tx())
    eng.link_rx(enc.encode("ARM", magic=ARM_MAGIC))
    for k in range(ms // 5):  # 5 ms apart: the link never times out
        thr = 1000 + min(ramp_us_per_step * k, 400)
        eng.link_rx(enc.encode("SET_OUTPUTS", mask=0xFF,
                               pulse_us=(thr, thr, 1500, 1500, 1500, 1500, 1500, 1500)))
        for _ in range(20):
            eng.run(250)
            out.append(eng.link_tx())
    return b"".join(out)
