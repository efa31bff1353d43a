"""The link endpoints: determinism, reconnecting clients, one TCP client
at a time, CAN over python-can, the scripted pilot's takeover."""

from __future__ import annotations

import hashlib
import socket
import subprocess
import sys
import time
import uuid

import can
import pytest
from rotorlink import sim
from rotorlink.protocol import CATALOGUE_HASH, PROTOCOL_VERSION, Encoder, StreamDecoder
from simlink import Link


def _record(tmp_path, seed: int, rig: str = "stand", seconds: float = 3.0) -> bytes:
    out = tmp_path / f"rec-{seed}-{uuid.uuid4().hex}.bin"
    argv = [sys.executable, "-m", "rotorlink.sim", "--no-build", "--rig", rig, "--seed", str(seed),
            "--speed", "max", "--duration", str(seconds), "--no-pty", "--record", str(out)]
    res = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("rotorlink-sim: pty=none tcp=socket://127.0.0.1:")
    return out.read_bytes()


def test_one_seed_gives_a_bit_identical_telemetry_stream(tmp_path):
    sim.lib.build()
    a = _record(tmp_path, 7)
    b = _record(tmp_path, 7)
    c = _record(tmp_path, 8)
    assert len(a) > 80_000  # 3 s of IMU at 1 kHz alone is 78 kB
    assert hashlib.sha256(a).hexdigest() == hashlib.sha256(b).hexdigest()
    assert a != c
    msgs = StreamDecoder().feed(a)
    assert all(hasattr(m, "name") for m in msgs)  # no decode errors in a clean run


def test_one_seed_is_identical_through_a_tcp_client(emulator_factory):
    streams = []
    for _ in range(2):
        emu = emulator_factory(rig="still", seed=9, extra_args=["--wait-client", "--no-pty"])
        s = socket.create_connection(emu.control and ("127.0.0.1", int(emu.url.rsplit(":", 1)[1])))
        data = bytearray()
        dec = StreamDecoder()
        done = False
        while not done:
            chunk = s.recv(65536)
            assert chunk
            for m in dec.feed(chunk):
                if getattr(m, "name", "") == "STATUS" and m.uptime_ms >= 2000:
                    done = True
            data += chunk
        s.close()
        end = data.index(b"\0", len(data) - 300 if len(data) > 300 else 0)
        streams.append(bytes(data[:end]))
        emu.stop()
    n = min(len(streams[0]), len(streams[1]))
    assert n > 50_000 and streams[0][:n] == streams[1][:n]


def test_a_client_reconnects_and_the_emulator_keeps_running(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=2)
    ln = link_factory(emu.url)
    first = ln.wait_for("STATUS")
    ln.close()
    time.sleep(0.3)
    assert emu.alive()
    ln2 = link_factory(emu.url)
    later = ln2.wait_for("STATUS", lambda m: m.uptime_ms > first.uptime_ms)
    assert later.reset_cause == 0  # the board did not restart
    assert ln2.hello().session_open == 1
    assert emu.stats()["tcp_connects"] == 2


def test_a_second_tcp_client_is_refused_while_the_first_is_connected(emulator_factory,
                                                                      link_factory):
    emu = emulator_factory(rig="still", seed=2)
    ln = link_factory(emu.url)
    ln.wait_for("STATUS")
    host, port = emu.url.removeprefix("socket://").rsplit(":", 1)
    s = socket.create_connection((host, int(port)))
    s.settimeout(5)
    assert s.recv(100) == b""  # closed at once
    s.close()
    assert emu.stats()["tcp_refused"] == 1
    ln.wait_for("STATUS")  # the first client is still served


def test_pty_client_reopens(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=2)
    assert emu.pty is not None
    ln = link_factory(emu.pty)
    assert ln.hello().session_open == 1
    ln.close()
    ln2 = link_factory(emu.pty)
    assert ln2.hello().session_open == 1


def _can_frames(data: bytes) -> list[bytes]:
    return [data[i:i + 8] for i in range(0, len(data), 8)]


def test_link_over_can_udp_multicast(emulator_factory):
    group = f"239.74.163.{10 + uuid.uuid4().int % 200}"
    emu = emulator_factory(rig="still", seed=3, extra_args=["--can", f"udp_multicast:{group}"])
    assert emu.can == {"interface": "udp_multicast", "channel": group}
    bus = can.Bus(interface="udp_multicast", channel=group, receive_own_messages=False)
    try:
        enc = Encoder()
        wire = b"\0" + enc.encode("HELLO_REQ", proto_version=PROTOCOL_VERSION,
                                  catalogue_hash=CATALOGUE_HASH)
        for chunk in _can_frames(wire):
            bus.send(can.Message(arbitration_id=0x7A0, data=chunk, is_extended_id=False))
        dec = StreamDecoder()
        deadline = time.monotonic() + 120  # a hang guard, not a deadline
        hello = None
        while time.monotonic() < deadline and hello is None:
            msg = bus.recv(timeout=0.2)
            if msg is None or msg.arbitration_id != 0x7A1:
                continue
            assert 1 <= msg.dlc <= 8
            for m in dec.feed(bytes(msg.data)):
                if getattr(m, "name", "") == "HELLO" and m.session_open == 1:
                    hello = m
        assert hello is not None and hello.catalogue_hash == CATALOGUE_HASH
    finally:
        bus.shutdown()


def test_scripted_pilot_takes_over(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=4)
    ln = link_factory(emu.url)
    ln.hello()
    ack = ln.command("CONFIG_RC", protocol=1, takeover_channel=4, takeover_threshold_us=1700,
                     passthrough=(0, 1, 2, 3, 0xFF, 0xFF, 0xFF, 0xFF))
    assert ack.name == "ACK", ack
    emu.pilot(channels=[1500, 1600, 1100, 1400], takeover=True)
    rc = ln.wait_for("RC_INPUT", lambda m: m.takeover == 1)
    assert abs(rc.channels[1] - 1600) <= 2 and abs(rc.channels[4] - 2000) <= 2
    st = ln.wait_for("STATUS", lambda m: m.flags & 4)
    assert st.output_source == 4  # PILOT
    emu.pilot(takeover=False)
    ln.wait_for("RC_INPUT", lambda m: m.takeover == 0)


def test_control_channel_rejects_bad_requests(emulator_factory):
    emu = emulator_factory(rig="still", seed=4)
    with pytest.raises(sim.SimError, match="unknown command"):
        emu.request("fly_to_the_moon")
    with pytest.raises(sim.SimError, match="unknown fault kind 'melt'"):
        emu.fault("melt")
    with pytest.raises(sim.SimError, match=r"corrupt\.rate: must be within 0\.\.1"):
        emu.fault("corrupt", rate=3)
    with pytest.raises(sim.SimError, match="pilot: channels"):
        emu.pilot(channels=[5000])
    assert emu.alive()


def test_link_over_pty_uses_pyserial_unchanged(emulator_factory):
    emu = emulator_factory(rig="still", seed=5)
    import serial

    port = serial.Serial(emu.pty, 921600, timeout=2)
    try:
        data = port.read(4000)
        assert len(data) == 4000
        msgs = [m for m in StreamDecoder().feed(data) if hasattr(m, "name")]
        assert len(msgs) > 50
    finally:
        port.close()
    assert Link  # the helper is importable for other suites


def test_reboot_to_bootloader_hands_the_link_to_the_rom(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=6)
    ln = link_factory(emu.url)
    ln.hello()
    ack = ln.command("REBOOT", mode=1, magic=0x544F4F42)  # BOOTLOADER, protocol.reboot_magic
    assert ack.name == "ACK", ack
    deadline = time.monotonic() + 120  # a hang guard, not a deadline
    while emu.truth()["mode"] != "bootloader":
        assert time.monotonic() < deadline
        time.sleep(0.01)
    ln.port.read(65536)
    ln.port.write(b"\x7f")  # AN3155 sync
    reply = b""
    while not reply and time.monotonic() < deadline:
        reply = ln.port.read(1)
    assert reply == b"\x79"  # ACK
    assert emu.stats()["bootloader_entries"] == 1 and emu.stats()["rom_bytes_in"] == 1


def test_fast_mode_paces_on_an_active_host(emulator_factory, link_factory):
    """At --speed max a host streaming SET_OUTPUTS stays within the pacing
    lead, so however slow the host, the board never sees link loss."""
    emu = emulator_factory(rig="still", seed=7, extra_args=["--pace-lead-ms", "20"])
    ln = link_factory(emu.url)
    ln.hello()
    for _ in range(20):
        ln.outputs([1000, 1000, 1500, 1500, 1500, 1500, 1500, 1500])
        ln.messages(0.005)
    assert ln.command("ARM", magic=0x214D5241).name == "ACK"
    for i in range(200):
        ln.outputs([1000, 1000, 1500, 1500, 1500, 1500, 1500, 1500])
        ln.messages(0.002 if i % 10 else 0.03)  # a host with hiccups of 30 ms wall
    st = ln.wait_for("STATUS")
    assert st.arm_state == 1 and st.failsafe_events == 0
    assert emu.stats()["pacing_stalls"] > 0


def test_imu_above_1khz_arrives_as_batches(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=8)
    ln = link_factory(emu.url)
    ln.hello()
    assert ln.command("CONFIG_IMU", odr_hz=2000).name == "ACK"
    b = ln.wait_for("IMU_BATCH", lambda m: m.dt_us == 500)
    z = b.accel[2::3]
    assert len(z) == 8 and all(abs(v * 9.80665 / 2048 + 9.80665) < 0.3 for v in z)


def test_link_over_can_virtual_in_process():
    """python-can's `virtual` bus joins buses of one process: the emulator
    runs in a thread of this test (the library is loaded once per process)."""
    import threading

    from rotorlink.sim.runner import Emulator, Options

    sim.lib.build()
    channel = f"rotorlink-test-{uuid.uuid4().hex[:8]}"
    emu = Emulator(Options(rig="still", speed=None, pty=False, can=f"virtual:{channel}",
                           duration_s=20.0, build=False))
    bus = can.Bus(interface="virtual", channel=channel)
    th = threading.Thread(target=emu.run, daemon=True)
    th.start()
    try:
        wire = b"\0" + Encoder().encode("HELLO_REQ", proto_version=PROTOCOL_VERSION,
                                        catalogue_hash=CATALOGUE_HASH)
        for chunk in _can_frames(wire):
            bus.send(can.Message(arbitration_id=0x7A0, data=chunk, is_extended_id=False))
        dec = StreamDecoder()
        hello = None
        deadline = time.monotonic() + 120  # a hang guard, not a deadline
        while hello is None and time.monotonic() < deadline:
            msg = bus.recv(timeout=0.2)
            if msg is None or msg.arbitration_id != 0x7A1:
                continue
            for m in dec.feed(bytes(msg.data)):
                if getattr(m, "name", "") == "HELLO" and m.session_open == 1:
                    hello = m
        assert hello is not None
    finally:
        emu.stop()
        th.join(timeout=10)
        emu.close()
        bus.shutdown()


def test_hello_reports_the_flashed_images_version(emulator_factory, link_factory, tmp_path):
    from rotorlink.sim.image import default_image, stamp

    good = tmp_path / "good.bin"
    good.write_bytes(stamp(default_image()[:0x400], (3, 4, 5), 0xC0FFEE))
    emu = emulator_factory(rig="still", seed=12, extra_args=["--image", str(good)])
    h = link_factory(emu.url).hello()
    assert (h.fw_major, h.fw_minor, h.fw_patch, h.build_id) == (3, 4, 5, 0xC0FFEE)
    assert h.image_state == 1  # VALID


def test_a_corrupt_image_is_reported_and_refuses_to_arm(emulator_factory, link_factory, tmp_path):
    from rotorlink.sim.image import default_image

    img = bytearray(default_image())
    img[0x250] ^= 0xFF  # a body byte: breaks the CRC
    bad = tmp_path / "bad.bin"
    bad.write_bytes(bytes(img))
    emu = emulator_factory(rig="still", seed=13, extra_args=["--image", str(bad)])
    ln = link_factory(emu.url)
    assert ln.hello().image_state == 0  # INVALID
    for _ in range(20):
        ln.outputs([1000, 1000, 1500, 1500, 1500, 1500, 1500, 1500])
        ln.messages(0.005)
    nack = ln.command("ARM", magic=0x214D5241)
    # REFUSED_SAFETY, reason IMAGE_INVALID
    assert nack.name == "NACK" and nack.error == 5 and nack.detail == 7


def test_scenario_scripts_the_pilot(emulator_factory, link_factory, tmp_path):
    sc = tmp_path / "pilot.toml"
    sc.write_text("[[pilot]]\nat_ms = 1000\nchannels = [1500, 1500, 1300, 1500]\n\n"
                  "[[pilot]]\nat_ms = 2000\ntakeover = true\n")
    # board time starts with the client (--wait-client): the early sample must not depend
    # on how long a loaded machine takes to connect (it did: the first one seen was 1.86 s)
    emu = emulator_factory(rig="still", seed=14,
                           extra_args=["--scenario", str(sc), "--wait-client"])
    ln = link_factory(emu.url)
    early = ln.wait_for("RC_INPUT", lambda m: m.signal == 1)
    assert early.t_us < 1_000_000 and abs(early.channels[2] - 1000) <= 2
    stick = ln.wait_for("RC_INPUT", lambda m: abs(m.channels[2] - 1300) <= 2)
    assert 1_000_000 <= stick.t_us < 1_100_000
    switch = ln.wait_for("RC_INPUT", lambda m: m.channels[4] > 1900)
    assert 2_000_000 <= switch.t_us < 2_100_000 and abs(switch.channels[2] - 1300) <= 2


def test_bad_pilot_steps_are_refused(tmp_path):
    from rotorlink.sim.errors import ScenarioError
    from rotorlink.sim.faults import load_scenario

    sc = tmp_path / "p.toml"
    sc.write_text("[[pilot]]\nat_ms = 5\nchannels = [3000]\n")
    with pytest.raises(ScenarioError, match=r"p\.toml:1: \[\[pilot\]\]: channels must be"):
        load_scenario(sc)
    sc.write_text("[[pilot]]\nat_ms = 5\nsticks = [1500]\n")
    with pytest.raises(ScenarioError, match=r"unknown key\(s\) sticks"):
        load_scenario(sc)
