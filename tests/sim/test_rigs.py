"""The rigs' physics as the board reports it over the public protocol."""

from __future__ import annotations

import itertools
import math
import statistics

from simlink import ARM_MAGIC, Link

G = 9.80665
ACCEL_SCALE = 9.80665 / 2048
GYRO_SCALE = math.pi / 180 / 16.4
STAND_KT = 2.26e-5  # rotor.upper.k_T default
LC_SCALE = 42000.0  # loadcell.thrust.scale default, counts per N


def test_still_board_imu_reads_one_g_over_the_pty(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=3)
    assert emu.pty and emu.pty.startswith("/dev/pts/")
    ln: Link = link_factory(emu.pty)
    imu = [m for m in ln.messages(1.5) if m.name == "IMU"]
    assert len(imu) > 200
    norms = [math.sqrt(sum((a * ACCEL_SCALE) ** 2 for a in m.accel)) for m in imu]
    assert abs(statistics.fmean(norms) - G) < 0.15
    z = statistics.fmean(m.accel[2] * ACCEL_SCALE for m in imu)
    assert abs(z + G) < 0.15  # FRD: z down, the specific force points up
    for axis in range(3):
        rate = statistics.fmean(m.gyro[axis] * GYRO_SCALE for m in imu)
        assert abs(rate) < 0.01  # bias <= noise.gyro_bias 0.003 rad/s
    ts = [m.t_us for m in imu]
    steps = [b - a for a, b in itertools.pairwise(ts) if b > a]
    assert statistics.median(steps) == 1000  # 1 kHz data-ready


def test_still_board_gps_and_sonar_are_the_site(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=4)
    ln = link_factory(emu.url)
    msgs = ln.messages(2.0)
    gps = [m for m in msgs if m.name == "GPS" and m.fix_type == 3]
    rng = [m for m in msgs if m.name == "RANGE"]
    assert gps and rng
    lat = statistics.fmean(m.lat * 1e-7 for m in gps)
    lon = statistics.fmean(m.lon * 1e-7 for m in gps)
    # site.lat/lon defaults; noise.gps_h 0.8 m rms ~ 7e-6 deg
    assert abs(lat - 31.2164742) < 5e-5 and abs(lon - 121.5475685) < 5e-5
    assert all(m.h_acc > 0 for m in gps)
    assert all(abs(m.distance * 1e-3 - 1.20) < 0.03 and m.status == 0 for m in rng)


def _arm_stand(ln: Link) -> None:
    ln.hello()
    assert ln.command("CONFIG_LOADCELL", channel=0, scale=1.0 / LC_SCALE).name == "ACK"
    assert ln.command("TARE", mask=1, samples=16).name == "ACK"
    for _ in range(40):
        ln.outputs([1000, 1000, 1500, 1500, 1500, 1500, 1500, 1500])
        ln.messages(0.005)
    ack = ln.command("ARM", magic=ARM_MAGIC)
    assert ack.name == "ACK", ack


def test_stand_thrust_on_load_cell_matches_the_model(emulator_factory, link_factory):
    emu = emulator_factory(rig="stand", seed=5)
    ln = link_factory(emu.url)
    _arm_stand(ln)
    cells = []
    rpms = []
    for _ in range(400):  # ~2 s of streaming at 1600 us throttle on rotor 0
        ln.outputs([1600, 1000, 1500, 1500, 1500, 1500, 1500, 1500])
        for m in ln.messages(0.005):
            if m.name == "LOADCELL" and m.status & 1:
                cells.append(m)
            if m.name == "RPM":
                rpms.append(m)
    truth = emu.truth()
    rotor = truth["rotors"][0]
    assert rotor["throttle"] == 0.6
    # T = k_T Omega^2 (no pitch change: servo at neutral)
    assert abs(rotor["thrust"] - STAND_KT * rotor["omega"] ** 2) < 1e-9
    late = cells[-20:]
    assert len(late) == 20
    measured = statistics.fmean(m.value[0] for m in late)
    # within 4 sigma of the mean of 20 noisy samples (40 counts rms), plus drift
    assert abs(measured - rotor["thrust"]) < 4 * 40 / LC_SCALE / math.sqrt(20) + 0.002
    assert measured > 1.0
    rpm = statistics.fmean(m.rpm[0] for m in rpms[-10:])
    assert abs(rpm - rotor["rpm"]) / rotor["rpm"] < 0.02


def test_coaxial_sits_takes_off_and_lands(emulator_factory, link_factory):
    emu = emulator_factory(rig="coaxial", seed=6)
    ln = link_factory(emu.url)
    ln.hello()
    for _ in range(40):
        ln.outputs([1000, 1000, 1500, 1500, 1500, 1500, 1500, 1500])
        ln.messages(0.005)
    t = emu.truth()
    assert t["on_ground"] and abs(t["position"][2]) < 1e-9
    assert abs(t["specific_force"][2] + G) < 1e-6
    assert ln.command("ARM", magic=ARM_MAGIC).name == "ACK"
    # hover needs ~0.57/0.60 throttle; 0.75 on both climbs
    for _ in range(150):
        ln.outputs([1750, 1750, 1500, 1500, 1500, 1500, 1500, 1500])
        ln.messages(0.005)
    t = emu.truth()
    assert not t["on_ground"]
    assert t["position"][2] < -0.05 and t["velocity"][2] < 0  # climbing (NED: up is -z)
    # yaw torque: gamma1 Omega1^2 + gamma2 Omega2^2 with the default spins
    r0, r1 = t["rotors"]
    assert r0["torque"] > 0 > r1["torque"]
    # Newton: level, no cyclic, the specific force is (thrust + drag) / m along body z
    mass, drag = 0.302, 0.1
    expected = (-(r0["thrust"] + r1["thrust"]) - drag * t["velocity"][2]) / mass
    assert abs(t["specific_force"][2] - expected) < 0.05 * abs(expected)
    assert max(abs(a) for a in t["attitude"][:2]) < 1e-6
    # cut the motors: it falls and lands
    for _ in range(400):
        ln.outputs([1000, 1000, 1500, 1500, 1500, 1500, 1500, 1500])
        ln.messages(0.005)
        if emu.truth()["on_ground"]:
            break
    assert emu.truth()["on_ground"]


def test_stand_battery_sags_under_load(emulator_factory, link_factory):
    emu = emulator_factory(rig="stand", seed=8)
    ln = link_factory(emu.url)
    idle = ln.wait_for("POWER", lambda m: m.voltage > 0)  # before arming: a quiet host
    _arm_stand(ln)                                         # would reach the failsafe
    power = []
    for _ in range(300):
        ln.outputs([1900, 1900, 1500, 1500, 1500, 1500, 1500, 1500])
        power += [m for m in ln.messages(0.005) if m.name == "POWER"]
    t = emu.truth()
    loaded = power[-1]
    # V = V_oc - I R (battery.r_internal 0.05 ohm); the ADC sees it through the divider
    assert loaded.current * 0.01 > idle.current * 0.01 + 5.0
    assert loaded.voltage < idle.voltage - 200  # mV
    assert t["rotors"][0]["throttle"] == 0.9
    assert abs(loaded.voltage * 1e-3 - t["battery_v"]) < 0.1  # steady: 1.5 s at tau 50 ms
    assert abs(loaded.current * 0.01 - t["current_a"]) < 0.5


def test_ppm_receiver(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=9, params={"rc": {"protocol": "ppm"}})
    ln = link_factory(emu.url)
    ln.hello()
    ack = ln.command("CONFIG_RC", protocol=2, takeover_channel=0xFF, takeover_threshold_us=1700,
                     passthrough=(0xFF,) * 8)
    assert ack.name == "ACK", ack
    emu.pilot(channels=[1100, 1200, 1300, 1400, 1500, 1600, 1700, 1800])
    rc = ln.wait_for("RC_INPUT", lambda m: m.protocol == 2 and m.signal == 1
                     and abs(m.channels[7] - 1800) <= 2)
    assert rc.to_dict()["count"] == 8
    assert all(abs(rc.channels[i] - (1100 + 100 * i)) <= 2 for i in range(8))


def test_calibration_mass_on_the_stand(emulator_factory, link_factory):
    emu = emulator_factory(rig="stand", seed=10)
    ln = link_factory(emu.url)
    ln.hello()
    assert ln.command("CONFIG_LOADCELL", channel=0, scale=1.0 / LC_SCALE).name == "ACK"
    assert ln.command("TARE", mask=1, samples=16).name == "ACK"
    ln.wait_for("LOADCELL", lambda m: m.status & 0x10)  # tared
    emu.load(thrust_n=0.5 * G)
    t = emu.board_time()
    vals = []
    while len(vals) < 20:
        m = ln.wait_for("LOADCELL", lambda m: m.t_us > t and m.status & 1)
        vals.append(m.value[0])
    assert abs(statistics.fmean(vals) - 0.5 * G) < 0.01
    assert emu.truth()["loadcell"][0] == 0.5 * G
    emu.load()


def test_nmea_only_receiver_feeds_the_fallback(emulator_factory, link_factory):
    emu = emulator_factory(rig="still", seed=11, params={"gps": {"baud": 115200, "nmea_only": 1}})
    ln = link_factory(emu.url)
    gps = ln.wait_for("GPS", lambda m: m.source == 1, timeout=20)  # NMEA
    assert abs(gps.lat * 1e-7 - 31.2164742) < 5e-5 and abs(gps.lon * 1e-7 - 121.5475685) < 5e-5
    assert emu.stats()["gps_pvt_sent"] == 0 and emu.stats()["gps_nmea_sent"] > 0
