"""decode_log beyond the vectors: large mixed captures, filters, scaling, tails."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest
from protocol_testutil import capture_events, event_json
from rotorlink.protocol import (
    MESSAGES,
    Encoder,
    LogWriter,
    StreamDecoder,
    UnexpectedFieldError,
    UnknownMessageError,
    decode_log,
)


def _mixed(n: int, seed: int) -> tuple[bytes, list[dict[str, object]]]:
    rnd = random.Random(seed)
    enc = Encoder()
    out, sent = [], []
    for i in range(n):
        r = rnd.random()
        if r < 0.7:
            f = {"t_us": i, "accel": (rnd.randint(-40, 40), 3, 2048), "gyro": (0, -1, 1),
                 "temp": rnd.randint(-300, 300)}
            out.append(enc.encode("IMU", **f))
            sent.append({"name": "IMU", **f})
        elif r < 0.8:
            text = bytes(rnd.randrange(256) for _ in range(rnd.randint(0, 200)))
            f = {"severity": 6, "text": text}
            out.append(enc.encode("TEXT", **f))
            sent.append({"name": "TEXT", **f})
        elif r < 0.9:
            f = {"t_us": i, "rpm": (1500.5, 0.0), "stale": 2}
            out.append(enc.encode("RPM", **f))
            sent.append({"name": "RPM", **f})
        else:
            # garbage, ended by a delimiter so that the next frame survives it
            out.append(bytes(rnd.randrange(256) for _ in range(rnd.randint(1, 400))) + b"\0")
    return b"".join(out), sent


def test_large_mixed_capture_matches_the_stream_decoder() -> None:
    data, sent = _mixed(40_000, 5)   # more than two blocks of every length group
    cap = decode_log(data)
    sent_imu = [s for s in sent if s["name"] == "IMU"]
    got = cap["IMU"]
    assert got["t_us"].tolist() == [s["t_us"] for s in sent_imu]
    assert [tuple(a) for a in got["accel"].tolist()] == [s["accel"] for s in sent_imu]
    d = StreamDecoder()
    events = d.feed(data)
    assert cap.counters == d.counters()
    assert capture_events(cap) == [event_json(e) for e in events]
    imu = cap["IMU"]
    assert len(imu) > 16384 * 1.5
    assert (np.diff(imu["offset"]) > 0).all()
    texts = cap.tails("TEXT")
    assert len(texts) == len(cap["TEXT"]) > 1000
    assert all(len(t) == n for t, n in zip(texts, cap["TEXT"]["text_len"], strict=True))


def test_values_and_scaling() -> None:
    enc = Encoder(first_seq=200)
    data = b"".join(enc.encode("IMU", t_us=1000 * i, accel=(2048, -2048, i), gyro=(164, 0, 0),
                               temp=-13248) for i in range(100))
    cap = decode_log(data)
    imu = cap["IMU"]
    assert imu["seq"].tolist() == [(200 + i) % 256 for i in range(100)]
    assert imu["t_us"].tolist() == [1000 * i for i in range(100)]
    assert imu["accel"].shape == (100, 3) and imu["accel"].dtype == np.dtype("<i2")
    acc = cap.scaled("IMU", "accel")
    assert np.allclose(acc[:, 0], 9.80665) and np.allclose(acc[:, 1], -9.80665)
    assert np.allclose(cap.scaled("IMU", "temp"), -75.0)
    assert cap.counters["seq_gaps"] == 0 and cap.counters["frames_ok"] == 100
    assert not cap.host_time and "t_host_ns" not in (imu.dtype.names or ())
    with pytest.raises(UnexpectedFieldError, match=r"IMU\.nope"):
        cap.scaled("IMU", "nope")


def test_filters_empty_and_pending() -> None:
    enc = Encoder()
    a = enc.encode("ACK", msg_id=0x21, seq=9)
    b = enc.encode("RANGE", t_us=5, distance=2500, quality=80, status=0)
    cap = decode_log(a + b + b[:7], messages=["RANGE"])
    assert cap.names() == ["RANGE"] and "ACK" not in cap
    assert cap.counters["frames_ok"] == 2       # counters cover every frame
    assert cap.pending_bytes == 7
    assert len(cap["ACK"]) == 0 and cap["ACK"].dtype.names is not None
    full = decode_log(a + b)
    ack = full["ACK"]
    assert (ack["seq"][0], ack["msg_id_"][0], ack["seq_"][0]) == (0, 0x21, 9)
    empty = decode_log(b"")
    assert len(empty) == 0 and len(empty.errors) == 0
    assert empty.counters == dict.fromkeys(empty.counters, 0)
    with pytest.raises(UnknownMessageError):
        decode_log(b"", messages=["NOPE"])
    with pytest.raises(UnknownMessageError):
        empty["NOPE"]
    with pytest.raises(UnexpectedFieldError, match="no bytes tail"):
        full.tails("ACK")


def test_every_message_in_one_capture() -> None:
    rnd = random.Random(11)
    enc = Encoder()
    data = b""
    for spec in MESSAGES.values():
        fields: dict[str, object] = {}
        for f in spec.fields:
            if f.is_tail:
                fields[f.name] = b"tail"
            elif f.is_array:
                fields[f.name] = [1.25 if f.is_float else int(f.hi)] * f.count
            else:
                fields[f.name] = -2.5 if f.is_float else rnd.choice([int(f.lo), int(f.hi)])
        data += enc.encode(spec.name, **fields)
    cap = decode_log(data)
    assert cap.names() == list(MESSAGES)
    d = StreamDecoder()
    assert capture_events(cap) == [event_json(e) for e in d.feed(data)]


def test_readme_three_lines(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The README's 'decode a capture in three lines', run for real on a real log."""
    monkeypatch.chdir(tmp_path)
    enc = Encoder()
    with LogWriter("flight.rlog") as w:
        for i in range(50):
            w.write(enc.encode("IMU", t_us=1000 * i, accel=(0, 0, 2048), gyro=(0, 0, 0), temp=0))

    from rotorlink.protocol import decode_log as decode_log_
    cap = decode_log_("flight.rlog")
    accel = cap.scaled("IMU", "accel")

    assert accel.shape == (50, 3) and np.allclose(accel[:, 2], 9.80665)
    assert cap["IMU"]["t_us"][-1] == 49_000 and (np.diff(cap["IMU"]["t_host_ns"]) >= 0).all()
