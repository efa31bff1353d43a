#!/usr/bin/env python3
"""Convert golden vectors (protocol/vectors/*.json) into a C header.

    tests/c/vectors_to_c.py -o build/proto/proto_vectors.h [--corpus DIR] FILE.json...

Each vector's expected events become canonical text lines, exactly as
tests/c/test_proto_vectors.c prints what the C decoder reports:

    MESSAGE seq=5 IMU t_us=123 accel=[1,2,3] gyro=[4,5,6] temp=7
    CRC

(the message part is proto_format()'s: fields in catalogue order, integers in
decimal, f32 as the hex of its IEEE-754 bits, a bytes tail as lowercase hex).
Every field and value is checked against protocol/catalogue.toml first, so a
malformed vector fails here with its file, vector and field named.

--corpus DIR also writes each vector's stream as a libFuzzer seed (with the
fuzz target's leading mode byte).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import struct
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
COUNTERS = ("frames_ok", "cobs_errors", "too_short", "oversize", "crc_errors",
            "wrong_version", "unknown_id", "bad_length", "seq_gaps")
ERRORS = ("OVERSIZE", "COBS", "TOO_SHORT", "CRC", "WRONG_VERSION", "UNKNOWN_ID", "BAD_LENGTH")
INT_RANGES = {"u8": (0, 2**8 - 1), "i8": (-2**7, 2**7 - 1), "u16": (0, 2**16 - 1),
              "i16": (-2**15, 2**15 - 1), "u32": (0, 2**32 - 1), "i32": (-2**31, 2**31 - 1),
              "u64": (0, 2**64 - 1), "i64": (-2**63, 2**63 - 1)}


class VectorError(Exception):
    """A vector file does not match the format or the catalogue."""


def _load_gen() -> Any:
    path = ROOT / "protocol" / "gen.py"
    spec = importlib.util.spec_from_file_location("rotorlink_protocol_gen", path)
    if spec is None or spec.loader is None:
        raise VectorError("cannot load protocol/gen.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _scalar_text(where: str, scalar: str, value: Any) -> str:
    if scalar == "f32":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise VectorError(f"{where}: f32 value {value!r} is not a number")
        if math.isnan(value):
            raise VectorError(f"{where}: NaN cannot be a golden value")
        try:
            bits = struct.pack("<f", value)
        except OverflowError:
            raise VectorError(f"{where}: {value!r} is out of f32 range") from None
        if struct.unpack("<f", bits)[0] != value:
            raise VectorError(f"{where}: {value!r} is not exactly representable as f32")
        return f"0x{struct.unpack('<I', bits)[0]:08x}"
    if isinstance(value, bool) or not isinstance(value, int):
        raise VectorError(f"{where}: {scalar} value {value!r} is not an integer")
    lo, hi = INT_RANGES[scalar]
    if not lo <= value <= hi:
        raise VectorError(f"{where}: {value} is out of range for {scalar} ({lo}..{hi})")
    return str(value)


def message_text(gen: Any, messages: dict[str, dict[str, Any]], where: str,
                 name: str, fields: Any) -> str:
    """The canonical text proto_format() must produce for a message."""
    if name not in messages:
        raise VectorError(f"{where}: unknown message {name!r}")
    msg = messages[name]
    if not isinstance(fields, dict):
        raise VectorError(f"{where}: fields must be an object")
    want = [f["name"] for f in msg["fields"]]
    extra = sorted(set(fields) - set(want))
    missing = [f for f in want if f not in fields]
    if extra or missing:
        raise VectorError(f"{where}: {name} fields differ from the catalogue "
                          f"(missing {missing}, unknown {extra})")
    parts = [name]
    for fld in msg["fields"]:
        fw = f"{where}: {name}.{fld['name']}"
        value = fields[fld["name"]]
        scalar, count, var = gen.parse_type(fld["type"])
        if var:
            if not isinstance(value, str):
                raise VectorError(f"{fw}: a bytes tail must be a hex string")
            try:
                raw = bytes.fromhex(value)
            except ValueError:
                raise VectorError(f"{fw}: {value!r} is not hex") from None
            if len(raw) > count:
                raise VectorError(f"{fw}: {len(raw)} bytes, at most {count}")
            parts.append(f"{fld['name']}={raw.hex()}")
        elif "[" in fld["type"]:
            if not isinstance(value, list) or len(value) != count:
                raise VectorError(f"{fw}: expected a list of {count} values")
            items = [_scalar_text(f"{fw}[{i}]", scalar, v) for i, v in enumerate(value)]
            parts.append(f"{fld['name']}=[{','.join(items)}]")
        else:
            parts.append(f"{fld['name']}={_scalar_text(fw, scalar, value)}")
    return " ".join(parts)


def event_text(gen: Any, messages: dict[str, dict[str, Any]], where: str, ev: Any) -> str:
    if not isinstance(ev, dict):
        raise VectorError(f"{where}: an event must be an object")
    if "error" in ev:
        if set(ev) != {"error"}:
            raise VectorError(f"{where}: an error event has only the key 'error', got {sorted(ev)}")
        if ev["error"] not in ERRORS:
            raise VectorError(f"{where}: unknown error {ev['error']!r} "
                              f"(one of {', '.join(ERRORS)})")
        return str(ev["error"])
    if set(ev) != {"message", "seq", "fields"}:
        raise VectorError(f"{where}: a message event has the keys message, seq and fields; "
                          f"got {sorted(ev)}")
    seq = ev["seq"]
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= 255:
        raise VectorError(f"{where}: seq {seq!r} is not a u8")
    return f"MESSAGE seq={seq} " + message_text(gen, messages, where, ev["message"], ev["fields"])


def load_vectors(gen: Any, paths: list[Path]) -> list[dict[str, Any]]:
    cat = gen.load()
    messages = {m["name"]: m for m in cat["raw"]["message"]}
    out = []
    for path in paths:
        try:
            doc = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise VectorError(f"{path}: {e}") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("vectors"), list):
            raise VectorError(f"{path}: expected an object with a 'vectors' list")
        for key in ("protocol_version", "catalogue_hash"):
            if isinstance(doc.get(key), bool) or not isinstance(doc.get(key), int):
                raise VectorError(f"{path}: '{key}' must be an integer")
        names: set[str] = set()
        for i, vec in enumerate(doc["vectors"]):
            where = f"{path.name}: vector {i}"
            if not isinstance(vec, dict) or not isinstance(vec.get("name"), str):
                raise VectorError(f"{where}: needs a string 'name'")
            where = f"{path.name}: vector {vec['name']!r}"
            if vec["name"] in names:
                raise VectorError(f"{where}: duplicate name")
            names.add(vec["name"])
            hexstream = vec.get("stream")
            if not isinstance(hexstream, str):
                raise VectorError(f"{where}: 'stream' must be a hex string")
            try:
                stream = bytes.fromhex(hexstream)
            except ValueError:
                raise VectorError(f"{where}: 'stream' is not valid hex") from None
            events = vec.get("events")
            if not isinstance(events, list):
                raise VectorError(f"{where}: 'events' must be a list")
            texts = [event_text(gen, messages, f"{where} event {j}", ev)
                     for j, ev in enumerate(events)]
            counters = vec.get("counters")
            if not isinstance(counters, dict) or set(counters) != set(COUNTERS):
                raise VectorError(f"{where}: 'counters' must have exactly {', '.join(COUNTERS)}")
            for k in COUNTERS:
                c = counters[k]
                if isinstance(c, bool) or not isinstance(c, int) or not 0 <= c < 2**32:
                    raise VectorError(f"{where}: counter {k} = {c!r} is not a u32")
            out.append({"file": path.name, "name": vec["name"], "stream": stream,
                        "events": texts, "counters": [counters[k] for k in COUNTERS],
                        "protocol_version": doc["protocol_version"],
                        "catalogue_hash": doc["catalogue_hash"]})
    if not out:
        raise VectorError("no vectors in " + ", ".join(str(p) for p in paths))
    return out


def _c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def emit_header(vectors: list[dict[str, Any]], sources: list[Path]) -> str:
    L = ["/* Generated by tests/c/vectors_to_c.py from "
         + ", ".join(p.name for p in sources) + ". Do not edit. */",
         "#ifndef PROTO_VECTORS_H", "#define PROTO_VECTORS_H", "",
         "#include <stddef.h>", "#include <stdint.h>", "",
         "typedef struct {",
         "    const char *file;",
         "    const char *name;",
         "    uint32_t protocol_version;",
         "    uint32_t catalogue_hash;",
         "    const uint8_t *stream;",
         "    size_t stream_len;",
         "    const char *const *events;",
         "    size_t n_events;",
         "    uint32_t counters[9]; /* " + ", ".join(COUNTERS) + " */",
         "} proto_vector_t;", ""]
    for i, v in enumerate(vectors):
        data = v["stream"]
        L.append(f"static const uint8_t vec{i}_stream[{max(len(data), 1)}] = {{")
        for j in range(0, len(data), 16):
            L.append("    " + ", ".join(f"0x{b:02x}" for b in data[j:j + 16]) + ",")
        L.append("};")
        L.append(f"static const char *const vec{i}_events[{max(len(v['events']), 1)}] = {{")
        for t in v["events"]:
            L.append(f"    {_c_string(t)},")
        if not v["events"]:
            L.append("    NULL,")
        L.append("};")
    L.append("")
    L.append(f"static const proto_vector_t proto_vectors[{len(vectors)}] = {{")
    for i, v in enumerate(vectors):
        counters = ", ".join(f"{c}u" for c in v["counters"])
        L.append(f"    {{{_c_string(v['file'])}, {_c_string(v['name'])}, {v['protocol_version']}u, "
                 f"{v['catalogue_hash']:#010x}u, vec{i}_stream, {len(v['stream'])}u, "
                 f"vec{i}_events, {len(v['events'])}u, {{{counters}}}}},")
    L.append("};")
    L.append(f"#define PROTO_VECTOR_COUNT {len(vectors)}u")
    L.append("")
    L.append("#endif")
    return "\n".join(L) + "\n"


def write_corpus(vectors: list[dict[str, Any]], directory: Path) -> None:
    """Each stream as a fuzz seed: mode byte 0 (raw stream, whole-buffer feed)
    and 0x02 (raw stream fed in 2-byte chunks); see tests/fuzz/fuzz_proto_rx.c."""
    directory.mkdir(parents=True, exist_ok=True)
    for old in directory.glob("vec_*.bin"):
        old.unlink()
    for i, v in enumerate(vectors):
        (directory / f"vec_{i:04d}.bin").write_bytes(b"\x00" + v["stream"])
        (directory / f"vec_{i:04d}_c2.bin").write_bytes(b"\x04" + v["stream"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("-o", "--output", type=Path, required=True, help="the C header to write")
    ap.add_argument("--corpus", type=Path, help="also write the streams as libFuzzer seeds here")
    ap.add_argument("files", type=Path, nargs="+", help="vector JSON files")
    args = ap.parse_args(argv)
    gen = _load_gen()
    try:
        vectors = load_vectors(gen, args.files)
    except (VectorError, gen.CatalogueError, KeyError) as e:
        print(f"vectors_to_c: {e}", file=sys.stderr)
        return 1
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(emit_header(vectors, args.files))
    if args.corpus:
        write_corpus(vectors, args.corpus)
    print(f"vectors_to_c: {len(vectors)} vectors from {len(args.files)} file(s) -> {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
