"""The u-blox model's time fields against an independent computation (issue 14 item 2).

A small C harness drives sim/models/ublox.c alone (no firmware, no engine):
it enables NAV-PVT with a CFG-VALSET built here, ticks the model through
chosen stretches of board time and writes the receiver's raw UART bytes to
stdout. This file decodes them with its own UBX and NMEA decoders (written
from the u-blox and NMEA 0183 documents, sharing no code with the firmware's
driver) and checks every NAV-PVT's iTOW against its own UTC date and time,
computed with datetime: GPS time = UTC + 18 s (the GPS-UTC offset u-blox
reports in NAV-TIMELS since 2017-01-01), GPS weeks counted from Sunday
1980-01-06 00:00:00. pyubx2 is not installed here; pymavlink has no UBX
decoder, so no third-party cross-check is made.
"""

from __future__ import annotations

import datetime as dt
import itertools
import shutil
import struct
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
GPS_EPOCH = dt.datetime(1980, 1, 6)
GPS_MINUS_UTC_S = 18
# Board time 0 is 2026-06-01 12:00:00 UTC in the model (sim/models/ublox.c).
MODEL_T0_UTC = dt.datetime(2026, 6, 1, 12, 0, 0)

HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "ublox.h"

int main(int argc, char **argv)
{
    uint64_t t0 = strtoull(argv[1], NULL, 10), dur = strtoull(argv[2], NULL, 10);
    static uint8_t cfg[64];
    size_t cfg_n = fread(cfg, 1, sizeof cfg, stdin);
    ublox_model m;
    ublox_init(&m, 1, 0.0, 0.0, 0.0);
    ublox_power_on(&m, t0);
    ublox_rx(&m, t0 + 1000, cfg, cfg_n);
    ublox_truth tr = {.lat_deg = 47.0, .lon_deg = 8.0, .height_m = 500.0};
    uint8_t buf[4096];
    for (uint64_t t = t0; t <= t0 + dur; t += 10000) {
        ublox_tick(&m, t, &tr);
        size_t n;
        while ((n = uart_wire_due(&m.out, t, buf, sizeof buf)) > 0)
            fwrite(buf, 1, n, stdout);
    }
    fprintf(stderr, "acked %u pvt %u nmea %u dropped %u\n", m.cfg_acked, m.pvt_sent,
            m.nmea_sent, m.out.dropped);
    return m.out.dropped == 0 ? 0 : 3;
}
"""


def _fletcher(b: bytes) -> tuple[int, int]:
    a = c = 0
    for x in b:
        a = (a + x) & 0xFF
        c = (c + a) & 0xFF
    return a, c


def _ubx(cls: int, mid: int, payload: bytes) -> bytes:
    body = struct.pack("<BBH", cls, mid, len(payload)) + payload
    return b"\xb5\x62" + body + bytes(_fletcher(body))


def _valset_nav_pvt_10hz() -> bytes:
    # CFG-VALSET v0, RAM: CFG-MSGOUT-UBX_NAV_PVT_UART1 = 1 (U1), CFG-RATE-MEAS = 100 ms (U2)
    p = bytes([0, 1, 0, 0]) + struct.pack("<IB", 0x20910007, 1)
    p += struct.pack("<IH", 0x30210001, 100)
    return _ubx(0x06, 0x8A, p)


@dataclass
class Pvt:
    itow: int
    utc: dt.datetime  # with the nano field as microseconds
    valid: int
    nano: int


def _decode(stream: bytes) -> tuple[list[Pvt], list[tuple[str, list[str]]]]:
    """UBX NAV-PVT and NMEA sentences out of a receiver byte stream."""
    pvts: list[Pvt] = []
    nmea: list[tuple[str, list[str]]] = []
    i = 0
    n = len(stream)
    while i < n:
        if stream[i] == 0xB5 and i + 6 <= n and stream[i + 1] == 0x62:
            cls, mid, ln = struct.unpack_from("<BBH", stream, i + 2)
            end = i + 6 + ln + 2
            assert end <= n, "truncated UBX frame in the model's output"
            assert bytes(_fletcher(stream[i + 2 : i + 6 + ln])) == stream[end - 2 : end]
            pl = stream[i + 6 : i + 6 + ln]
            if (cls, mid) == (0x01, 0x07):
                assert ln == 92
                itow, year, mon, day, hh, mm, ss, valid = struct.unpack_from("<IHBBBBBB", pl, 0)
                nano = struct.unpack_from("<i", pl, 16)[0]
                utc = dt.datetime(year, mon, day, hh, mm, ss)
                utc += dt.timedelta(microseconds=nano / 1000)
                pvts.append(Pvt(itow, utc, valid, nano))
            i = end
            continue
        if stream[i] == ord("$"):
            j = stream.index(b"\r\n", i)
            line = stream[i + 1 : j].decode("ascii")
            body, ck = line.split("*")
            x = 0
            for ch in body.encode():
                x ^= ch
            assert int(ck, 16) == x
            f = body.split(",")
            nmea.append((f[0][2:], f))
            i = j + 2
            continue
        raise AssertionError(f"unexpected byte {stream[i]:#x} at {i}")
    return pvts, nmea


def _gps_week_itow(utc: dt.datetime) -> tuple[int, int]:
    g = utc + dt.timedelta(seconds=GPS_MINUS_UTC_S) - GPS_EPOCH
    ms = (g.days * 86400 + g.seconds) * 1000 + g.microseconds // 1000
    return ms // 604_800_000, ms % 604_800_000


@pytest.fixture(scope="module")
def harness(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.fail("no C compiler: the model harness needs gcc")
    d = tmp_path_factory.mktemp("ublox")
    src = d / "harness.c"
    src.write_text(HARNESS)
    exe = d / "harness"
    subprocess.run(
        [cc, "-std=c11", "-O1", "-Wall", "-Werror", f"-I{ROOT}/sim/models", f"-I{ROOT}/sim/engine",
         "-o", str(exe), str(src), str(ROOT / "sim/models/ublox.c"),
         str(ROOT / "sim/models/uart_wire.c"), str(ROOT / "sim/engine/rng.c"), "-lm"],
        check=True,
    )
    return exe


def _run(exe: Path, t0_s: float, dur_s: float) -> tuple[list[Pvt], list[tuple[str, list[str]]]]:
    r = subprocess.run([str(exe), str(int(t0_s * 1e6)), str(int(dur_s * 1e6))],
                       input=_valset_nav_pvt_10hz(), capture_output=True, check=True)
    return _decode(r.stdout)


def test_the_independent_computation_itself() -> None:
    # Fixed points of the GPS calendar: 2026-06-01 is GPS day 16948, a Monday
    # (GPS day 0, 1980-01-06, was a Sunday); week 2421 starts on 2026-05-31.
    assert (dt.date(2026, 6, 1) - GPS_EPOCH.date()).days == 16948
    assert _gps_week_itow(dt.datetime(2026, 6, 1, 12, 0, 0)) == (2421, 86400_000 + 43218_000)
    assert _gps_week_itow(dt.datetime(2026, 6, 6, 23, 59, 42)) == (2422, 0)


@pytest.mark.parametrize(
    ("label", "t0_s", "dur_s"),
    [
        ("start of the run", 0.0, 3.0),
        ("UTC midnight (date changes)", 43190.0, 20.0),
        ("GPS week rollover (Saturday 23:59:42 UTC)", 475175.0, 15.0),
    ],
)
def test_nav_pvt_itow_matches_its_own_date(harness: Path, label: str, t0_s: float,
                                           dur_s: float) -> None:
    pvts, nmea = _run(harness, t0_s, dur_s)
    assert len(pvts) >= int((dur_s - 0.6) * 10), label  # 10 Hz from 0.5 s after power-on
    wrong = []
    for p in pvts:
        assert p.valid & 0x03 == 0x03  # validDate, validTime
        _, itow = _gps_week_itow(p.utc)
        if p.itow != itow:
            wrong.append((p.utc.isoformat(), p.itow, itow))
    assert not wrong, f"{label}: {len(wrong)} of {len(pvts)} NAV-PVT disagree, first {wrong[:3]}"
    # the UTC fields follow board time from the model's start date
    first = pvts[0]
    assert first.utc - MODEL_T0_UTC == dt.timedelta(seconds=t0_s + 0.5)
    steps = {(b.utc - a.utc) for a, b in itertools.pairwise(pvts)}
    assert steps == {dt.timedelta(milliseconds=100)}
    # NMEA RMC (same receiver, same epochs) carries the same UTC date and time
    rmc = [f for t, f in nmea if t == "RMC"]
    assert rmc
    by_time = {p.utc: p for p in pvts}
    matched = 0
    for f in rmc:
        hh, mm, ss = int(f[1][0:2]), int(f[1][2:4]), float(f[1][4:])
        day, mon, yy = int(f[9][0:2]), int(f[9][2:4]), int(f[9][4:6])
        t = dt.datetime(2000 + yy, mon, day, hh, mm) + dt.timedelta(seconds=ss)
        if t in by_time:
            matched += 1
    assert matched == len(rmc), f"{label}: {len(rmc) - matched} RMC times match no NAV-PVT"


def test_week_rollover_wraps_itow_to_zero(harness: Path) -> None:
    pvts, _ = _run(harness, 475175.0, 15.0)
    itows = [p.itow for p in pvts]
    k = next(i for i in range(1, len(itows)) if itows[i] < itows[i - 1])
    assert itows[k] == 0 or itows[k] < 100  # first epoch of the new week
    assert itows[k - 1] >= 604_800_000 - 100


def test_board_gps_telemetry_carries_consistent_time() -> None:
    """End to end: the firmware's GPS messages from the emulator (model, real
    driver, core, link) keep iTOW and the UTC fields consistent."""
    from rotorlink.protocol import CATALOGUE_HASH, PROTOCOL_VERSION, Encoder, StreamDecoder
    from rotorlink.protocol import messages as msgs
    from rotorlink.sim import image as image_mod
    from rotorlink.sim.lib import Engine

    eng = Engine()
    eng.start("stand", 3)
    eng.flash_load(image_mod.default_image())
    enc, dec = Encoder(), StreamDecoder()
    eng.run(100_000)
    eng.link_rx(b"\0" + enc.encode("HELLO_REQ", proto_version=PROTOCOL_VERSION,
                                   catalogue_hash=CATALOGUE_HASH))
    gps: list[msgs.GPS] = []
    for _ in range(200):  # 4 s of board time
        eng.run(20_000)
        gps += [m for m in dec.feed(eng.link_tx()) if isinstance(m, msgs.GPS)]
    ubx = [m for m in gps if m.source == 0 and m.valid & 0x03 == 0x03]
    assert len(ubx) >= 20, f"{len(gps)} GPS messages, {len(ubx)} from NAV-PVT with date and time"
    for m in ubx:
        utc = dt.datetime(m.year, m.month, m.day, m.hour, m.minute, m.second)
        _, itow = _gps_week_itow(utc)
        assert m.itow_ms // 1000 == itow // 1000, (utc.isoformat(), m.itow_ms, itow)
