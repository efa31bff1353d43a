"""The live Foxglove feed, spoken to by a plain WebSocket client (the
`websockets` library), the way Foxglove on a second PC would: advertisements,
subscribe, binary message data whose JSON matches the board's messages.

The client offers both names of the protocol, as the Foxglove app does: the
Foxglove SDK's server (0.30) accepts only `foxglove.sdk.v1`, which is
`foxglove.websocket.v1` under its new name (same ops, same binary layout);
a client that offers only the old name is refused with HTTP 400 by the SDK."""

from __future__ import annotations

import json
import struct
import sys
import time
from pathlib import Path

import pytest
from rotorlink.export import ExportError
from rotorlink.export.foxglove_live import FoxgloveFeed, parse_address
from rotorlink.export.mcapfile import TOPIC_PREFIX
from rotorlink.export.schema import MessageStream
from rotorlink.protocol import decode_log
from rotorlink.protocol.log import LogReader
from websockets.sync.client import connect

SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
ROTORLINK = str(Path(sys.executable).with_name("rotorlink"))


def _advertised(ws: object) -> dict[str, dict[str, object]]:
    """Read the server's opening text messages until the advertisement."""
    channels: dict[str, dict[str, object]] = {}
    while not channels:
        op = json.loads(ws.recv(timeout=30))  # type: ignore[attr-defined]
        if op["op"] == "advertise":
            channels = {c["topic"]: c for c in op["channels"]}
    return channels


def test_parse_address_defaults_to_loopback() -> None:
    assert parse_address("foxglove://:9000") == ("127.0.0.1", 9000)
    assert parse_address("foxglove://0.0.0.0:8765") == ("0.0.0.0", 8765)
    assert parse_address("foxglove://") == ("127.0.0.1", 8765)
    with pytest.raises(ExportError, match="port must be a number"):
        parse_address("foxglove://host:abc")


def test_a_websocket_client_gets_the_channels_and_the_values(tmp_path: Path) -> None:
    import subprocess
    rlog = tmp_path / "run.rlog"
    proc = subprocess.run([ROTORLINK, "log", "--sim", "stand", "-o", str(rlog), "--duration", "1"],
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    capture = decode_log(rlog)
    records = list(LogReader(rlog))
    with FoxgloveFeed(port=0) as feed, connect(f"ws://127.0.0.1:{feed.port}",
                                                subprotocols=SUBPROTOCOLS) as ws:
        assert ws.subprotocol == "foxglove.sdk.v1"
        channels = _advertised(ws)
        imu = channels[TOPIC_PREFIX + "IMU"]
        assert imu["encoding"] == "json" and imu["schemaEncoding"] == "jsonschema"
        assert "unit: m/s^2" in imu["schema"]
        ws.send(json.dumps({"op": "subscribe",
                            "subscriptions": [{"id": 7, "channelId": imu["id"]}]}))
        # the server takes the subscription asynchronously; it says when it holds
        while feed.subscriptions.get(TOPIC_PREFIX + "IMU", 0) < 1:
            time.sleep(0.01)
        for r in records:
            feed.feed(r.data, r.t_ns)
        imu_records = _imu_records(records)
        expect = [r.obj for r in imu_records]
        got_objs: list[dict[str, object]] = []
        stamps: list[int] = []
        while len(got_objs) < len(expect):
            frame = ws.recv(timeout=60)  # a silent server fails here, it is never slow
            if isinstance(frame, str):
                continue
            assert frame[0] == 0x01  # message data
            sub_id, t_ns = struct.unpack_from("<IQ", frame, 1)
            assert sub_id == 7
            got_objs.append(json.loads(frame[13:]))
            stamps.append(t_ns)
    assert len(expect) == len(capture["IMU"])
    assert got_objs == expect
    # each message stamped with its board time on the host clock (ns since the epoch)
    assert stamps == [r.publish_ns for r in imu_records]
    assert stamps[0] > 1_600_000_000 * 10**9


def _imu_records(records: list) -> list:
    stream = MessageStream()
    return [r for rec in records for r in stream.feed(rec.data, rec.t_ns) if r.name == "IMU"]


def test_forward_to_foxglove_serves_the_boards_values(tmp_path: Path) -> None:
    """`rotorlink forward --to foxglove://...` beside a raw UDP destination: every IMU
    message a WebSocket client receives equals, field by field, the frame the same
    forwarder sent as raw UDP (decoded here by the protocol library)."""
    import signal
    import socket
    import subprocess
    import threading

    from rotorlink.protocol import StreamDecoder

    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    udp.settimeout(0.5)
    raw_imu: dict[int, tuple[list[float], list[float]]] = {}
    stop = threading.Event()

    def listen() -> None:
        dec = StreamDecoder()
        while not stop.is_set():
            try:
                data = udp.recv(65536)
            except TimeoutError:
                continue
            for m in dec.feed(data):
                if getattr(m, "name", "") == "IMU":
                    raw_imu[m.field("t_us")] = (list(m.scaled("accel")), list(m.scaled("gyro")))

    thread = threading.Thread(target=listen, daemon=True)
    thread.start()
    proc = subprocess.Popen([ROTORLINK, "forward", "--sim", "stand", "--to",
                             "foxglove://127.0.0.1:0", "--to",
                             f"127.0.0.1:{udp.getsockname()[1]}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stderr is not None
        url = ""
        while not url:
            line = proc.stderr.readline()
            assert line, f"forward ended: {proc.communicate()}"
            if "serving Foxglove on " in line:
                url = line.split("serving Foxglove on ", 1)[1].split()[0]
        assert url.startswith("ws://127.0.0.1:")
        got: list[dict[str, object]] = []
        with connect(url, subprotocols=SUBPROTOCOLS) as ws:
            imu = _advertised(ws)[TOPIC_PREFIX + "IMU"]
            ws.send(json.dumps({"op": "subscribe",
                                "subscriptions": [{"id": 1, "channelId": imu["id"]}]}))
            while len(got) < 300:
                frame = ws.recv(timeout=60)  # a silent feed fails here
                if isinstance(frame, bytes) and frame[0] == 0x01:
                    got.append(json.loads(frame[13:]))
        time.sleep(0.5)  # the last UDP datagrams in flight on loopback
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)
        stop.set()
        thread.join()
        udp.close()
    matched = 0
    for obj in got:
        ref = raw_imu.get(int(obj["t_board_us"]) & 0xFFFFFFFF)  # type: ignore[call-overload]
        if ref is None:
            continue
        matched += 1
        assert (obj["accel"], obj["gyro"]) == ref
    assert matched >= 250, (matched, len(got), len(raw_imu))
