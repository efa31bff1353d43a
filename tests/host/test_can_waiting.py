"""CAN transports say how much waits unread (python-can's virtual bus: frames
in its queue; udp_multicast: bytes in the socket), so a Board's deadlines
stop counting while a reply may be among them, as on serial and TCP."""

from __future__ import annotations

import os
import time

import can
from rotorlink.transport import open_transport


def _send(bus: can.BusABC, n: int) -> None:
    for _ in range(n):
        bus.send(can.Message(arbitration_id=0x7A1, data=b"\x01\x02\x00", is_extended_id=False))


def test_virtual_bus_counts_queued_frames() -> None:
    name = f"waiting-{os.getpid()}"
    t = open_transport(f"can://virtual/{name}")
    peer = can.Bus(interface="virtual", channel=name)
    try:
        assert t.in_waiting() == 0
        _send(peer, 5)
        assert t.in_waiting() == 5
        t.reset_input()
        assert t.in_waiting() == 0
    finally:
        t.close()
        peer.shutdown()


def test_udp_multicast_counts_unread_bytes() -> None:
    group = f"239.74.{os.getpid() % 200 + 20}.{os.getpid() // 200 % 250 + 2}"
    t = open_transport(f"can://udp_multicast/{group}")
    peer = can.Bus(interface="udp_multicast", channel=group, fd=False)
    try:
        _send(peer, 3)
        while t.in_waiting() == 0:  # multicast loopback delivery is asynchronous
            time.sleep(0.01)
        assert t.in_waiting() > 0
        t.reset_input()
        assert t.in_waiting() == 0
    finally:
        t.close()
        peer.shutdown()
