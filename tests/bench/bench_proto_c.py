#!/usr/bin/env python3
"""C decoder benchmark: instructions per IMU frame (decode + unpack).

1. callgrind: builds tests/bench/bench_proto_c.c (the rotorlink decoder, -Os
   as on the board) and its peer tests/bench/bench_proto_c_mavlink.c (MAVLink
   2's C parser from pymavlink's mavgen, common dialect, on HIGHRES_IMU and
   SCALED_IMU), runs each under `valgrind --tool=callgrind
   --toggle-collect=bench_run` for two frame counts, and reports the marginal
   x86-64 instructions per frame (the difference, so set-up costs cancel) and
   the ratio to MAVLink.
2. Cortex-M4: builds tests/bench/bench_proto_c_m4.c with arm-none-eabi-gcc
   (-mcpu=cortex-m4 -Os, the firmware's flags), runs it bare-metal on QEMU's
   netduinoplus2 in single-step mode with every executed instruction logged,
   and counts the Thumb-2 instructions per frame between its markers.

The share of a 168 MHz M4 at a 1 kHz IMU stream assumes about 1.25 cycles per
instruction (Thumb-2 at -Os, flash through the ART accelerator): an estimate;
QEMU counts instructions, not cycles.

    tests/bench/bench_proto_c.py [--frames N]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import pymavlink

ROOT = Path(__file__).resolve().parents[2]
BUILD = ROOT / "build" / "proto" / "bench"
CPU_HZ = 168e6
IMU_HZ = 1000
CPI = 1.25
PY = ROOT / ".venv" / "bin" / "python"


class BenchError(Exception):
    """A benchmark step failed; the message says which and why."""


def sh(cmd: list[str], what: str) -> str:
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except FileNotFoundError as e:
        raise BenchError(f"{what}: {e.filename} not found") from None
    if res.returncode != 0:
        raise BenchError(f"{what} failed ({res.returncode}):\n{res.stderr.strip()}")
    return res.stdout


def build() -> tuple[Path, Path, Path]:
    BUILD.mkdir(parents=True, exist_ok=True)
    ours = BUILD / "bench_proto_c"
    sh(["gcc", "-std=c11", "-Os", "-Wall", "-Wextra", "-Werror", f"-I{ROOT / 'board/core'}",
        "-o", str(ours), str(ROOT / "tests/bench/bench_proto_c.c"),
        str(ROOT / "board/core/proto_frame.c"), str(ROOT / "board/core/proto_gen.c")],
       "building bench_proto_c")
    mav_dir = BUILD / "mavlink_c"
    if not (mav_dir / "common" / "mavlink.h").exists():
        xml = Path(pymavlink.__file__).parent / "dialects" / "v20" / "common.xml"
        sh([str(PY), "-m", "pymavlink.tools.mavgen", "--lang=C", "--wire-protocol=2.0",
            f"--output={mav_dir}", str(xml)], "generating MAVLink C headers (mavgen)")
    peer = BUILD / "bench_proto_c_mavlink"
    # mavgen's headers are not warning-clean under -Wextra; they are the peer, not ours.
    sh(["gcc", "-std=gnu11", "-Os", "-w", f"-I{mav_dir}", "-o", str(peer),
        str(ROOT / "tests/bench/bench_proto_c_mavlink.c")], "building the MAVLink peer")
    return ours, peer, mav_dir


def instructions(binary: Path, mode: str, frames: int) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        sh(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
            "--toggle-collect=bench_run", str(binary), mode, str(frames)],
           f"callgrind {binary.name} {mode} {frames}")
        text = out.read_text()
    m = re.search(r"^(?:totals|summary):\s+(\d+)", text, re.M)
    if not m:
        raise BenchError(f"no totals in the callgrind output of {binary.name} {mode}")
    return int(m.group(1))


M4_FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16", "-Os",
            "-ffunction-sections", "-fdata-sections", "-nostartfiles", "--specs=nano.specs",
            "--specs=nosys.specs", "-Wl,--gc-sections",
            "-T", str(ROOT / "tests/bench/bench_proto_c_m4.ld")]


def build_m4(mav_dir: Path) -> dict[str, tuple[Path, Path]]:
    """The three Cortex-M4 ELFs, each with the source that sets its frame counts."""
    start = str(ROOT / "tests/bench/bench_proto_c_m4_start.c")
    ours_src = ROOT / "tests/bench/bench_proto_c_m4.c"
    mav_src = ROOT / "tests/bench/bench_proto_c_m4_mavlink.c"
    out = {"rotorlink": (BUILD / "bench_proto_c_m4.elf", ours_src),
           "highres": (BUILD / "bench_proto_c_m4_highres.elf", mav_src),
           "scaled": (BUILD / "bench_proto_c_m4_scaled.elf", mav_src)}
    sh(["arm-none-eabi-gcc", "-std=c11", "-Wall", "-Wextra", "-Werror", *M4_FLAGS,
        f"-I{ROOT / 'board/core'}", "-o", str(out["rotorlink"][0]), str(ours_src), start,
        str(ROOT / "board/core/proto_frame.c"), str(ROOT / "board/core/proto_gen.c")],
       "building the Cortex-M4 benchmark")
    for name, flag in (("highres", "1"), ("scaled", "0")):
        sh(["arm-none-eabi-gcc", "-std=gnu11", "-w", *M4_FLAGS, f"-DBENCH_HIGHRES={flag}",
            f"-I{mav_dir}", "-o", str(out[name][0]), str(mav_src), start],
           f"building the Cortex-M4 MAVLink peer ({name})")
    return out


def m4_per_frame(elf: Path, src: Path) -> float:
    """Thumb-2 instructions per frame, counted by QEMU in single-step mode."""
    text = src.read_text()
    fa = re.search(r"#define FRAMES_A (\d+)u", text)
    fb = re.search(r"#define FRAMES_B (\d+)u", text)
    if not fa or not fb:
        raise BenchError(f"FRAMES_A/FRAMES_B not found in {src.name}")
    syms = sh(["arm-none-eabi-nm", str(elf)], "reading the ELF's symbols")
    m = re.search(r"^([0-9a-f]{8}) T bench_mark$", syms, re.M)
    if not m:
        raise BenchError(f"bench_mark not found in {elf.name}")
    marker = f"/{m.group(1)}/"
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "exec.log"
        try:
            res = subprocess.run(
                ["qemu-system-arm", "-M", "netduinoplus2", "-nographic", "-monitor", "none",
                 "-serial", "none", "-semihosting-config", "enable=on,target=native",
                 "-kernel", str(elf), "-singlestep", "-d", "exec,nochain", "-D", str(log)],
                capture_output=True, text=True, timeout=300, check=False)
        except (FileNotFoundError, subprocess.TimeoutExpired) as e:
            raise BenchError(f"qemu-system-arm: {e}") from None
        if res.returncode != 0:
            raise BenchError(f"{elf.name} exited {res.returncode} (frames lost?) "
                             f"{res.stderr.strip()}")
        marks = []
        with log.open() as f:
            for i, line in enumerate(f):
                if marker in line:
                    marks.append(i)
    if len(marks) != 3:
        raise BenchError(f"expected 3 marker hits in the QEMU trace of {elf.name}, "
                         f"got {len(marks)}")
    small, large = marks[1] - marks[0], marks[2] - marks[1]
    return (large - small) / (int(fb.group(1)) - int(fa.group(1)))


def per_frame(binary: Path, mode: str, frames: int) -> float:
    small = instructions(binary, mode, frames // 10)
    large = instructions(binary, mode, frames)
    return (large - small) / (frames - frames // 10)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=20000, help="frames in the large run")
    args = ap.parse_args(argv)
    if args.frames < 100:
        print("bench_proto_c: --frames must be at least 100", file=sys.stderr)
        return 2
    try:
        ours, peer, mav_dir = build()
        chunk = per_frame(ours, "chunk", args.frames)
        byte = per_frame(ours, "byte", args.frames)
        highres = per_frame(peer, "highres", args.frames)
        scaled = per_frame(peer, "scaled", args.frames)
        m4 = {name: m4_per_frame(elf, src) for name, (elf, src) in build_m4(mav_dir).items()}
    except BenchError as e:
        print(f"bench_proto_c: {e}", file=sys.stderr)
        return 1

    def share(instr: float) -> float:
        return instr * CPI * IMU_HZ / CPU_HZ * 100

    print("C decoder, IMU frame (26 bytes on the wire), decode + unpack, callgrind "
          "(x86-64 instructions, gcc -Os):")
    print(f"  rotorlink, 64-byte chunks : {chunk:7.0f} instr/frame  "
          f"({chunk / 26:.1f}/byte) -> {share(chunk):.3f}% of a 168 MHz M4 at 1 kHz")
    print(f"  rotorlink, byte by byte   : {byte:7.0f} instr/frame  "
          f"({byte / 26:.1f}/byte) -> {share(byte):.3f}% of a 168 MHz M4 at 1 kHz")
    print(f"  MAVLink 2 HIGHRES_IMU     : {highres:7.0f} instr/frame  "
          f"(74 bytes) -> {share(highres):.3f}%")
    print(f"  MAVLink 2 SCALED_IMU      : {scaled:7.0f} instr/frame  "
          f"(36 bytes) -> {share(scaled):.3f}%")
    print(f"  ratio MAVLink/rotorlink (chunks): HIGHRES_IMU {highres / chunk:.2f}x, "
          f"SCALED_IMU {scaled / chunk:.2f}x")
    print("Cortex-M4 build (arm-none-eabi-gcc -mcpu=cortex-m4 -Os, Thumb-2 instructions counted "
          "by QEMU single-step):")
    ours_m4 = m4["rotorlink"]
    for label, key in (("rotorlink, 64-byte chunks", "rotorlink"),
                       ("MAVLink 2 HIGHRES_IMU    ", "highres"),
                       ("MAVLink 2 SCALED_IMU     ", "scaled")):
        v = m4[key]
        print(f"  {label} : {v:7.0f} instr/frame -> ~{v * CPI:.0f} cycles, "
              f"{v * CPI / CPU_HZ * 1e6:.2f} us -> {share(v):.3f}% of a 168 MHz M4 at 1 kHz")
    print(f"  ratio MAVLink/rotorlink on the M4: HIGHRES_IMU {m4['highres'] / ours_m4:.2f}x, "
          f"SCALED_IMU {m4['scaled'] / ours_m4:.2f}x")
    print(f"  (cycles assume {CPI} cycles per instruction; QEMU counts instructions, "
          "not cycles)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
