#!/usr/bin/env python3
"""Write the golden vectors, protocol/vectors/*.json, from protocol/catalogue.toml.

    protocol/make_vectors.py           rewrite the vector files
    protocol/make_vectors.py --check   exit 1 if a vector file is stale

Deliberately independent of both codecs: frames are built here with struct,
zlib and a COBS written out below, and the expected outcome of every frame
comes from the small reference receiver below (SPEC.md section 2, step by
step), so the vectors check the C and the Python codec rather than echo one.

File format (fixed; the C and Python suites read it)::

    {"protocol_version": 1, "catalogue_hash": <int>,
     "vectors": [{"name": str, "stream": "<hex of the bytes fed to one fresh decoder>",
                  "events": [{"message": "IMU", "seq": 5, "fields": {"t_us": 123, ...}}
                             | {"error": "CRC"}, ...],
                  "counters": {"frames_ok": .., "cobs_errors": .., "too_short": ..,
                               "oversize": .., "crc_errors": .., "wrong_version": ..,
                               "unknown_id": .., "bad_length": .., "seq_gaps": ..}}]}

Field values are raw: integers, f32 as JSON numbers that are exactly the
f32 value, arrays as lists, a bytes tail as a lowercase hex string.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import random
import re
import struct
import sys
import tomllib
import zlib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent
CATALOGUE = ROOT / "catalogue.toml"
OUT = ROOT / "vectors"

COUNTERS = ("frames_ok", "cobs_errors", "too_short", "oversize", "crc_errors",
            "wrong_version", "unknown_id", "bad_length", "seq_gaps")
CHARS = {"u8": "B", "i8": "b", "u16": "H", "i16": "h", "u32": "I", "i32": "i",
         "u64": "Q", "i64": "q", "f32": "f"}
F32_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
F32_TINY = struct.unpack("<f", b"\x01\x00\x00\x00")[0]     # smallest subnormal


# --------------------------------------------------------------------------
# The catalogue, read directly from the TOML.

def load_catalogue() -> tuple[dict[str, Any], int, int]:
    with CATALOGUE.open("rb") as f:
        raw = tomllib.load(f)

    def strip(o: Any) -> Any:
        if isinstance(o, dict):
            return {k: strip(v) for k, v in o.items() if k != "doc"}
        if isinstance(o, list):
            return [strip(v) for v in o]
        return o

    canon = json.dumps(strip(raw), sort_keys=True, separators=(",", ":"))
    chash = int.from_bytes(hashlib.sha256(canon.encode()).digest()[:4], "little")
    return raw, raw["protocol"]["version"], chash


RAW, VERSION, CHASH = load_catalogue()


class Msg:
    """A message's layout: (name, scalar, count, is_tail) per field."""

    def __init__(self, d: dict[str, Any]) -> None:
        self.name: str = d["name"]
        self.id: int = d["id"]
        self.fields: list[tuple[str, str, int, bool]] = []
        for f in d["fields"]:
            t = f["type"]
            m = re.fullmatch(r"(\w+)\[(\d+)\]", t)
            mt = re.fullmatch(r"bytes\[<=(\d+)\]", t)
            if mt:
                self.fields.append((f["name"], "u8", int(mt.group(1)), True))
            elif m:
                self.fields.append((f["name"], m.group(1), int(m.group(2)), False))
            else:
                self.fields.append((f["name"], t, 1, False))
        self.fixed_fmt = "<" + "".join(f"{c}{CHARS[s]}" for _, s, c, tail in self.fields
                                       if not tail)
        self.fixed = struct.calcsize(self.fixed_fmt)
        self.max_tail = next((c for _, _, c, tail in self.fields if tail), 0)

    def pack(self, values: dict[str, Any]) -> bytes:
        flat: list[Any] = []
        tail = b""
        for name, _, count, is_tail in self.fields:
            v = values[name]
            if is_tail:
                tail = v
            elif count > 1:
                flat += list(v)
            else:
                flat.append(v)
        return struct.pack(self.fixed_fmt, *flat) + tail

    def unpack(self, payload: bytes) -> dict[str, Any]:
        vals = list(struct.unpack_from(self.fixed_fmt, payload))
        out: dict[str, Any] = {}
        for name, _scalar, count, is_tail in self.fields:
            if is_tail:
                out[name] = payload[self.fixed:].hex()
            elif count > 1:
                out[name] = vals[:count]
                del vals[:count]
            else:
                out[name] = vals.pop(0)
        return out

    def length_ok(self, n: int) -> bool:
        return self.fixed <= n <= self.fixed + self.max_tail if self.max_tail else n == self.fixed


MSGS = [Msg(d) for d in RAW["message"]]
BY_NAME = {m.name: m for m in MSGS}
BY_ID = {m.id: m for m in MSGS}


# --------------------------------------------------------------------------
# Independent framing: COBS written out, CRC by zlib.

def cobs_encode(data: bytes) -> bytes:
    out = bytearray()
    block = bytearray()
    for b in data:
        if b == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(b)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes | None:
    """None when the code bytes do not fit the frame (or it holds a 0x00)."""
    out = bytearray()
    i = 0
    while i < len(data):
        code = data[i]
        if code == 0 or i + code > len(data):
            return None
        block = data[i + 1:i + code]
        if 0 in block:
            return None
        out += block
        i += code
        if code != 255 and i < len(data):
            out.append(0)
    return bytes(out)


def crc(body: bytes, version: int = VERSION) -> int:
    return zlib.crc32(bytes([version]) + body)


def frame(seq: int, msg_id: int, payload: bytes, version: int = VERSION,
          crc_xor: int = 0) -> bytes:
    """Unencoded frame: seq, id, payload, CRC (optionally under another version)."""
    body = bytes([seq, msg_id]) + payload
    return body + struct.pack("<I", crc(body, version) ^ crc_xor)


def wire(raw: bytes) -> bytes:
    return cobs_encode(raw) + b"\0"


def msg_wire(name: str, seq: int, values: dict[str, Any]) -> bytes:
    m = BY_NAME[name]
    return wire(frame(seq, m.id, m.pack(values)))


# --------------------------------------------------------------------------
# Reference receiver, SPEC.md section 2 written out step by step.

def judge(stream: bytes) -> tuple[list[dict[str, Any]], dict[str, int]]:
    events: list[dict[str, Any]] = []
    cnt = dict.fromkeys(COUNTERS, 0)
    expected: int | None = None
    buf = bytearray()
    over = False
    for b in stream:
        if b != 0:
            if len(buf) < 247:
                buf.append(b)
            else:
                over = True
            continue
        collected, was_over = bytes(buf), over
        buf.clear()
        over = False
        if not collected and not was_over:
            continue                                  # empty frame: ignored
        if was_over:
            cnt["oversize"] += 1
            events.append({"error": "OVERSIZE"})
            continue
        raw = cobs_decode(collected)
        if raw is None:
            cnt["cobs_errors"] += 1
            events.append({"error": "COBS"})
            continue
        if len(raw) < 6:
            cnt["too_short"] += 1
            events.append({"error": "TOO_SHORT"})
            continue
        body, got = raw[:-4], struct.unpack("<I", raw[-4:])[0]
        if crc(body) != got:
            if any(crc(body, v) == got for v in range(16) if v != VERSION):
                cnt["wrong_version"] += 1
                events.append({"error": "WRONG_VERSION"})
            else:
                cnt["crc_errors"] += 1
                events.append({"error": "CRC"})
            continue
        seq, mid, payload = raw[0], raw[1], raw[2:-4]
        if expected is not None:
            cnt["seq_gaps"] += (seq - expected) % 256
        expected = (seq + 1) % 256
        m = BY_ID.get(mid)
        if m is None:
            cnt["unknown_id"] += 1
            events.append({"error": "UNKNOWN_ID"})
            continue
        if not m.length_ok(len(payload)):
            cnt["bad_length"] += 1
            events.append({"error": "BAD_LENGTH"})
            continue
        cnt["frames_ok"] += 1
        events.append({"message": m.name, "seq": seq, "fields": m.unpack(payload)})
    return events, cnt


# --------------------------------------------------------------------------
# Values.

def int_range(scalar: str) -> tuple[int, int]:
    bits = struct.calcsize(CHARS[scalar]) * 8
    return (0, 2**bits - 1) if scalar[0] == "u" else (-(2**(bits - 1)), 2**(bits - 1) - 1)


def values(m: Msg, kind: str, rnd: random.Random) -> dict[str, Any]:
    """min, max, zero, or rand (small values: mostly 0x00 bytes before encoding)."""
    out: dict[str, Any] = {}
    for name, scalar, count, is_tail in m.fields:
        if is_tail:
            n = {"min": 0, "max": count, "zero": 1, "rand": rnd.randint(1, count)}[kind]
            fill = {"min": b"", "max": bytes((i * 37 + 1) % 256 for i in range(n)),
                    "zero": b"\0", "rand": bytes(rnd.randrange(256) for _ in range(n))}[kind]
            out[name] = fill
            continue

        def one(i: int, scalar: str = scalar) -> Any:
            if scalar == "f32":
                return {"min": -F32_MAX, "max": F32_MAX, "zero": 0.0,
                        "rand": [F32_TINY, -0.0, 1.5, -1234.5, 0.1][(i + rnd.randrange(5)) % 5]
                        }[kind]
            lo, hi = int_range(scalar)
            return {"min": lo, "max": hi, "zero": 0,
                    "rand": max(lo, min(hi, rnd.randint(-300, 300)))}[kind]

        vals = [one(i) for i in range(count)]
        # f32 values as the exact f32 they become on the wire
        vals = [struct.unpack("<f", struct.pack("<f", v))[0] if scalar == "f32" else v
                for v in vals]
        out[name] = vals if count > 1 else vals[0]
    return out


def vec(name: str, stream: bytes) -> dict[str, Any]:
    events, counters = judge(stream)
    return {"name": name, "stream": stream.hex(), "events": events, "counters": counters}


def imu(seq: int, t: int = 1000, accel: tuple[int, int, int] = (12, -3, 2048),
        gyro: tuple[int, int, int] = (0, 1, -1), temp: int = 5) -> bytes:
    return msg_wire("IMU", seq, {"t_us": t, "accel": list(accel), "gyro": list(gyro),
                                 "temp": temp})


# --------------------------------------------------------------------------
# The vector sets.

def messages_set() -> list[dict[str, Any]]:
    rnd = random.Random(1)
    out = []
    for m in MSGS:
        for i, kind in enumerate(("min", "max", "zero", "rand")):
            seq = (m.id * 7 + i * 61) % 256 if kind not in ("min", "max") else \
                (0 if kind == "min" else 255)
            out.append(vec(f"{m.name}_{kind}", msg_wire(m.name, seq, values(m, kind, rnd))))
    # every message back to back, one stream, consecutive seq numbers
    stream = b"".join(msg_wire(m.name, i, values(m, "rand", rnd)) for i, m in enumerate(MSGS))
    out.append(vec("all_messages_back_to_back", stream))
    return out


def hostile_set() -> list[dict[str, Any]]:
    rnd = random.Random(2)
    a, b, c = imu(10), imu(11, accel=(0, 0, 0)), imu(12, t=0xFFFFFFFF)
    text = BY_NAME["TEXT"]
    imu_m = BY_NAME["IMU"]
    nz = bytes(rnd.randrange(1, 256) for _ in range(60))           # garbage without 0x00
    anyb = bytes(rnd.randrange(256) for _ in range(120))           # garbage with 0x00s
    enc_a = bytearray(a)
    out = [
        vec("garbage_no_zero_then_frames", nz + a + b + c),
        vec("garbage_delimited_then_frames", nz + b"\0" + a + b),
        vec("garbage_with_zeros_then_frames", anyb + b"\0" + a + b),
        vec("random_bytes_only", bytes(rnd.randrange(256) for _ in range(400))),
        vec("stream_starts_mid_frame", a[9:] + b + c),
        vec("truncated_then_frames", a[:12] + b + c),
        vec("truncated_delimited", a[:12] + b"\0" + b),
        vec("truncated_at_end_of_stream", a + b[:15]),
        vec("oversize_248_collected", bytes([7]) * 248 + b"\0" + a),
        vec("collected_247_not_oversize", bytes([7]) * 247 + b"\0" + a),
        vec("oversize_long_run", bytes(rnd.randrange(1, 256) for _ in range(1000)) + b"\0" + a),
        vec("oversize_real_frame_payload_241", wire(frame(1, 0x05, bytes(range(1, 242)))) + a),
        vec("payload_zeros_stuffed", imu(3, t=0, accel=(0, 0, 0), gyro=(0, 0, 0), temp=0)),
        vec("zero_unstuffed_in_payload", frame(4, imu_m.id, imu_m.pack(
            {"t_us": 256, "accel": [1, 2, 3], "gyro": [4, 5, 6], "temp": 7})) + b"\0" + b),
        vec("cobs_code_past_end", bytes([enc_a[0] + 30]) + bytes(enc_a[1:]) + b),
        vec("cobs_last_code_past_end", _last_code_bumped(a) + b),
        vec("cobs_code_0xff_short_frame", b"\xff" + a[1:] + b),
        vec("cobs_code_skips_a_zero", _code_skips_a_zero(a) + b),
        vec("crc_bit_flipped", _flip(a, len(a) - 2) + b),
        vec("payload_bit_flipped", _flip(a, 5) + b),
        vec("crc_all_wrong", wire(frame(9, imu_m.id, bytes(18), crc_xor=0xFFFFFFFF)) + b),
        vec("wrong_version_2", wire(frame(9, imu_m.id, bytes(range(1, 19)), version=2)) + b),
        vec("wrong_version_0", wire(frame(9, 0x03, b"\x21\x05", version=0)) + b),
        vec("wrong_version_15", wire(frame(9, 0x22, b"", version=15)) + b),
        vec("version_16_is_crc", wire(frame(9, 0x22, b"", version=16)) + b),
        vec("unknown_id_0x7f", wire(frame(9, 0x7F, b"\x01\x02")) + b),
        vec("unknown_id_0x00_and_0xff", wire(frame(9, 0x00, b"")) + wire(frame(10, 0xFF, b""))
            + c),
        vec("bad_length_imu_17", wire(frame(9, imu_m.id, bytes(range(1, 18)))) + b),
        vec("bad_length_imu_19", wire(frame(9, imu_m.id, bytes(range(1, 20)))) + b),
        vec("bad_length_disarm_1", wire(frame(9, 0x22, b"\x00")) + b),
        vec("text_tail_201_too_long", wire(frame(9, text.id, b"\x06" + b"x" * 201)) + b),
        vec("text_tail_200_ok", wire(frame(9, text.id, b"\x06" + b"y" * 200)) + b),
        vec("text_empty_tail_ok", wire(frame(9, text.id, b"\x04")) + b),
        vec("text_missing_fixed_part", wire(frame(9, text.id, b"")) + b),
        vec("too_short_empty_decoded", b"\x01\x00" + a),
        vec("too_short_5_bytes", wire(b"\x01\x22\x03\x04\x05") + a),
        vec("six_bytes_minimum_frame", wire(frame(200, 0x22, b""))),
        vec("empty_frames_ignored", b"\0\0\0" + a + b"\0\0" + b + b"\0"),
        vec("only_delimiters", b"\0" * 16),
        vec("back_to_back_many", b"".join(imu(i, t=i * 1000) for i in range(40))),
        vec("frame_split_by_zero_byte_fault", a[:8] + b"\0" + a[8:] + b),
    ]
    # random mutations of a valid stream: byte flips, drops, insertions
    base = b"".join(imu(i, t=i, accel=(i, -i, 3)) for i in range(30))
    for k in range(6):
        s = bytearray(base)
        for _ in range(4 + k):
            op = rnd.randrange(3)
            p = rnd.randrange(len(s))
            if op == 0:
                s[p] = rnd.randrange(256)
            elif op == 1:
                del s[p:p + rnd.randint(1, 30)]
            else:
                s[p:p] = bytes(rnd.randrange(256) for _ in range(rnd.randint(1, 30)))
        out.append(vec(f"mutated_stream_{k}", bytes(s)))
    return out


def _flip(w: bytes, i: int) -> bytes:
    """Flip a bit of the first data byte (not a COBS code byte) at or after offset i."""
    codes = set(_code_positions(w))
    while i in codes:
        i += 1
    s = bytearray(w)
    s[i] ^= 0x10 if s[i] != 0x10 else 0x20
    return bytes(s)


def _code_positions(w: bytes) -> list[int]:
    pos, i = [], 0
    body = w[:-1]
    while i < len(body):
        pos.append(i)
        i += body[i]
    return pos


def _last_code_bumped(w: bytes) -> bytes:
    s = bytearray(w)
    p = _code_positions(w)[-1]
    s[p] += 1
    return bytes(s)


def _code_skips_a_zero(w: bytes) -> bytes:
    """A code byte made to jump over the next one: still valid COBS, one 0x00 decoded
    as the skipped code's value, same length, so only the CRC can catch it."""
    s = bytearray(w)
    p, q = _code_positions(w)[:2]
    s[p] += s[q]
    return bytes(s)


def sequence_set() -> list[dict[str, Any]]:
    return [
        vec("seq_wrap_no_gap", b"".join(imu(s) for s in (253, 254, 255, 0, 1))),
        vec("seq_gaps_simple", b"".join(imu(s) for s in (5, 6, 9, 10, 14))),
        vec("seq_gap_across_wrap", b"".join(imu(s) for s in (250, 3))),
        vec("seq_repeat_counts_255", b"".join(imu(s) for s in (5, 5))),
        vec("seq_first_frame_any_start", imu(77) + imu(78)),
        vec("seq_counts_unknown_and_bad_length", imu(1) + wire(frame(2, 0x7F, b""))
            + wire(frame(4, 0x11, b"")) + imu(5)),
        vec("seq_ignores_crc_errors", imu(1) + _flip(imu(2), 4) + imu(3)),
        vec("seq_ignores_wrong_version", imu(1) + wire(frame(7, 0x11, bytes(18), version=2))
            + imu(2)),
    ]


SETS = {"messages": messages_set, "hostile": hostile_set, "sequence": sequence_set}


def render(name: str) -> str:
    doc = {"protocol_version": VERSION, "catalogue_hash": CHASH, "vectors": SETS[name]()}
    return json.dumps(doc, indent=1) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="fail if a vector file is stale")
    args = ap.parse_args(argv)
    stale = []
    for name in SETS:
        path = OUT / f"{name}.json"
        text = render(name)
        if path.exists() and path.read_text() == text:
            continue
        if args.check:
            stale.append(path)
        else:
            OUT.mkdir(exist_ok=True)
            path.write_text(text)
            print(f"wrote {path.relative_to(ROOT.parent)}")
    for p in stale:
        print(f"stale vector file: {p} (run: protocol/make_vectors.py)", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
