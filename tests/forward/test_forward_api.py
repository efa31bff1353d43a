"""The library side other commands use: `--forward` arguments, `bind`."""

from __future__ import annotations

import argparse
import time
from typing import Any

import pytest
import rotorlink
from fwd_helpers import UdpListener, free_udp_port
from rotorlink import forward
from rotorlink.forward.dest import BURST_S
from rotorlink.protocol.codec import DecodeError, StreamDecoder


def test_forward_from_args(coaxial: Any) -> None:
    lis = UdpListener()
    parser = argparse.ArgumentParser()
    forward.add_forward_args(parser)
    try:
        with rotorlink.connect(coaxial.url) as board:
            args = parser.parse_args([])
            with forward.forward_from_args(board, args) as none:
                assert none is None
            args = parser.parse_args(["--forward", f"{lis.addr},IMU=200",
                                      "--forward-format", "raw"])
            t0 = time.monotonic()
            with forward.forward_from_args(board, args) as fwd:
                assert fwd is not None
                time.sleep(1.5)
            span = time.monotonic() - t0
            assert fwd.destinations[0].sock.fileno() == -1  # closed with the block
        time.sleep(0.1)
        dec = StreamDecoder()
        names = [ev.name for d in lis.datagrams for ev in dec.feed(d)
                 if not isinstance(ev, DecodeError)]
        # IMU=200 over `span` s of host time: at most 200 * (span + BURST_S) + 1
        assert 0 < names.count("IMU") <= 200 * (span + BURST_S) + 1
        assert names.count("STATUS") >= 1
    finally:
        lis.close()


def test_bind_only_where_told(coaxial: Any) -> None:
    lis_a, lis_b = UdpListener(), UdpListener()
    port = free_udp_port()
    try:
        with rotorlink.connect(coaxial.url) as board:
            with forward.attach(board, [lis_a.addr, lis_b.addr], "raw",
                                bind=("127.0.0.1", port)) as fwd:
                time.sleep(0.5)
                assert [d.local_address for d in fwd.destinations] == [("127.0.0.1", port)] * 2
            # without bind: each destination's own ephemeral port, connected to it
            with forward.attach(board, [lis_a.addr], "raw") as fwd:
                assert fwd.destinations[0].local_address[1] != port
                assert fwd.destinations[0].sock.getpeername() == ("127.0.0.1", lis_a.port)
        assert lis_a.received and {p for _, _, p in lis_a.received[:10]} == {("127.0.0.1", port)}
        assert lis_b.received and {p for _, _, p in lis_b.received[:10]} == {("127.0.0.1", port)}
    finally:
        lis_a.close()
        lis_b.close()


def test_library_bad_options() -> None:
    with pytest.raises(forward.BadDestination, match="no destination"):
        forward.Forwarder([], "raw")
    with pytest.raises(forward.BadDestination, match="format 'json'"):
        forward.Forwarder(["127.0.0.1:5000"], "json")
    with pytest.raises(forward.BadDestination, match="need a key"):
        forward.Forwarder(["127.0.0.1:5000"], "raw", allow_commands=True)
    with pytest.raises(forward.BadRateSpec, match="'ATTITUDE' is not a stream"):
        forward.Forwarder(["127.0.0.1:5000"], "raw", rates={"ATTITUDE": 5})
    with pytest.raises(forward.BadRateSpec, match="must be >= 0 Hz"):
        forward.Forwarder(["127.0.0.1:5000"], "mavlink", rates=["ATTITUDE=inf"])
    spec = forward.parse_destination("[::1]:14550,ATTITUDE=10", forward.streams_of("mavlink"))
    assert (spec.host, spec.port, dict(spec.rates)) == ("::1", 14550, {"ATTITUDE": 10.0})
    assert str(spec) == "[::1]:14550"
