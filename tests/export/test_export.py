"""MCAP, Parquet and tlog from a recorded emulator run, each read back with
its own ecosystem's reader (the mcap library, pyarrow, pymavlink) and checked
message by message against the batch decode of the same `.rlog`."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pyarrow.parquet as pq
import pytest
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import NonSeekingReader, make_reader
from pymavlink import mavutil
from rotorlink.decode import columns, unwrap_us
from rotorlink.export import ExportError
from rotorlink.export.mcapfile import (
    GPS_FIX_TOPIC,
    TOPIC_PREFIX,
    McapRecorder,
    log_to_mcap,
    read_mcap,
)
from rotorlink.export.parquet import write_parquet
from rotorlink.export.schema import json_schema
from rotorlink.export.tlog import log_to_tlog
from rotorlink.protocol import decode_log
from rotorlink.protocol.catalogue import message_spec

ROTORLINK = str(Path(sys.executable).with_name("rotorlink"))


@pytest.fixture(scope="module")
def run_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two seconds of board time (at least) of the emulated stand, recorded by the CLI."""
    out = tmp_path_factory.mktemp("export") / "run.rlog"
    proc = subprocess.run([ROTORLINK, "log", "--sim", "stand", "-o",
                           str(out), "--duration", "2"], capture_output=True, text=True,
                          timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    return out


def _mcap_messages(path: Path) -> dict[str, list[tuple[int, int, dict[str, Any]]]]:
    by_topic: dict[str, list[tuple[int, int, dict[str, Any]]]] = defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema is not None and schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            obj = json.loads(message.data)
            jsonschema.validate(obj, json.loads(schema.data))
            by_topic[channel.topic].append((message.log_time, message.publish_time, obj))
    return by_topic


def test_every_schema_is_valid_json_schema() -> None:
    for name in ("IMU", "IMU_BATCH", "GPS", "STATUS", "TEXT", "LOADCELL", "HELLO"):
        jsonschema.Draft202012Validator.check_schema(json_schema(name))
    gps = json_schema("GPS")
    assert "unit: deg" in gps["properties"]["lat"]["description"]
    assert gps["properties"]["fix_type_name"]["type"] == "string"


def test_mcap_matches_the_rlog_decode_field_by_field(run_log: Path, tmp_path: Path) -> None:
    dst = tmp_path / "run.mcap"
    rec = log_to_mcap(run_log, dst)
    capture = decode_log(run_log)
    assert rec.messages == len(capture)
    assert rec.decode_errors == len(capture.errors)  # the same frames rejected (a torn first one)
    topics = _mcap_messages(dst)
    assert set(topics) >= {TOPIC_PREFIX + n for n in capture.names()}
    for name in capture.names():
        got = topics[TOPIC_PREFIX + name]
        rows = capture[name]
        assert len(got) == len(rows), name
        assert [g[0] for g in got] == rows["t_host_ns"].tolist()  # log time = host receive
        spec = message_spec(name)
        for col in columns(capture, name):
            if col.name == "t_host_ns":
                continue
            key, _, idx = col.name.partition("[")
            if key not in spec.by_name and key not in ("t_board_us", "seq"):
                continue
            mine = [g[2][key] for g in got]
            if idx:
                mine = [m[int(idx[:-1])] for m in mine]
            ref = col.values.tolist()
            if spec.by_name.get(key) is not None and spec.by_name[key].is_tail:
                assert mine == ref, name
            else:
                np.testing.assert_allclose(mine, ref, rtol=1e-12, atol=0, err_msg=col.name)
    # board time mapped onto the host clock: within the link's latency of the receive time
    imu = topics[TOPIC_PREFIX + "IMU"]
    lag = np.array([log - pub for log, pub, _ in imu[len(imu) // 2:]])
    # ns: published before received, within the fit's uncertainty (a round trip or so)
    assert -20e6 < np.median(lag) < 200e6
    fixes = topics.get(GPS_FIX_TOPIC, [])
    gps = topics[TOPIC_PREFIX + "GPS"]
    with_fix = [g for g in gps if g[2]["fix_type"] >= 2]
    assert len(fixes) == len(with_fix) > 0
    assert fixes[-1][2]["latitude"] == with_fix[-1][2]["lat"]


def test_mcap_recorder_killed_mid_chunk_reads_up_to_its_last_chunk(run_log: Path,
                                                                   tmp_path: Path) -> None:
    """A recording cut off (as by kill -9) without its summary still reads, up to the
    chunks flushed; the open chunk is what it loses."""
    capture = decode_log(run_log)
    dst = tmp_path / "cut.mcap"
    code = (
        "import os, sys\n"
        "from rotorlink.export.mcapfile import McapRecorder\n"
        "from rotorlink.protocol.log import LogReader\n"
        "rec = McapRecorder(sys.argv[2], max_delay_s=0)\n"
        "recs = list(LogReader(sys.argv[1]))\n"
        "for i, r in enumerate(recs):\n"
        "    rec.feed(r.data, r.t_ns)\n"
        "    if i == len(recs) // 2: rec.flush(); os.kill(os.getpid(), 9)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code, str(run_log), str(dst)],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == -9, proc.stderr
    count = 0
    with open(dst, "rb") as f:
        with pytest.raises(McapError):  # no footer: the seeking reader cannot find a summary
            make_reader(f).get_summary()
        f.seek(0)
        with pytest.raises(EndOfFile):  # the linear reader reads every whole chunk, then ends
            for _s, _c, _m in NonSeekingReader(f).iter_messages(log_time_order=False):
                count += 1
    assert 0.3 * len(capture) < count < len(capture)
    assert sum(1 for _ in read_mcap(dst)) == count


def test_mcap_refuses_to_overwrite_and_names_a_directory(tmp_path: Path) -> None:
    McapRecorder(tmp_path / "a.mcap").close()
    with pytest.raises(ExportError, match="already exists"):
        McapRecorder(tmp_path / "a.mcap")
    with pytest.raises(ExportError, match="is a directory"):
        McapRecorder(tmp_path)


def test_parquet_has_the_rows_and_units(run_log: Path, tmp_path: Path) -> None:
    capture = decode_log(run_log)
    paths = write_parquet(capture, tmp_path, "run")
    assert len(paths) == len(capture.names())
    for name, path in zip(capture.names(), paths, strict=True):
        table = pq.read_table(path)
        assert table.num_rows == len(capture[name])
        assert table.schema.metadata[b"rotorlink.message"] == name.encode()
    imu = pq.read_table(tmp_path / "run.IMU.parquet")
    assert imu.schema.field("accel[2]").metadata[b"unit"] == b"m/s^2"
    assert imu.schema.field("t_board_us").metadata[b"unit"] == b"us"
    np.testing.assert_array_equal(imu.column("t_board_us").to_numpy(),
                                  unwrap_us(capture["IMU"]["t_us"]))
    np.testing.assert_allclose(imu.column("accel[2]").to_numpy(),
                               capture.scaled("IMU", "accel")[:, 2])
    status = pq.read_table(tmp_path / "run.STATUS.parquet")
    assert set(status.column("arm_state").to_pylist()) <= {"DISARMED", "ARMED"}


def test_tlog_replays_in_pymavlink_with_every_crc_valid(run_log: Path, tmp_path: Path) -> None:
    capture = decode_log(run_log)
    dst = tmp_path / "run.tlog"
    written = log_to_tlog(run_log, dst)
    conn = mavutil.mavlink_connection(str(dst))
    counts: Counter[str] = Counter()
    stamps = []
    while (m := conn.recv_match()) is not None:
        counts[m.get_type()] += 1
        stamps.append(m._timestamp)
    assert counts["BAD_DATA"] == 0
    assert sum(counts.values()) == written
    assert counts["SCALED_IMU"] == len(capture["IMU"])
    assert counts["GPS_RAW_INT"] == len(capture["GPS"])
    assert counts["HEARTBEAT"] >= 1
    t_host = capture["IMU"]["t_host_ns"]
    assert stamps[0] >= t_host.min() / 1e9 - 1 and stamps[-1] <= t_host.max() / 1e9 + 1
    assert stamps == sorted(stamps)


def test_decode_cli_writes_each_format(run_log: Path, tmp_path: Path) -> None:
    for fmt, suffix in (("mcap", "run.mcap"), ("tlog", "run.tlog"),
                        ("parquet", "run.IMU.parquet")):
        out = tmp_path / fmt
        proc = subprocess.run([ROTORLINK, "decode", str(run_log),
                               "--format", fmt, "-o", str(out)],
                              capture_output=True, text=True, timeout=120, check=False)
        assert proc.returncode == 0, proc.stderr
        assert (out / suffix).stat().st_size > 0
        assert str(out / suffix.split(".")[0]) in proc.stdout


def _start_mcap_log(path: Path) -> subprocess.Popen[str]:
    return subprocess.Popen([ROTORLINK, "log", "--sim", "stand", "-o", str(path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_chunks(proc: subprocess.Popen[str], path: Path, size: int) -> None:
    """Until the file holds `size` bytes (whole chunks are flushed every 0.25 s)."""
    while not path.exists() or path.stat().st_size < size:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)


def test_log_format_mcap_killed_by_sigkill_reads_up_to_its_last_chunk(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    proc = _start_mcap_log(path)
    _wait_for_chunks(proc, path, 200_000)
    proc.kill()
    proc.wait(timeout=60)
    topics: Counter[str] = Counter()
    with open(path, "rb") as f, pytest.raises(EndOfFile):
        for schema, channel, message in NonSeekingReader(f).iter_messages(
                log_time_order=False):
            assert schema is not None
            jsonschema.validate(json.loads(message.data), json.loads(schema.data))
            topics[channel.topic] += 1
    assert topics[TOPIC_PREFIX + "IMU"] > 500
    assert topics[TOPIC_PREFIX + "HELLO"] >= 1  # from the handshake on


def test_log_format_mcap_stopped_by_ctrl_c_is_complete(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    proc = _start_mcap_log(path)
    _wait_for_chunks(proc, path, 30_000)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "stopped by Ctrl-C" in out
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == sum(
            1 for _ in reader.iter_messages(log_time_order=False))


def test_log_format_mcap_refuses_append(tmp_path: Path) -> None:
    proc = subprocess.run([ROTORLINK, "log", "--sim", "stand", "-o", str(tmp_path / "a.mcap"),
                           "--append", "--duration", "1"], capture_output=True, text=True,
                          timeout=120, check=False)
    assert proc.returncode != 0
    assert "--append works with rotorlink logs only" in proc.stderr
    assert "Traceback" not in proc.stderr
