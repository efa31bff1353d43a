"""The ARM image as built (no emulator needed): layout, header, heap guard,
size report, and the pin-map generator that feeds the port.

Uses the real cross compiler and the real build outputs; builds them with
make when missing.
"""

from __future__ import annotations

import re
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pytest
from intelhex import IntelHex

ROOT = Path(__file__).resolve().parents[2]
FW = ROOT / "build" / "fw"
PORT = ROOT / "board" / "port" / "stm32f405"
ARCH = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]

# it runs `make` on the shared build/: the worker that runs every such test
pytestmark = pytest.mark.xdist_group("make")


@pytest.fixture(scope="module")
def image() -> bytes:
    if not (FW / "rotorlink.bin").is_file() or not (FW / "rotorlink.hex").is_file():
        proc = subprocess.run(["make", "-C", str(ROOT), "--no-print-directory", "firmware"],
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return (FW / "rotorlink.bin").read_bytes()


def test_vector_table_and_header_layout(image: bytes) -> None:
    sp, reset = struct.unpack_from("<II", image, 0)
    assert sp == 0x20020000  # top of the 128 KiB SRAM
    assert reset & 1 == 1 and 0x08000220 <= reset & ~1 < 0x08000000 + len(image)
    # protocol/IMAGE.md: 32-byte header at 0x200, after the 0x188-byte table.
    assert image[0x188:0x200] == b"\xff" * (0x200 - 0x188)  # gap filled as erased flash
    (magic, hver, board, major, minor, patch, _res, length, crc, build_id, load,
     _res2) = struct.unpack_from("<IHHBBBBIIIII", image, 0x200)
    assert magic == 0x4D494C52 and hver == 1 and board == 0x0405
    assert (major, minor, patch) == (0, 1, 0)
    assert load == 0x08000000
    assert length == len(image)
    body = bytearray(image[:length])
    body[0x210:0x214] = b"\0\0\0\0"
    assert zlib.crc32(bytes(body)) == crc, "header CRC does not match the image (not stamped?)"
    assert build_id != 0


def test_hex_matches_bin(image: bytes) -> None:
    ih = IntelHex(str(FW / "rotorlink.hex"))
    assert ih.minaddr() == 0x08000000
    data = ih.tobinstr(start=0x08000000, end=0x08000000 + len(image) - 1, pad=0xFF)
    assert data == image


def test_size_report_checks_the_budget(image: bytes) -> None:
    elf = FW / "rotorlink.elf"
    ok = subprocess.run([sys.executable, str(PORT / "size_report.py"), "--flash-budget", "49152",
                         "--ram-budget", "24576", str(elf)], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert "flash" in ok.stdout and f"flash {len(image)} B" in ok.stdout
    over = subprocess.run([sys.executable, str(PORT / "size_report.py"), "--flash-budget", "1024",
                           "--ram-budget", "24576", "--check", str(elf)],
                          capture_output=True, text=True)
    assert over.returncode == 1 and "over budget" in over.stderr
    missing = subprocess.run([sys.executable, str(PORT / "size_report.py"), "--flash-budget", "1",
                              "--ram-budget", "1", str(FW / "nope.elf")],
                             capture_output=True, text=True)
    assert missing.returncode == 2 and "no such file" in missing.stderr


def test_link_fails_when_malloc_is_pulled_in(tmp_path: Path, image: bytes) -> None:
    assert image  # the port objects exist
    # the self-test object too (built with the self-test image, not the product)
    proc = subprocess.run(["make", "-C", str(ROOT), "--no-print-directory", "fw-selftest"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    src = tmp_path / "heap.c"
    src.write_text("#include <stdlib.h>\nvoid *use_heap(void) { return malloc(10); }\n"
                   "void *_sbrk(int n) { (void)n; return 0; }\n")
    objs = sorted(str(p) for p in (FW / "obj" / "board" / "port" / "stm32f405").glob("*.o")
                  if p.name not in ("main.o", "selftest.o"))
    objs.append(str(FW / "obj" / "board" / "port" / "stm32f405" / "selftest.o"))
    proc = subprocess.run(
        ["arm-none-eabi-gcc", *ARCH, "--specs=nano.specs", "-nostartfiles", "-Wl,--gc-sections",
         f"-Wl,-T,{PORT / 'link.ld'}", "-Wl,--no-warn-rwx-segments", "-Wl,--undefined=use_heap",
         *objs, str(src), "-o", str(tmp_path / "heap.elf")],
        capture_output=True, text=True)
    assert proc.returncode != 0
    assert "uses no heap, but malloc got linked in" in proc.stderr


# ---- pin map generator -----------------------------------------------------------

GEN = ROOT / "hardware" / "gen_pins.py"
PINMAP = ROOT / "hardware" / "pinmap.toml"


def _gen(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(GEN), *args], capture_output=True, text=True)


def test_generated_pin_files_are_current() -> None:
    r = _gen("--check")
    assert r.returncode == 0, r.stderr


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = PINMAP.read_text()
    assert old in text, old
    p = tmp_path / "pinmap.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize(("old", "new", "message"), [
    ('function = "USART1_TX"\naf = 7', 'function = "USART1_TX"\naf = 8',
     "USART1_TX is AF7 on PA9 (DS8626 Table 9), not AF8"),
    ('pad = "PB4"\nsignal = "PWM0"', 'pad = "PB3"\nsignal = "PWM0"',
     "pin PWM0 (PB3): DS8626 Table 9 has no TIM3_CH1 on PB3"),
    ('pad = "PC9"\nsignal = "GPS_RESET"', 'pad = "PC8"\nsignal = "GPS_RESET"',
     "pad PC8 is already GPS_RESET"),
    ('pad = "PC3"\nsignal = "LED_ARMED"', 'pad = "PB11"\nsignal = "LED_ARMED"',
     "pad PB11 is reserved (USART3_RX"),
    ('function = "ADC123_IN10"', 'function = "ADC123_IN12"',
     "PC0 is ADC123_IN10 (DS8626 Table 7), not ADC123_IN12"),
    ('pad = "PB6"\nsignal = "PWM4"\nmode = "af"\nfunction = "TIM4_CH1"',
     'pad = "PC6"\nsignal = "PWM4"\nmode = "af"\nfunction = "TIM3_CH1"',
     "pad PC6 is already RC_TX"),
    ('"SONAR_TRIG", "GPS_RESET"]', '"SONAR_TRIG", "GPS_RESET", "IMU_DRDY"]',
     "[hal] pins: IMU_DRDY is mode exti"),
    ('mode = "exti"\nedge = "rising"', 'mode = "exti"',
     "exti needs 'edge'"),
])
def test_generator_rejects_impossible_pin_maps(tmp_path: Path, old: str, new: str,
                                               message: str) -> None:
    r = _gen("--check", "--pinmap", str(_variant(tmp_path, old, new)))
    assert r.returncode == 2
    assert message in r.stderr, r.stderr


def test_generator_reports_stale_output_and_bad_toml(tmp_path: Path) -> None:
    # A valid map that moves a logical pin: the committed hal_pins.h comment is stale.
    p = _variant(tmp_path, 'pad = "PC9"\nsignal = "GPS_RESET"',
                 'pad = "PC13"\nsignal = "GPS_RESET"')
    r = _gen("--check", "--pinmap", str(p))
    assert r.returncode == 1 and "hal_pins.h is stale" in r.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text("[board\n")
    r = _gen("--check", "--pinmap", str(bad))
    assert r.returncode == 2 and "bad.toml" in r.stderr


# ---- port template ------------------------------------------------------------------

def _hal_functions() -> set[str]:
    text = (ROOT / "board" / "hal" / "hal.h").read_text()
    names = set(re.findall(r"^[a-z_][\w \*]*?\b(hal_\w+)\(", text, flags=re.M))
    assert "hal_time_us" in names and "hal_noinit_words" in names, names
    return names


def test_port_template_defines_every_hal_function(tmp_path: Path) -> None:
    src = ROOT / "board" / "port" / "template" / "hal_port.c"
    obj = tmp_path / "t.o"
    proc = subprocess.run(["gcc", "-std=c11", "-Wall", "-Wextra", "-Werror",
                           "-DPORT_TEMPLATE_CHECK", f"-I{ROOT / 'board' / 'hal'}", "-c", str(src),
                           "-o", str(obj)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    nm = subprocess.run(["nm", "--defined-only", str(obj)], capture_output=True, text=True,
                        check=True).stdout
    defined = {line.split()[-1] for line in nm.splitlines() if " T " in line}
    missing = _hal_functions() - defined
    assert not missing, f"board/port/template/hal_port.c lacks {sorted(missing)}"
    # Without the check macro the template refuses to build: nobody ships it by mistake.
    proc = subprocess.run(["gcc", "-std=c11", f"-I{ROOT / 'board' / 'hal'}", "-c", str(src),
                           "-o", str(obj)], capture_output=True, text=True)
    assert proc.returncode != 0 and "is a template" in proc.stderr


def test_connector_table_names_every_pin() -> None:
    """hardware/connectors.md has a row with each pin-map signal and its pad."""
    import tomllib

    pins = tomllib.loads(PINMAP.read_text())["pin"]
    rows = [[c.strip() for c in line.split("|")[1:-1]]
            for line in (ROOT / "hardware" / "connectors.md").read_text().splitlines()
            if line.startswith("|")]
    have = {(r[2], r[3]) for r in rows if len(r) >= 4}
    missing = [(p["signal"], p["pad"]) for p in pins if (p["signal"], p["pad"]) not in have]
    assert not missing, f"connectors.md lacks rows for {missing}"
