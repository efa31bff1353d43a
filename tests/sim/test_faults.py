"""Every fault's effect on the board, seen through the public protocol
(STATUS health bits and counters, failsafe, resets) and the truth."""

from __future__ import annotations

import time

import pytest
from simlink import ARM_MAGIC, Link

IMU, GPS, RANGE, LOADCELL, RC = 1 << 0, 1 << 1, 1 << 2, 1 << 4, 1 << 6
DISARMED = [1000, 1000, 1500, 1500, 1500, 1500, 1500, 1500]


def _status(ln: Link, pred=lambda m: True, timeout: float = 10.0):
    return ln.wait_for("STATUS", pred, timeout)


def _arm(ln: Link) -> None:
    ln.hello()
    for _ in range(20):
        ln.outputs(DISARMED)
        ln.messages(0.005)
    ack = ln.command("ARM", magic=ARM_MAGIC)
    assert ack.name == "ACK", ack


def _later(emu, ms: float):
    """A STATUS predicate: uptime at least `ms` past now."""
    t = emu.board_time() / 1000 + ms
    return lambda m: m.uptime_ms >= t


def test_link_drop_trips_the_failsafe_and_disarms(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=11)
    ln = link_factory(emu.url)
    _arm(ln)
    emu.fault("link_drop", duration_ms=600)
    t0 = emu.board_time()
    while emu.board_time() < t0 + 600_000:  # the host keeps streaming; nothing arrives
        ln.outputs(DISARMED)
        ln.messages(0.005)
    st = _status(ln, lambda m: m.uptime_ms * 1000 > t0 + 650_000)
    assert st.arm_state == 0 and st.failsafe_events >= 1
    assert emu.stats()["link_dropped"] > 0


@pytest.mark.parametrize("mode", ["bitflip", "insert", "delete", "burst"])
def test_host_to_board_corruption_is_counted(emulator_factory, link_factory, mode):
    emu = emulator_factory(rig="still", seed=12)
    ln = link_factory(emu.url)
    ln.hello()
    emu.fault("corrupt", mode=mode, rate=0.05, dir="rx", burst_len=6)
    for _ in range(200):
        ln.outputs(DISARMED)
        ln.messages(0.002)
    emu.clear_faults()
    st = _status(ln, _later(emu, 50))
    assert st.crc_errors + st.decode_errors > 0
    assert st.frames_ok > 0  # the framing resynchronised between the damaged frames
    assert emu.stats()["link_corrupted"] > 0


def test_board_to_host_bitflips_reach_the_host_decoder(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=13, faults=["corrupt:mode=bitflip,rate=0.002,dir=tx"])
    ln = link_factory(emu.url)
    msgs = ln.messages(1.0)
    assert len(ln.errors) > 0 and len(msgs) > 100


def test_baud_mismatch_garbles_the_link(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=14, faults=["baud_mismatch:ratio=1.12"])
    ln = link_factory(emu.url)
    msgs = ln.messages(0.5)
    assert len(ln.errors) > 10 and not any(m.name == "IMU" for m in msgs)
    emu.clear_faults()
    ln.messages(0.2)
    ln.errors.clear()
    assert ln.hello().session_open == 1


def test_latency_delays_the_host_frames_in_board_time(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=15, faults=["latency:ms=80"])
    ln = link_factory(emu.url)
    ln.hello()
    t_sent = emu.board_time()
    ln.send("TIMESYNC_REQ", host_time_ns=123)
    ts = ln.wait_for("TIMESYNC", lambda m: m.host_time_ns == 123)
    # the request reached the firmware at least 80 ms (board time) after it was sent
    assert ts.board_time_us >= t_sent + 80_000


def test_imu_stuck_and_absent_clear_the_health_bit(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=16)
    ln = link_factory(emu.url)
    assert _status(ln, lambda m: m.sensors_healthy & IMU).sensors_present & IMU
    emu.fault("imu_stuck")
    st = _status(ln, lambda m: not m.sensors_healthy & IMU)
    emu.clear_faults()
    st = _status(ln, lambda m: m.sensors_healthy & IMU)
    emu.fault("imu_absent")
    st = _status(ln, lambda m: not m.sensors_healthy & IMU)
    assert st.imu_errors > 0
    emu.clear_faults()
    _status(ln, lambda m: m.sensors_healthy & IMU)


def test_imu_fault_while_armed_triggers_the_failsafe(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=17)
    ln = link_factory(emu.url)
    _arm(ln)
    emu.fault("imu_absent")
    for _ in range(100):
        ln.outputs(DISARMED)
        ln.messages(0.005)
    st = _status(ln, _later(emu, 10))
    assert st.arm_state == 0 and not st.sensors_healthy & IMU


def test_gps_loss_and_glitch(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=18)
    ln = link_factory(emu.url)
    fix = ln.wait_for("GPS", lambda m: m.fix_type == 3)
    _status(ln, lambda m: m.sensors_healthy & GPS)
    emu.fault("gps_glitch", north_m=200.0, duration_ms=500)
    jumped = ln.wait_for("GPS", lambda m: (m.lat - fix.lat) * 1e-7 * 111319.5 > 150)
    assert jumped.fix_type == 3
    emu.fault("gps_glitch", north_m=0.0, bad_checksum=1, duration_ms=500)
    st = _status(ln, lambda m: m.gps_errors > 0)
    emu.fault("gps_loss")
    st = _status(ln, lambda m: not m.sensors_healthy & GPS)
    assert st.sensors_present & GPS


def test_sonar_no_echo(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=19)
    ln = link_factory(emu.url)
    assert ln.wait_for("RANGE").status == 0
    emu.fault("sonar_no_echo")
    r = ln.wait_for("RANGE", lambda m: m.status != 0)
    assert r.status == 2  # NO_ECHO


@pytest.mark.parametrize("mode", ["not_ready", "frozen"])
def test_hx711_stuck(emulator_factory, link_factory, mode):
    emu = emulator_factory(rig="stand", seed=20)
    ln = link_factory(emu.url)
    _status(ln, lambda m: m.sensors_healthy & LOADCELL)
    emu.fault("hx711_stuck", channel=0, mode=mode)
    st = _status(ln, lambda m: not m.sensors_healthy & LOADCELL)
    assert st.sensors_present & LOADCELL


def test_esc_failure_spins_the_rotor_down(emulator_factory, link_factory):
    emu = emulator_factory(rig="stand", seed=21)
    ln = link_factory(emu.url)
    _arm(ln)
    for _ in range(150):
        ln.outputs([1500, 1000, 1500, 1500, 1500, 1500, 1500, 1500])
        ln.messages(0.005)
    spinning = emu.truth()["rotors"][0]["omega"]
    assert spinning > 150
    emu.fault("esc_failure", rotor=0)
    for _ in range(150):
        ln.outputs([1500, 1000, 1500, 1500, 1500, 1500, 1500, 1500])
        ln.messages(0.005)
    r = emu.truth()["rotors"][0]
    assert r["failed"] and r["throttle"] == 0.5 and r["omega"] < 0.05 * spinning
    rpm = ln.wait_for("RPM", lambda m: m.rpm[0] < 0.1 * spinning * 60 / 6.283)
    assert rpm.rpm[0] >= 0


def test_hung_loop_is_reset_by_the_watchdog(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=22)
    ln = link_factory(emu.url)
    _status(ln, lambda m: m.flags & 8)  # watchdog armed
    emu.fault("loop_hang")
    hello = ln.wait_for("HELLO")
    assert hello.reset_cause == 1  # WATCHDOG
    assert _status(ln).reset_cause == 1
    s = emu.stats()
    assert s["watchdog_resets"] == 1 and s["boots"] == 2


def test_brownout_resets_the_board(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=23)
    ln = link_factory(emu.url)
    _status(ln)
    emu.fault("brownout")
    hello = ln.wait_for("HELLO")
    assert hello.reset_cause == 3  # BROWNOUT
    assert emu.truth()["boots"] == 2


def test_rc_loss(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=24)
    ln = link_factory(emu.url)
    ln.wait_for("RC_INPUT", lambda m: m.signal == 1)
    emu.fault("rc_loss", mode="failsafe")
    assert ln.wait_for("RC_INPUT", lambda m: m.signal != 1).signal == 3
    emu.fault("rc_loss", mode="silent")
    assert ln.wait_for("RC_INPUT", lambda m: m.signal == 0).signal == 0


def test_scenario_file_schedules_faults_by_board_time(emulator_factory, link_factory, tmp_path):
    sc = tmp_path / "s.toml"
    sc.write_text('[[fault]]\nat_ms = 1500\nduration_ms = 1000\nkind = "sonar_no_echo"\n')
    # --wait-client: board time starts when the link client connects; at speed max
    # with nobody connected the board runs seconds ahead (250 ms engine calls) and
    # a late client would miss the fault at 1.5 s (seen: 2.5-4.5 s before its first byte)
    emu = emulator_factory(rig="still", seed=25,
                           extra_args=["--scenario", str(sc), "--wait-client"])
    ln = link_factory(emu.url)
    ranges = []
    deadline = time.monotonic() + 120  # a hang guard, not a deadline
    while time.monotonic() < deadline:
        ranges += [m for m in ln.poll() if m.name == "RANGE"]
        if ranges and ranges[-1].t_us > 3_000_000:
            break
    bad = [m.t_us for m in ranges if m.status == 2]
    seen = (len(ranges), ranges[-1].t_us if ranges else None, emu.board_time())
    assert bad and min(bad) >= 1_500_000 and max(bad) <= 2_600_000, seen
    assert any(m.status == 0 and m.t_us > 2_600_000 for m in ranges), seen
