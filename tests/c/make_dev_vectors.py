#!/usr/bin/env python3
"""Write tests/c/dev_vectors.json: development golden vectors for the C suite.

An implementation independent of the C code (zlib, the `cobs` package and
struct), in the format of protocol/vectors/*.json. The C suite runs these only
while protocol/vectors/ (proto-py's vectors, the real contract) is empty.

    tests/c/make_dev_vectors.py [-o tests/c/dev_vectors.json] [--check]
"""

from __future__ import annotations

import argparse
import json
import random
import struct
import sys
import tomllib
import zlib
from pathlib import Path
from typing import Any

from cobs import cobs

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "tests" / "c" / "dev_vectors.json"
FMT = {"u8": "B", "i8": "b", "u16": "H", "i16": "h", "u32": "I", "i32": "i",
       "u64": "Q", "i64": "q", "f32": "f"}
COUNTERS = ("frames_ok", "cobs_errors", "too_short", "oversize", "crc_errors",
            "wrong_version", "unknown_id", "bad_length", "seq_gaps")


def frame(seq: int, mid: int, payload: bytes, version: int = 1) -> bytes:
    body = bytes([seq, mid]) + payload
    crc = zlib.crc32(body, zlib.crc32(bytes([version])))
    return cobs.encode(body + struct.pack("<I", crc)) + b"\x00"


def split_type(t: str) -> tuple[str, int | None, bool]:
    if t.startswith("bytes[<="):
        return "u8", int(t[8:-1]), True
    if "[" in t:
        base, n = t[:-1].split("[")
        return base, int(n), False
    return t, None, False


def random_value(rng: random.Random, scalar: str) -> Any:
    if scalar == "f32":
        return struct.unpack("<f", struct.pack("<f", rng.uniform(-1e4, 1e4)))[0]
    size = struct.calcsize(FMT[scalar])
    if scalar.startswith("u"):
        return rng.choice([0, 1, 2 ** (8 * size) - 1, rng.randrange(2 ** (8 * size))])
    lo = -(2 ** (8 * size - 1))
    return rng.choice([lo, -1, 0, -lo - 1, rng.randrange(lo, -lo)])


def random_message(rng: random.Random, msg: dict[str, Any]) -> bytes:
    payload = b""
    for fld in msg["fields"]:
        scalar, count, var = split_type(fld["type"])
        if var:
            assert count is not None
            payload += bytes(rng.randrange(256) for _ in range(rng.randrange(count + 1)))
        elif count is None:
            payload += struct.pack("<" + FMT[scalar], random_value(rng, scalar))
        else:
            vs = [random_value(rng, scalar) for _ in range(count)]
            payload += struct.pack(f"<{count}{FMT[scalar]}", *vs)
    return payload


class Builder:
    """Computes the expected outcomes with its own model of SPEC.md 2."""

    def __init__(self, sizes: dict[int, tuple[int, int]], by_id: dict[int, dict[str, Any]]) -> None:
        self.sizes = sizes
        self.by_id = by_id
        self.vectors: list[dict[str, Any]] = []

    def add(self, name: str, parts: list[bytes]) -> None:
        counters = dict.fromkeys(COUNTERS, 0)
        stream = b"".join(parts)
        events: list[dict[str, Any]] = []
        expected: int | None = None
        for chunk in stream.split(b"\x00")[:-1]:
            if not chunk:
                continue
            ev, seq, decoded = self.judge(chunk)
            if seq is not None:
                if expected is not None:
                    counters["seq_gaps"] += (seq - expected) % 256
                expected = (seq + 1) % 256
            key = {"OVERSIZE": "oversize", "COBS": "cobs_errors", "TOO_SHORT": "too_short",
                   "CRC": "crc_errors", "WRONG_VERSION": "wrong_version",
                   "UNKNOWN_ID": "unknown_id", "BAD_LENGTH": "bad_length"}.get(ev, "frames_ok")
            counters[key] += 1
            events.append({"error": ev} if decoded is None else decoded)
        self.vectors.append({"name": name, "stream": stream.hex(), "events": events,
                             "counters": counters})

    def judge(self, chunk: bytes) -> tuple[str, int | None, dict[str, Any] | None]:
        if len(chunk) > 247:
            return "OVERSIZE", None, None
        try:
            raw = cobs.decode(chunk)
        except cobs.DecodeError:
            return "COBS", None, None
        if len(raw) < 6:
            return "TOO_SHORT", None, None
        body, crc = raw[:-4], struct.unpack("<I", raw[-4:])[0]
        if zlib.crc32(body, zlib.crc32(b"\x01")) != crc:
            for v in range(16):
                if zlib.crc32(body, zlib.crc32(bytes([v]))) == crc:
                    return "WRONG_VERSION", None, None
            return "CRC", None, None
        seq, mid = body[0], body[1]
        if mid not in self.sizes:
            return "UNKNOWN_ID", seq, None
        fixed, tail = self.sizes[mid]
        if not fixed <= len(body) - 2 <= fixed + tail:
            return "BAD_LENGTH", seq, None
        msg = self.by_id[mid]
        return "MESSAGE", seq, {"message": msg["name"], "seq": seq,
                                "fields": unpack(msg, body[2:])}


def unpack(msg: dict[str, Any], payload: bytes) -> dict[str, Any]:
    fields: dict[str, Any] = {}
    off = 0
    for fld in msg["fields"]:
        scalar, count, var = split_type(fld["type"])
        if var:
            fields[fld["name"]] = payload[off:].hex()
            continue
        n = 1 if count is None else count
        fmt = f"<{n}{FMT[scalar]}"
        vs = list(struct.unpack_from(fmt, payload, off))
        off += struct.calcsize(fmt)
        fields[fld["name"]] = vs[0] if count is None else vs
    return fields


def build() -> dict[str, Any]:
    import importlib.util
    spec = importlib.util.spec_from_file_location("gen", ROOT / "protocol" / "gen.py")
    assert spec and spec.loader
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    cat = gen.load()
    with (ROOT / "protocol" / "catalogue.toml").open("rb") as f:
        raw = tomllib.load(f)
    msgs = raw["message"]
    by_name = {m["name"]: m for m in msgs}
    sizes = {m["id"]: (m2["_fixed_size"], m2["_max_tail"])
             for m, m2 in zip(msgs, cat["raw"]["message"], strict=True)}
    rng = random.Random(2026)
    b = Builder(sizes, {m["id"]: m for m in msgs})

    def msg(seq: int, name: str) -> bytes:
        payload = random_message(rng, by_name[name])
        return frame(seq, by_name[name]["id"], payload)

    def raw_frame(data: bytes) -> bytes:
        return data

    for m in msgs:
        for k in range(2):
            b.add(f"one_{m['name'].lower()}_{k}", [msg(rng.randrange(256), m["name"])])
    imu = by_name["IMU"]["id"]
    b.add("seq_wrap_and_gaps", [msg(s, "IMU") for s in (253, 254, 255, 0, 2, 3, 10, 10)])
    b.add("empty_frames_ignored", [raw_frame(b"\x00\x00"), msg(1, "ACK"), raw_frame(b"\x00")])
    b.add("oversize_then_ok", [raw_frame(b"\x11" * 300 + b"\x00"), msg(4, "IMU")])
    b.add("oversize_by_one", [raw_frame(frame(1, 5, bytes(241))), msg(2, "TEXT")])
    b.add("largest_frame_bad_length", [raw_frame(frame(1, 5, b"\x01" * 240))])
    b.add("cobs_past_end", [raw_frame(b"\x05\x01\x02\x00"), msg(9, "RANGE")])
    b.add("too_short", [raw_frame(cobs.encode(b"\x01\x02\x03\x04\x05") + b"\x00")])
    good = frame(7, imu, bytes(range(1, 19)))
    bad = bytearray(good)
    bad[6] ^= 0x80
    b.add("crc_error", [raw_frame(bytes(bad)), msg(8, "IMU")])
    for v in (0, 2, 15, 16, 255):
        b.add(f"version_{v}", [raw_frame(frame(3, imu, bytes(18), version=v)), msg(4, "IMU")])
    b.add("unknown_id", [raw_frame(frame(5, 0x7F, b"abc")), msg(6, "IMU")])
    b.add("bad_length_short", [raw_frame(frame(5, imu, bytes(17)))])
    b.add("bad_length_long", [raw_frame(frame(5, imu, bytes(19)))])
    b.add("text_no_fixed_part", [raw_frame(frame(5, by_name["TEXT"]["id"], b""))])
    b.add("garbage_then_frames", [raw_frame(bytes(rng.randrange(1, 256) for _ in range(40))),
                                  msg(1, "IMU"), msg(2, "IMU")])
    b.add("all_zero_set_outputs", [raw_frame(frame(0, by_name["SET_OUTPUTS"]["id"], bytes(17)))])
    return {"protocol_version": raw["protocol"]["version"], "catalogue_hash": cat["hash"],
            "vectors": b.vectors}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("-o", "--output", type=Path, default=OUT)
    ap.add_argument("--check", action="store_true", help="fail if the file is stale")
    args = ap.parse_args(argv)
    text = json.dumps(build(), indent=1) + "\n"
    if args.check:
        if not args.output.exists() or args.output.read_text() != text:
            print(f"stale: {args.output} (run tests/c/make_dev_vectors.py)", file=sys.stderr)
            return 1
        return 0
    args.output.write_text(text)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
