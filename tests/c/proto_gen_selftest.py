#!/usr/bin/env python3
"""Self-test of protocol/gen.py's C side (run by `make proto-gen-selftest`).

Runs the real generator as a subprocess into a temporary tree and checks that
  - `--check` passes on fresh output and names each stale or missing C file;
  - the C and Python outputs carry the same catalogue hash, and it is the hash
    the catalogue defines (SHA-256 of the doc-free canonical JSON, first four
    bytes little-endian), computed here independently;
  - catalogues the C emitter cannot express fail with a message naming the
    message, field or enum;
  - malformed golden vectors make tests/c/vectors_to_c.py fail naming the
    file, vector and field.
Exit status 0 when every check holds; each failure is printed.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
GEN = ROOT / "protocol" / "gen.py"
CATALOGUE = ROOT / "protocol" / "catalogue.toml"
C_FILES = ("board/core/proto_gen.h", "board/core/proto_gen.c")
failures: list[str] = []


def check(cond: bool, what: str) -> None:
    if not cond:
        failures.append(what)
        print(f"FAIL: {what}", file=sys.stderr)


def gen(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(GEN), *args], capture_output=True, text=True,
                          check=False)


def strip_docs(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: strip_docs(v) for k, v in obj.items() if k != "doc"}
    if isinstance(obj, list):
        return [strip_docs(v) for v in obj]
    return obj


def expected_hash() -> int:
    with CATALOGUE.open("rb") as f:
        raw = tomllib.load(f)
    canon = json.dumps(strip_docs(raw), sort_keys=True, separators=(",", ":"))
    return int.from_bytes(hashlib.sha256(canon.encode()).digest()[:4], "little")


def bad_catalogue(tmp: Path, name: str, old: str, new: str, want: str) -> None:
    text = CATALOGUE.read_text()
    check(old in text, f"{name}: the catalogue no longer contains {old!r}")
    path = tmp / f"{name}.toml"
    path.write_text(text.replace(old, new, 1))
    res = gen("--check", "--catalogue", str(path), "--root", str(tmp / "unused"))
    check(res.returncode == 2, f"{name}: exit {res.returncode}, want 2 ({res.stderr.strip()})")
    check(want in res.stderr, f"{name}: error {res.stderr.strip()!r} does not say {want!r}")


def bad_vectors(tmp: Path) -> None:
    """tests/c/vectors_to_c.py names the file, vector and field of a bad vector."""
    counters = dict.fromkeys(("frames_ok", "cobs_errors", "too_short", "oversize", "crc_errors",
                              "wrong_version", "unknown_id", "bad_length", "seq_gaps"), 0)
    imu = {"t_us": 1, "accel": [1, 2, 3], "gyro": [4, 5, 6], "temp": 7}
    cases = [
        ("unknown_message", {"message": "IMUX", "seq": 0, "fields": imu}, counters,
         "unknown message 'IMUX'"),
        ("missing_field", {"message": "IMU", "seq": 0, "fields": {"t_us": 1}}, counters,
         "IMU fields differ from the catalogue (missing ['accel', 'gyro', 'temp']"),
        ("int_range", {"message": "IMU", "seq": 0, "fields": {**imu, "temp": 40000}}, counters,
         "IMU.temp: 40000 is out of range for i16"),
        ("array_length", {"message": "IMU", "seq": 0, "fields": {**imu, "accel": [1, 2]}},
         counters, "IMU.accel: expected a list of 3 values"),
        ("f32_inexact", {"message": "RPM", "seq": 0,
                         "fields": {"t_us": 0, "rpm": [0.1, 0.0], "stale": 0}},
         counters, "RPM.rpm[0]: 0.1 is not exactly representable as f32"),
        ("bad_seq", {"message": "IMU", "seq": 256, "fields": imu}, counters,
         "seq 256 is not a u8"),
        ("bad_error", {"error": "CRC32"}, counters, "unknown error 'CRC32'"),
        ("missing_counter", {"error": "CRC"}, {"frames_ok": 0}, "'counters' must have exactly"),
    ]
    for name, event, ctrs, want in cases:
        path = tmp / f"{name}.json"
        path.write_text(json.dumps({"protocol_version": 1, "catalogue_hash": 0, "vectors": [
            {"name": name, "stream": "00", "events": [event], "counters": ctrs}]}))
        res = subprocess.run([sys.executable, str(ROOT / "tests/c/vectors_to_c.py"), "-o",
                              str(tmp / "out.h"), str(path)],
                             capture_output=True, text=True, check=False)
        check(res.returncode == 1, f"vectors_to_c {name}: exit {res.returncode}, want 1")
        check(want in res.stderr and f"{name}.json" in res.stderr,
              f"vectors_to_c {name}: {res.stderr.strip()!r} does not say {want!r}")


def main() -> int:
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        tree = tmp / "tree"
        res = gen("--root", str(tree))
        check(res.returncode == 0, f"generating into a fresh tree: {res.stderr.strip()}")
        res = gen("--check", "--root", str(tree))
        check(res.returncode == 0, f"--check on fresh output: {res.stderr.strip()}")
        for rel in C_FILES:
            shutil.copy(tree / rel, tmp / "saved")
            with (tree / rel).open("a") as f:
                f.write("/* edited by hand */\n")
            res = gen("--check", "--root", str(tree))
            check(res.returncode == 1, f"--check after editing {rel}: exit {res.returncode}")
            check(f"stale generated file: {rel}" in res.stderr,
                  f"--check does not name {rel}: {res.stderr.strip()!r}")
            (tree / rel).unlink()
            res = gen("--check", "--root", str(tree))
            check(res.returncode == 1 and rel in res.stderr, f"--check with {rel} missing")
            shutil.copy(tmp / "saved", tree / rel)
        res = gen("--check", "--root", str(tree))
        check(res.returncode == 0, "--check after restoring the files")

        header = (tree / C_FILES[0]).read_text()
        py = (tree / "host/rotorlink/protocol/_catalogue.py").read_text()
        c_hash = re.search(r"#define PROTO_CATALOGUE_HASH (0x[0-9a-f]{8})u", header)
        py_hash = re.search(r"^CATALOGUE_HASH = (0x[0-9a-f]{8})$", py, re.M)
        check(c_hash is not None and py_hash is not None, "hash constants not found")
        if c_hash and py_hash:
            want = expected_hash()
            check(int(c_hash.group(1), 16) == want,
                  f"C hash {c_hash.group(1)} != catalogue hash {want:#010x}")
            check(int(py_hash.group(1), 16) == want,
                  f"Python hash {py_hash.group(1)} != catalogue hash {want:#010x}")
        # the committed files are the fresh ones
        for rel in C_FILES:
            check((ROOT / rel).read_text() == (tree / rel).read_text(), f"{rel} is stale")

        bad_catalogue(tmp, "keyword_field", '{ name = "mode", type = "u8", enum = "reboot_mode" }',
                      '{ name = "int", type = "u8", enum = "reboot_mode" }',
                      "REBOOT.int: 'int' is not usable as a C identifier")
        bad_catalogue(tmp, "enum_clash", "[enum.arm_state]", "[enum.nack]\nBAD_LENGTH = 9\n\n"
                      "[enum.arm_state]", "PROTO_NACK_BAD_LENGTH")
        bad_catalogue(tmp, "bad_reply", 'reply = "TIMESYNC"', 'reply = "TIMESYNCH"',
                      "TIMESYNC_REQ: reply 'TIMESYNCH' is not a message")
        bad_catalogue(tmp, "float_constant", "output_channels = 8", "output_channels = 8.5",
                      "protocol.output_channels: only integer constants")
        bad_catalogue(tmp, "bad_type", '{ name = "stale", type = "u8"',
                      '{ name = "stale", type = "u9"', "RPM.stale: unknown type 'u9'")
        bad_vectors(tmp)
    if failures:
        print(f"proto_gen_selftest: {len(failures)} check(s) failed", file=sys.stderr)
        return 1
    print("proto_gen_selftest: gen.py --check and the C emitter's errors behave")
    return 0


if __name__ == "__main__":
    sys.exit(main())
