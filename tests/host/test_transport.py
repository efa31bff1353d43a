"""Transports by URL, over real ptys, sockets, UDP and python-can buses."""

from __future__ import annotations

import os
import socket
import threading
import time

import pytest
from rotorlink.errors import (
    BadUrl,
    LinkLost,
    NoSuchPort,
    NotASerialPort,
    PortBusy,
    PortPermissionDenied,
    TransportClosed,
    UnknownScheme,
)
from rotorlink.transport import (
    CanTransport,
    SerialTransport,
    Transport,
    UdpTransport,
    open_transport,
    transport_class,
)

PAYLOAD = bytes(range(1, 256)) + b"\x00"  # every byte value, ends with a delimiter


def read_exactly(t: Transport, n: int, timeout: float = 2.0) -> bytes:
    out = b""
    deadline = time.monotonic() + timeout
    while len(out) < n and time.monotonic() < deadline:
        out += t.read()
    return out


@pytest.mark.parametrize(
    ("url", "cls"),
    [
        ("/dev/ttyUSB0", SerialTransport),
        ("COM3", SerialTransport),
        ("socket://127.0.0.1:5760", SerialTransport),
        ("loop://", SerialTransport),
        ("rfc2217://10.0.0.1:2217", SerialTransport),
        ("spy://loop://", SerialTransport),
        ("udp://127.0.0.1:14650", UdpTransport),
        ("can://virtual/bus0", CanTransport),
        ("CAN://udp_multicast/239.74.163.2", CanTransport),
    ],
)
def test_registry_picks_transport_by_scheme(url: str, cls: type[Transport]) -> None:
    assert transport_class(url) is cls


def test_unknown_scheme_names_the_known_ones() -> None:
    with pytest.raises(UnknownScheme) as err:
        open_transport("bluetooth://00:11:22")
    text = str(err.value)
    assert "'bluetooth'" in text
    for known in ("udp://", "can://", "socket://", "loop://"):
        assert known in text


def test_loop_round_trip_all_byte_values() -> None:
    with open_transport("loop://") as t:
        t.write(PAYLOAD)
        assert read_exactly(t, len(PAYLOAD)) == PAYLOAD
        assert t.bytes_in == t.bytes_out == len(PAYLOAD)


def test_pty_round_trip_both_ways() -> None:
    master, slave = os.openpty()
    try:
        with open_transport(os.ttyname(slave)) as t:
            t.write(PAYLOAD)
            got = b""
            while len(got) < len(PAYLOAD):
                got += os.read(master, 4096)
            assert got == PAYLOAD
            os.write(master, PAYLOAD)
            assert read_exactly(t, len(PAYLOAD)) == PAYLOAD
    finally:
        os.close(master)
        os.close(slave)


def test_pty_peer_vanishing_is_link_lost() -> None:
    master, slave = os.openpty()
    t = open_transport(os.ttyname(slave))
    os.close(master)
    os.close(slave)
    with pytest.raises(LinkLost, match="link lost while reading"):
        for _ in range(20):
            t.read()
    t.close()
    with pytest.raises(TransportClosed):
        t.read()


def test_second_open_of_a_pty_is_busy() -> None:
    master, slave = os.openpty()
    try:
        with open_transport(os.ttyname(slave)), pytest.raises(PortBusy, match="in use"):
            open_transport(os.ttyname(slave))
    finally:
        os.close(master)
        os.close(slave)


def test_socket_round_trip_and_peer_close() -> None:
    srv = socket.create_server(("127.0.0.1", 0))
    port = srv.getsockname()[1]
    t = open_transport(f"socket://127.0.0.1:{port}")
    conn, _ = srv.accept()
    try:
        t.write(PAYLOAD)
        got = b""
        while len(got) < len(PAYLOAD):
            got += conn.recv(4096)
        assert got == PAYLOAD
        conn.sendall(PAYLOAD)
        assert read_exactly(t, len(PAYLOAD)) == PAYLOAD
        conn.close()
        with pytest.raises(LinkLost, match="socket disconnected"):
            for _ in range(20):
                t.read()
    finally:
        t.close()
        srv.close()


def test_no_such_device() -> None:
    with pytest.raises(NoSuchPort, match=r"no such port: /dev/ttyNOPE.*serial ports present"):
        open_transport("/dev/ttyNOPE")


def test_not_a_serial_port(tmp_path: object) -> None:
    with pytest.raises(NotASerialPort, match="/etc/hostname exists but is not a serial port"):
        open_transport("/etc/hostname")


def test_socket_connection_refused() -> None:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(NoSuchPort, match=f"nothing listens at socket://127.0.0.1:{port}"):
        open_transport(f"socket://127.0.0.1:{port}")


@pytest.mark.parametrize(
    ("url", "match"),
    [
        ("udp://127.0.0.1", "needs a host and a port"),
        ("udp://127.0.0.1:notaport", "bad port"),
        ("can://virtual", "can://INTERFACE/CHANNEL"),
        ("can://nosuchiface/x", "cannot use interface 'nosuchiface'"),
        ("can://virtual/x?role=pilot", "role must be host or board"),
    ],
)
def test_bad_urls(url: str, match: str) -> None:
    with pytest.raises(BadUrl, match=match):
        open_transport(url)


def test_udp_write_is_one_datagram_and_replies_come_back() -> None:
    srv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    srv.bind(("127.0.0.1", 0))
    srv.settimeout(2.0)
    port = srv.getsockname()[1]
    with open_transport(f"udp://127.0.0.1:{port}") as t:
        frames = [b"\x05abc\x00", b"\x07defgh\x00\x03xy\x00"]
        for f in frames:
            t.write(f)
        got = [srv.recvfrom(65535) for _ in frames]
        assert [d for d, _ in got] == frames
        peer = got[0][1]
        srv.sendto(PAYLOAD, peer)
        srv.sendto(b"\x02z\x00", peer)
        assert read_exactly(t, len(PAYLOAD) + 3) == PAYLOAD + b"\x02z\x00"
    srv.close()


def test_udp_nobody_listening_is_link_lost() -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with open_transport(f"udp://127.0.0.1:{port}") as t:
        t.write(b"\x01x\x00")
        with pytest.raises(LinkLost, match="refused"):
            for _ in range(20):
                t.read()


def can_pair(url: str) -> tuple[Transport, Transport]:
    host = open_transport(url)
    sep = "&" if "?" in url else "?"
    board = open_transport(url + sep + "role=board")
    return host, board


@pytest.mark.parametrize(
    "url",
    ["can://virtual/rl-test-transport", "can://udp_multicast/239.74.163.2?port=43191"],
)
def test_can_segments_stream_into_classic_frames(url: str) -> None:
    import can

    host, board = can_pair(url)
    interface, _, rest = url[len("can://"):].partition("/")
    channel, _, query = rest.partition("?")
    kwargs: dict[str, object] = {"interface": interface, "channel": channel}
    if interface == "udp_multicast":
        kwargs.update(port=int(query.split("=")[1]), fd=False)
    spy = can.Bus(**kwargs)  # type: ignore[arg-type]
    try:
        time.sleep(0.05)
        host.write(PAYLOAD)
        assert read_exactly(board, len(PAYLOAD)) == PAYLOAD
        frames = []
        deadline = time.monotonic() + 120  # a hang guard, not a deadline
        while sum(len(f.data) for f in frames) < len(PAYLOAD) and time.monotonic() < deadline:
            m = spy.recv(0.1)
            if m is not None:
                frames.append(m)
        assert {f.arbitration_id for f in frames} == {0x7A0}
        assert all(not f.is_extended_id and 1 <= len(f.data) <= 8 for f in frames)
        assert len(frames) == -(-len(PAYLOAD) // 8)
        assert b"".join(bytes(f.data) for f in frames) == PAYLOAD
        board.write(b"\x09reply\x00")
        assert read_exactly(host, 7) == b"\x09reply\x00"
    finally:
        spy.shutdown()
        host.close()
        board.close()


def test_can_ignores_other_ids() -> None:
    import can

    host, board = can_pair("can://virtual/rl-test-ids")
    other = can.Bus(interface="virtual", channel="rl-test-ids")
    try:
        other.send(can.Message(arbitration_id=0x123, data=b"noise", is_extended_id=False))
        other.send(can.Message(arbitration_id=0x7A1, data=b"ext", is_extended_id=True))
        board.write(b"\x04ok\x00")
        assert read_exactly(host, 4) == b"\x04ok\x00"
        assert host.read() == b""
    finally:
        other.shutdown()
        host.close()
        board.close()


def test_write_is_thread_safe_on_a_stream() -> None:
    master, slave = os.openpty()
    got = bytearray()
    total = 201 * 8 * 20

    def drain() -> None:
        while len(got) < total:
            got.extend(os.read(master, 65536))

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        with open_transport(os.ttyname(slave)) as t:
            chunks = [bytes([i]) * 200 + b"\x00" for i in range(1, 9)]

            def writer(c: bytes) -> None:
                for _ in range(20):
                    t.write(c)

            threads = [threading.Thread(target=writer, args=(c,)) for c in chunks]
            for th in threads:
                th.start()
            for th in threads:
                th.join()
            reader.join(timeout=5.0)
        frames = bytes(got).split(b"\x00")[:-1]
        assert len(frames) == 160
        assert all(len(set(f)) == 1 and len(f) == 200 for f in frames)
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.parametrize(
    ("text", "cls", "match"),
    [
        ("could not open port 'COM3': FileNotFoundError(2, 'The system cannot find the file "
         "specified.', None, 2)", NoSuchPort, "no such port: COM3"),
        ("could not open port 'COM3': PermissionError(13, 'Access is denied.', None, 5)",
         PortPermissionDenied, "permission denied opening COM3"),
    ],
)
def test_windows_open_errors_as_pyserial_words_them(
    text: str, cls: type[Exception], match: str
) -> None:
    """pyserial on Windows raises SerialException with the WinError only in
    its text (no errno): the same exceptions must come out."""
    import serial
    from rotorlink.transport.serialport import _open_error

    err = _open_error("COM3", True, serial.SerialException(text))
    assert isinstance(err, cls)
    assert match in str(err)
