"""`decode`: exact SI values, enum names, text and 64-bit board times, from
a log written with proto-py's LogWriter and real encoded frames."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli
from rotorlink.decode import decode_file, unwrap_us
from rotorlink.protocol.codec import Encoder
from rotorlink.protocol.log import LogWriter

WRAP = 1 << 32


def make_log(path: Path) -> list[int]:
    enc = Encoder()
    stamps = [WRAP - 3000 + 1000 * k for k in range(6)]  # crosses the u32 wrap
    with LogWriter(path) as w:
        t = 1_700_000_000_000_000_000
        for k, ts in enumerate(stamps):
            frame = enc.encode("IMU", t_us=ts % WRAP, accel=[2048, -2048, 0],
                               gyro=[164, 0, -164], temp=132)
            # split the frame across two records, as a serial read would
            w.write(frame[:7], t + k * 1_000_000)
            w.write(frame[7:], t + k * 1_000_000 + 500)
        w.write(enc.encode("STATUS", **status_fields()), t + 10_000_000)
        w.write(enc.encode("TEXT", severity=4, text=b'low "battery", 11.1 V'),
                t + 11_000_000)
        w.write(b"\x07garbage\x00", t + 12_000_000)
    return stamps


def status_fields() -> dict[str, int]:
    d = dict.fromkeys(
        ["uptime_ms", "reset_cause", "sensors_present", "sensors_healthy", "frames_ok",
         "crc_errors", "seq_gaps", "decode_errors", "rx_overruns", "tx_dropped",
         "outputs_clamped", "outputs_rejected", "failsafe_events", "loop_max_us",
         "load_permille", "battery_mv", "imu_errors", "gps_errors", "range_errors",
         "loadcell_errors", "rc_errors", "flags"], 0)
    d.update(arm_state=1, failsafe=2, output_source=3, load_permille=123, battery_mv=11100)
    return d


def test_csv_values_are_si_with_units(tmp_path: Path) -> None:
    log = tmp_path / "cap.rlog"
    stamps = make_log(log)
    capture, paths = decode_file(log)
    assert [p.name for p in paths] == ["cap.TEXT.csv", "cap.STATUS.csv", "cap.IMU.csv"]
    assert capture.counters["frames_ok"] == 8
    rows = list(csv.reader((tmp_path / "cap.IMU.csv").open()))
    head = rows[0]
    assert head[:5] == ["t_host_ns (ns)", "t_board_us (us)", "seq", "t_us (us)",
                        "accel[0] (m/s^2)"]
    assert head[-1] == "temp (degC)"
    assert len(rows) == 7
    first = dict(zip(head, rows[1], strict=True))
    # received when its last byte (the delimiter) arrived: the second record
    assert first["t_host_ns (ns)"] == "1700000000000000500"
    assert float(first["accel[0] (m/s^2)"]) == pytest.approx(9.80665)
    assert float(first["accel[1] (m/s^2)"]) == pytest.approx(-9.80665)
    assert float(first["gyro[0] (rad/s)"]) == pytest.approx(164 * 0.0010642251536550997)
    assert float(first["temp (degC)"]) == pytest.approx(132 / 132.48 + 25, abs=1e-6)
    board_t = [int(r[1]) for r in rows[1:]]
    assert board_t == stamps  # unwrapped past 2^32, not back to 0
    status = next(iter(csv.DictReader((tmp_path / "cap.STATUS.csv").open())))
    assert status["arm_state"] == "ARMED" and status["failsafe"] == "FAILSAFE"
    assert status["output_source"] == "FAILSAFE"
    assert float(status["load_permille (%)"]) == pytest.approx(12.3)
    assert status["battery_mv (mV)"] == "11100"
    text = next(iter(csv.DictReader((tmp_path / "cap.TEXT.csv").open())))
    assert text["severity"] == "WARNING" and text["text"] == 'low "battery", 11.1 V'


def test_npz_per_message_type(tmp_path: Path) -> None:
    log = tmp_path / "cap.rlog"
    stamps = make_log(log)
    _, paths = decode_file(log, tmp_path / "out", "npz", messages=["IMU"])
    assert [p.name for p in paths] == ["cap.IMU.npz"]
    z = np.load(paths[0])
    assert z["accel"].shape == (6, 3)
    np.testing.assert_allclose(z["accel"][:, 0], 9.80665)
    assert z["t_board_us"].tolist() == stamps
    assert json.loads(str(z["units"]))["gyro"] == "rad/s"


def test_unwrap_handles_several_wraps_and_reordering() -> None:
    t = np.array([WRAP - 10, 5, WRAP - 2, 20, 2**31, WRAP - 1, 3], dtype=np.uint64)
    out = unwrap_us(t.astype(np.uint32))
    assert out.tolist() == [WRAP - 10, WRAP + 5, WRAP - 2, WRAP + 20, WRAP + 2**31,
                            2 * WRAP - 1, 2 * WRAP + 3]


def test_decode_cli_reports_counts_and_raw_capture(tmp_path: Path) -> None:
    log = tmp_path / "cap.rlog"
    make_log(log)
    r = run_cli(["decode", str(log)])
    assert r.returncode == 0, r.stderr
    assert "8 frames" in r.stdout and "IMU: 6 rows" in r.stdout
    assert "cobs_errors 1" in r.stdout or "crc_errors 1" in r.stdout
    raw = tmp_path / "bare.bin"
    enc = Encoder()
    raw.write_bytes(b"".join(enc.encode("RANGE", t_us=i, distance=1500, quality=90, status=0)
                             for i in range(10)))
    r = run_cli(["decode", str(raw), "--raw"])
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader((tmp_path / "bare.RANGE.csv").open()))
    assert len(rows) == 10 and float(rows[0]["distance (m)"]) == pytest.approx(1.5)
    assert "t_host_ns (ns)" not in rows[0]  # a bare capture has no receive times
