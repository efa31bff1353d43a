"""`--format mavlink`: decoded with pymavlink and checked against the
board's own telemetry, and consumed by a real MAVProxy."""

from __future__ import annotations

import itertools
import json
import math
import os
import shutil
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest
import rotorlink
from fwd_helpers import UdpListener, free_udp_port, start_cli, wait_until
from pymavlink.dialects.v20 import common as mavlink
from rotorlink import forward
from rotorlink.forward.dest import BURST_S, MAX_DATAGRAM

G = 9.80665


def parse_all(datagrams: list[bytes]) -> list[Any]:
    mav = mavlink.MAVLink(None)
    out: list[Any] = []
    for d in datagrams:
        assert len(d) <= MAX_DATAGRAM
        msgs = mav.parse_buffer(d) or []
        assert msgs and mav.buf_len() == 0, "whole MAVLink messages in each datagram"
        out.extend(msgs)
    return out


def test_mavlink_values_match_the_board(coaxial: Any) -> None:
    lis = UdpListener()
    names = ["IMU", "GPS", "OUTPUTS", "RANGE", "POWER", "RC_INPUT", "STATUS"]
    try:
        with rotorlink.connect(coaxial.url) as board:
            sub = board.subscribe(names, maxlen=100000)
            with forward.attach(board, [lis.addr], "mavlink", imu="SCALED_IMU") as fwd:
                time.sleep(3.0)
                sub.close()
            st = fwd.stats()  # closed: nothing more is sent
            samples = sub.drain()
        n = st.destinations[lis.addr]["datagrams"]
        wait_until(lambda: len(lis.received) >= n, f"{n} datagrams read")
    finally:
        lis.close()
    msgs = parse_all(lis.datagrams)
    assert st.destinations[lis.addr]["datagrams"] == len(lis.datagrams)
    assert len(msgs) == st.messages
    by: dict[str, list[Any]] = defaultdict(list)
    for m in msgs:
        by[m.get_type()].append(m)
        assert m.get_srcSystem() == 1
    # sequence numbers: none lost
    seqs = [m.get_seq() for m in msgs]
    gaps = [(i, a, b) for i, (a, b) in enumerate(itertools.pairwise(seqs)) if (b - a) & 0xFF != 1]
    assert not gaps, (gaps[:5], len(seqs))
    board_by: dict[str, list[Any]] = defaultdict(list)
    for s in samples:
        board_by[s.name].append(s)

    hb = by["HEARTBEAT"]  # a 1 Hz timer (and one at once) over 3 s of wall time
    assert 2 <= len(hb) <= 5
    assert all(h.type == mavlink.MAV_TYPE_COAXIAL for h in hb)
    assert all(not h.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED for h in hb)
    assert hb[-1].system_status == mavlink.MAV_STATE_STANDBY

    imu_by_ms: dict[int, list[Any]] = defaultdict(list)
    for s in board_by["IMU"]:
        imu_by_ms[s.t_board_us // 1000].append(s.msg)
    k_acc = rotorlink.protocol.message_spec("IMU").by_name["accel"].scale / G * 1000.0
    k_gyr = rotorlink.protocol.message_spec("IMU").by_name["gyro"].scale * 1000.0
    assert len(by["SCALED_IMU"]) > 100
    matched = 0
    for m in by["SCALED_IMU"]:
        cands = imu_by_ms.get(m.time_boot_ms, [])
        for b in cands:
            want = [round(v * k_acc) for v in b.accel] + [round(v * k_gyr) for v in b.gyro]
            if [m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro] == want:
                matched += 1
                break
    assert matched >= 0.95 * len(by["SCALED_IMU"])
    # at rest on the ground: about -1000 mG on z, attitude level
    assert -1030 < by["SCALED_IMU"][-1].zacc < -970
    att = by["ATTITUDE"][-1]
    truth = coaxial.truth()["attitude"]
    assert abs(att.roll - truth[0]) < 0.03 and abs(att.pitch - truth[1]) < 0.03
    assert len(by["ATTITUDE"]) == len(by["SCALED_IMU"])

    gps = {s.msg.itow_ms: s for s in board_by["GPS"]}
    assert len(by["GPS_RAW_INT"]) >= 1  # 10 Hz (of board time) once the receiver has its fix
    for m in by["GPS_RAW_INT"]:
        b = next(s.msg for s in gps.values() if s.t_board_us == m.time_usec)
        assert (m.lat, m.lon, m.alt, m.satellites_visible) == (b.lat, b.lon, b.hmsl, b.num_sv)
        assert m.fix_type == mavlink.GPS_FIX_TYPE_3D_FIX
        assert m.h_acc == b.h_acc and m.alt_ellipsoid == b.height
    gpi = by["GLOBAL_POSITION_INT"][-1]
    last_gps = board_by["GPS"][-1].msg
    assert (gpi.lat, gpi.lon) == (last_gps.lat, last_gps.lon)
    assert abs(gpi.relative_alt) < 10_000  # mm from the first fix's height

    outs = {s.t_board_us & 0xFFFFFFFF: s.msg for s in board_by["OUTPUTS"]}
    for m in by["SERVO_OUTPUT_RAW"]:
        b = outs[m.time_usec]
        assert [getattr(m, f"servo{i}_raw") for i in range(1, 9)] == list(b.pulse_us)
    assert by["SERVO_OUTPUT_RAW"][-1].servo1_raw == 1000
    assert by["SERVO_OUTPUT_RAW"][-1].servo3_raw == 1500

    rc = by["RC_CHANNELS"][-1]
    brc = board_by["RC_INPUT"][-1].msg
    assert rc.chancount == brc.field("count") == 16
    assert [getattr(rc, f"chan{i}_raw") for i in range(1, 17)] == list(brc.channels)

    ds = by["DISTANCE_SENSOR"]
    assert ds and all(d.orientation == mavlink.MAV_SENSOR_ROTATION_PITCH_270 for d in ds)
    rng = board_by["RANGE"][-1].msg
    if rng.status == 0:
        assert ds[-1].current_distance == round(rng.distance / 10)
    else:
        assert ds[-1].current_distance == ds[-1].max_distance + 1

    sys_status = by["SYS_STATUS"][-1]
    power = board_by["POWER"][-1].msg
    assert abs(sys_status.voltage_battery - power.voltage) <= 5
    status = board_by["STATUS"][-1].msg
    imu_bits = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    assert sys_status.onboard_control_sensors_present & imu_bits == imu_bits
    assert status.sensors_healthy & 1
    assert sys_status.onboard_control_sensors_health & imu_bits == imu_bits


def test_highres_imu_and_bench_values(stand: Any) -> None:
    lis = UdpListener()
    try:
        with rotorlink.connect(stand.url) as board:
            sub = board.subscribe(["IMU", "LOADCELL"], maxlen=100000)
            t0 = time.monotonic()
            with forward.attach(board, [f"{lis.addr},ATTITUDE=20"], "mavlink",
                                imu="HIGHRES_IMU") as fwd:
                time.sleep(2.0)
            span = time.monotonic() - t0
            samples = sub.drain()
        n = fwd.stats().destinations[lis.addr]["datagrams"]
        wait_until(lambda: len(lis.received) >= n, f"{n} datagrams read")
    finally:
        lis.close()
    msgs = parse_all(lis.datagrams)
    hi = [m for m in msgs if m.get_type() == "HIGHRES_IMU"]
    att = [m for m in msgs if m.get_type() == "ATTITUDE"]
    assert len(hi) > 100
    # limited to 20 Hz of host time for this destination
    assert 0 < len(att) <= 20 * (span + BURST_S) + 1 and len(att) < len(hi) / 5
    by_t = {s.t_board_us: s.msg for s in samples if s.name == "IMU"}
    for m in hi[-100:]:
        b = by_t[m.time_usec]
        acc = b.scaled("accel")
        assert isinstance(acc, tuple)
        ax, _ay, az = acc
        assert math.isclose(m.xacc, ax, abs_tol=1e-5) and math.isclose(m.zacc, az, abs_tol=1e-5)
    named = [m for m in msgs if m.get_type() == "NAMED_VALUE_FLOAT"]
    names = {m.name for m in named}
    assert {"thrust", "torque", "rpm0", "rpm1"} <= names
    cells = [s.msg for s in samples if s.name == "LOADCELL"]
    thrusts = {round(float(c.field("value")[0]), 3) for c in cells}
    assert all(round(m.value, 3) in thrusts for m in named if m.name == "thrust")


@pytest.mark.skipif(shutil.which("mavproxy.py", path=os.path.dirname(sys.executable)) is None,
                    reason="MAVProxy is not installed in the venv")
def test_mavproxy_sees_the_vehicle(coaxial: Any, tmp_path: Path) -> None:
    master = free_udp_port()
    out = UdpListener()
    mavproxy = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
    mp = subprocess.Popen(
        [mavproxy, f"--master=udpin:127.0.0.1:{master}", f"--out=udp:{out.addr}", "--daemon",
         "--non-interactive", f"--state-basedir={tmp_path}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True,
        cwd=tmp_path,
    )
    stats = tmp_path / "fwd.json"
    fwd = None
    try:
        time.sleep(2.0)
        fwd = start_cli(["forward", coaxial.url, "--format", "mavlink",
                         "--to", f"127.0.0.1:{master},SCALED_IMU=50,ATTITUDE=50",
                         "--duration", "6", "--stats-json", str(stats)])
        assert fwd.wait(timeout=40) == 0, fwd.communicate()[1]
        time.sleep(0.5)
    finally:
        if fwd is not None and fwd.poll() is None:
            fwd.kill()
        mp.terminate()
        try:
            log = mp.communicate(timeout=10)[0]
        except subprocess.TimeoutExpired:
            mp.kill()
            log = mp.communicate()[0]
        out.close()
    msgs = parse_all(out.datagrams)
    types = {m.get_type() for m in msgs if m.get_srcSystem() == 1}
    assert {"HEARTBEAT", "ATTITUDE", "SCALED_IMU", "GPS_RAW_INT", "SYS_STATUS"} <= types, log
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1]
    assert hb and hb[0].type == mavlink.MAV_TYPE_COAXIAL
    tlogs = list(tmp_path.rglob("*.tlog"))
    assert tlogs and max(p.stat().st_size for p in tlogs) > 10_000
    # MAVProxy talks back (its own HEARTBEATs, requests): dropped and counted
    st = json.loads(stats.read_text())
    assert st["inbound"]["datagrams"] > 0
    assert st["inbound"]["ignored"] == st["inbound"]["datagrams"]
    assert st["inbound"]["forwarded"] == 0


def test_pymavlink_udpin_reads_every_message_of_each_datagram(
        coaxial: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """A datagram carries a whole read's MAVLink messages (several when the
    board's streams coincide): pymavlink's own `udpin` connection, what
    ground stations and MAVProxy read with, gets every one of them, in
    sequence, none lost at a datagram's end."""
    from pymavlink import mavutil

    monkeypatch.setenv("MAVLINK20", "1")  # what MAVProxy sets: mavutil's MAVLink 2 dialect
    port = free_udp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common",
                                      source_system=255)
    got: list[Any] = []

    def drain() -> None:
        while (m := conn.recv_msg()) is not None:
            got.append(m)

    try:
        with rotorlink.connect(coaxial.url) as board, \
                forward.attach(board, [f"127.0.0.1:{port}"], "mavlink") as fwd:
            wait_until(lambda: (drain(), len(got) >= 3000)[1], "3000 messages through udpin")
        st = fwd.stats()  # closed: nothing more is sent
        sent = st.destinations[f"127.0.0.1:{port}"]
        wait_until(lambda: (drain(), len(got) >= st.messages)[1],
                   f"{st.messages} messages in {sent['datagrams']} datagrams")
    finally:
        conn.close()
    ours = [m for m in got if m.get_srcSystem() == 1]
    assert len(ours) == len(got) == st.messages
    assert sent["datagrams"] < st.messages  # several messages to a datagram, not one each
    seqs = [m.get_seq() for m in ours]
    assert all((b - a) & 0xFF == 1 for a, b in itertools.pairwise(seqs))
    assert {"HEARTBEAT", "SCALED_IMU", "ATTITUDE", "SYS_STATUS", "SERVO_OUTPUT_RAW"} <= \
        {m.get_type() for m in ours}
