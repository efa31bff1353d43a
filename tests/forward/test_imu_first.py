"""IMU first: a read that holds IMU samples and other messages leaves as two
datagrams per destination, the IMU's messages (SCALED_IMU, ATTITUDE) first,
then the rest's; a read of one kind stays one datagram. Sequence numbers run
on in packing order without a gap. A real TCP link plays the board; the
Board's own batch tap tells how the link was read, so the expectation holds
whatever the kernel hands over in one read."""

from __future__ import annotations

import socket
from typing import Any

from fwd_helpers import UdpListener, wait_until
from pymavlink.dialects.v20 import common as mavlink
from rotorlink.board import Board
from rotorlink.forward import Forwarder
from rotorlink.protocol import Encoder
from rotorlink.protocol.catalogue import message_spec
from rotorlink.transport import open_transport

MAVLINK_OF = {"IMU": ["SCALED_IMU", "ATTITUDE"], "STATUS": ["SYS_STATUS"],
              "GPS": ["GPS_RAW_INT", "GLOBAL_POSITION_INT"], "RANGE": ["DISTANCE_SENSOR"]}


def _zeros(name: str) -> dict[str, Any]:
    spec = message_spec(name)
    return {f.name: (0,) * f.count if f.is_array else (b"" if f.is_tail else 0)
            for f in spec.fields}


def test_imu_leaves_first_in_its_own_datagram() -> None:
    enc = Encoder()
    frames = {name: enc.encode(name, **_zeros(name)) for name in ("STATUS", "GPS", "RANGE")}
    imu = _zeros("IMU") | {"accel": (0, 0, -2048), "temp": 300}
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    listener = UdpListener()
    board = Board(open_transport(f"socket://127.0.0.1:{srv.getsockname()[1]}"),
                  handshake=False, link_timeout=600.0)
    conn, _ = srv.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    reads: list[list[str]] = []
    board.add_batch_tap(lambda batch: reads.append([m.name for m in batch.messages]))
    fwd = Forwarder([listener.addr], "mavlink")
    try:
        conn.sendall(b"\x00")
        fwd.attach(board)
        writes = [("STATUS", "GPS", "IMU", "RANGE"), ("IMU",), ("GPS", "IMU"), ("RANGE",)]
        sent = 0
        for k, names in enumerate(writes):
            conn.sendall(b"".join(enc.encode("IMU", **(imu | {"t_us": 1000 * (k + 1)}))
                                  if n == "IMU" else frames[n] for n in names))
            sent += len(names)
            wait_until(lambda s=sent: fwd.frames >= s, f"{sent} frames forwarded")
        wait_until(lambda: sum(1 for _, d, _ in listener.received if d[7] != 0) >= 5,
                   "the telemetry datagrams")
    finally:
        fwd.close()
        board.close(disarm=False)
        conn.close()
        srv.close()
        listener.close()
    parser = mavlink.MAVLink(None)
    datagrams = []
    for _, data, _ in listener.received:
        msgs = parser.parse_buffer(data) or []
        datagrams.append([(m.get_type(), m.get_seq()) for m in msgs])
    # the HEARTBEAT goes alone, from the forwarder's timer
    telemetry = [d for d in datagrams if d[0][0] != "HEARTBEAT"]
    expected = []
    for names in (r for r in reads if r):
        first = [t for n in names if n == "IMU" for t in MAVLINK_OF[n]]
        rest = [t for n in names if n != "IMU" for t in MAVLINK_OF[n]]
        expected += [part for part in (first, rest) if part]
    assert [[t for t, _ in d] for d in telemetry] == expected
    assert sum(len(r) for r in reads) == sent
    # the write with a STATUS, a GPS and a RANGE around the IMU was (at least) two datagrams
    assert len(expected) >= len(writes) + 2
    seqs = [s for d in datagrams for _, s in d]
    assert sorted(seqs) == list(range(seqs[0], seqs[0] + len(seqs)))
    in_order = [s for d in telemetry for _, s in d]
    assert in_order == sorted(in_order)
