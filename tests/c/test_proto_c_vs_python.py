"""Differential test: the C frame decoder (board/core/proto_frame.c, through
tests/c/test_proto_shim.c and ctypes) and the Python one
(rotorlink.protocol.StreamDecoder) must report the same outcomes, with the
same decoded values, seq/id/version details and counters, for any stream.

The golden vectors pin chosen cases; this covers the space between them:
Hypothesis builds streams from valid frames of every message, frames of other
versions, unknown ids, wrong lengths, bit flips, dropped bytes, lone
delimiters and garbage, fed to both decoders in arbitrary chunkings.
"""

from __future__ import annotations

import ctypes
import importlib.util
import struct
import subprocess
import zlib
from pathlib import Path
from typing import Any

import pytest
from cobs import cobs
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rotorlink.protocol import COUNTERS, DecodeError, StreamDecoder

ROOT = Path(__file__).resolve().parents[2]
CORE = ROOT / "board" / "core"


def _load(name: str, path: Path) -> Any:
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


GEN = _load("proto_c_gen", ROOT / "protocol" / "gen.py")
V2C = _load("proto_c_vectors_to_c", ROOT / "tests" / "c" / "vectors_to_c.py")
CAT = GEN.load()
MSGS = sorted(CAT["raw"]["message"], key=lambda m: m["id"])
BY_NAME = {m["name"]: m for m in MSGS}


@pytest.fixture(scope="module")
def shim(tmp_path_factory: pytest.TempPathFactory) -> Any:
    out = tmp_path_factory.mktemp("shim") / "libproto_shim.so"
    subprocess.run(["gcc", "-std=c11", "-Wall", "-Wextra", "-Werror", "-O1", "-shared", "-fPIC",
                    f"-I{CORE}", "-o", str(out), str(ROOT / "tests/c/test_proto_shim.c"),
                    str(CORE / "proto_frame.c"), str(CORE / "proto_gen.c")], check=True)
    lib = ctypes.CDLL(str(out))
    lib.proto_shim_decode.restype = ctypes.c_long
    lib.proto_shim_decode.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_size_t,
                                      ctypes.c_char_p, ctypes.c_size_t,
                                      ctypes.POINTER(ctypes.c_uint32)]
    return lib


def c_decode(lib: Any, data: bytes, chunk: int) -> tuple[list[str], dict[str, int]]:
    cap = 4096 + 2048 * (data.count(0) + 1)
    buf = ctypes.create_string_buffer(cap)
    counters = (ctypes.c_uint32 * 9)()
    n = lib.proto_shim_decode(data, len(data), chunk, buf, cap, counters)
    assert n >= 0, "the C shim's output buffer was too small"
    lines = buf.raw[:n].decode().splitlines()
    return lines, dict(zip(COUNTERS, counters, strict=True))


def py_line(ev: Any) -> str:
    if isinstance(ev, DecodeError):
        kind = str(ev.kind)
        if kind in ("UNKNOWN_ID",):
            return f"{kind} seq={ev.seq} id={ev.msg_id}"
        if kind == "BAD_LENGTH":
            return f"{kind} seq={ev.seq} id={ev.msg_id} len={len(cobs.decode(ev.data)) - 6}"
        if kind == "WRONG_VERSION":
            return f"{kind} seq={ev.seq} id={ev.msg_id} version={ev.version}"
        return kind
    fields = {k: (list(v) if isinstance(v, tuple) else v.hex() if isinstance(v, bytes) else v)
              for k, v in ev.to_dict().items()}
    return f"MESSAGE seq={ev.seq} " + V2C.message_text(GEN, BY_NAME, "python", ev.name, fields)


def py_decode(data: bytes, cuts: list[int]) -> tuple[list[str], dict[str, int]]:
    dec = StreamDecoder()
    lines: list[str] = []
    prev = 0
    for cut in [*sorted(cuts), len(data)]:
        lines += [py_line(ev) for ev in dec.feed(data[prev:cut])]
        prev = cut
    return lines, dec.counters()


def frame(version: int, seq: int, mid: int, payload: bytes) -> bytes:
    body = bytes([seq, mid]) + payload
    crc = zlib.crc32(body, zlib.crc32(bytes([version])))
    return cobs.encode(body + struct.pack("<I", crc)) + b"\0"


def f32_offsets(msg: dict[str, Any]) -> list[int]:
    """Payload offsets of f32 values (random bits there could be NaN, whose
    payload Python's float does not keep; they get finite values instead)."""
    out, off = [], 0
    for fld in msg["fields"]:
        scalar, count, var = GEN.parse_type(fld["type"])
        if var:
            break
        for i in range(count):
            if scalar == "f32":
                out.append(off + 4 * i)
        off += GEN.SCALAR_SIZES[scalar] * count
    return out


@st.composite
def piece(draw: st.DrawFn) -> bytes:
    kind = draw(st.sampled_from(["ok", "ok", "ok", "version", "unknown", "length", "flip",
                                 "drop", "zero", "garbage"]))
    seq = draw(st.integers(0, 255))
    msg = draw(st.sampled_from(MSGS))
    fixed, tail = msg["_fixed_size"], msg["_max_tail"]
    n = draw(st.integers(fixed, fixed + tail))
    payload = bytearray(draw(st.binary(min_size=n, max_size=n)))
    for off in f32_offsets(msg):
        payload[off:off + 4] = struct.pack("<f", draw(st.floats(width=32, allow_nan=False)))
    if kind == "garbage":
        return draw(st.binary(max_size=300))
    if kind == "zero":
        return b"\0"
    if kind == "version":
        return frame(draw(st.integers(0, 255)), seq, msg["id"], bytes(payload))
    if kind == "unknown":
        known = {m["id"] for m in MSGS}
        mid = draw(st.integers(0, 255).filter(lambda i: i not in known))
        return frame(1, seq, mid, bytes(payload))
    if kind == "length":
        bad = draw(st.integers(0, 241).filter(lambda k: not fixed <= k <= fixed + tail))
        return frame(1, seq, msg["id"], bytes(bad * [0x5A]))
    good = frame(1, seq, msg["id"], bytes(payload))
    if kind == "flip":
        at = draw(st.integers(0, len(good) - 2))
        bit = draw(st.integers(0, 7))
        return good[:at] + bytes([good[at] ^ (1 << bit)]) + good[at + 1:]
    if kind == "drop":
        at = draw(st.integers(0, len(good) - 2))
        return good[:at] + good[at + 1:]
    return good


@settings(max_examples=400, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(pieces=st.lists(piece(), max_size=12), chunk=st.integers(0, 80),
       cuts=st.lists(st.integers(0, 4000), max_size=6))
def test_c_and_python_agree(shim: Any, pieces: list[bytes], chunk: int, cuts: list[int]) -> None:
    data = b"".join(pieces)
    c_lines, c_counters = c_decode(shim, data, chunk)
    py_lines, py_counters = py_decode(data, [c for c in cuts if c <= len(data)])
    assert c_lines == py_lines
    assert c_counters == py_counters


def test_differential_can_fail(shim: Any) -> None:
    """The comparison sees a difference: a frame's seq as each side reports it."""
    data = frame(1, 7, BY_NAME["IMU"]["id"], bytes(18))
    c_lines, _ = c_decode(shim, data, 0)
    py_lines, _ = py_decode(data, [])
    assert c_lines == py_lines == [
        "MESSAGE seq=7 IMU t_us=0 accel=[0,0,0] gyro=[0,0,0] temp=0"]
    other, _ = c_decode(shim, frame(1, 8, BY_NAME["IMU"]["id"], bytes(18)), 0)
    assert other != py_lines
