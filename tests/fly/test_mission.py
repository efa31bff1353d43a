"""The reference mission, the geodesy behind it and the mission validator."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
from rotorlink.fly.errors import MissionError
from rotorlink.fly.geo import LocalFrame, direct, home_from, inverse
from rotorlink.fly.mission import load_mission

from tests.fly.conftest import REFERENCE

WP2 = (31.2169775, 121.547)
WP3 = (31.2171015, 121.549)
WP4 = (31.2160763, 121.549)


def test_home_puts_waypoint_2_at_77_9_m_on_316_degrees() -> None:
    m = load_mission(REFERENCE)
    g = inverse(m.home_lat, m.home_lon, *WP2)
    assert g.distance_m == pytest.approx(77.9, abs=0.005)
    assert g.azimuth1_deg == pytest.approx(316.0, abs=0.001)
    h = home_from(*WP2, 77.9, 316.0)
    assert h == pytest.approx((m.home_lat, m.home_lon), abs=1e-9)


def test_waypoints_3_and_4_against_the_paper() -> None:
    """REFERENCES.md gives WP3 125.4 m at 84 deg and WP4 115.6 m at 188 deg.
    With the paper's coordinates (longitudes to 0.001 deg, about 95 m) and the
    home fixed by WP2, neither holds from home nor from the previous waypoint:
    the mission flies the coordinates, and these are the true figures."""
    m = load_mission(REFERENCE)
    h = (m.home_lat, m.home_lon)
    g3, g4 = inverse(*h, *WP3), inverse(*h, *WP4)
    assert (round(g3.distance_m, 1), round(g3.azimuth1_deg, 1)) == (153.3, 62.9)
    assert (round(g4.distance_m, 1), round(g4.azimuth1_deg, 1)) == (143.3, 107.8)
    g23, g34 = inverse(*WP2, *WP3), inverse(*WP3, *WP4)
    assert (round(g23.distance_m, 1), round(g23.azimuth1_deg, 1)) == (191.1, 85.9)
    assert (round(g34.distance_m, 1), round(g34.azimuth1_deg, 1)) == (113.7, 180.0)
    for g in (g3, g4, g23, g34):
        assert abs(g.distance_m - 125.4) > 10 and abs(g.distance_m - 115.6) > 1.5


def test_vincenty_round_trip_and_local_frame() -> None:
    lat, lon = direct(*WP2, 84.0, 125.4)
    g = inverse(*WP2, lat, lon)
    assert g.distance_m == pytest.approx(125.4, abs=1e-6)
    assert g.azimuth1_deg == pytest.approx(84.0, abs=1e-7)
    f = LocalFrame(*WP2)
    n, e, _ = f.to_ned(lat, lon)
    assert math.hypot(n, e) == pytest.approx(125.4, abs=0.01)
    assert math.degrees(math.atan2(e, n)) == pytest.approx(84.0, abs=0.01)
    assert f.to_geodetic(n, e)[:2] == pytest.approx((lat, lon), abs=1e-10)


def test_reference_mission_legs() -> None:
    m = load_mission(REFERENCE)
    assert [leg.command for leg in m.legs] == ["NAV_TAKEOFF", "NAV_WAYPOINT", "NAV_WAYPOINT",
                                                "NAV_WAYPOINT", "NAV_RETURN_TO_LAUNCH", "NAV_LAND"]
    assert [-leg.down for leg in m.legs[:4]] == [10.0, 30.0, 20.0, 10.0]
    wp2 = m.legs[1]
    assert math.hypot(wp2.north, wp2.east) == pytest.approx(77.9, abs=0.02)
    assert math.degrees(math.atan2(wp2.east, wp2.north)) % 360 == pytest.approx(316.0, abs=0.02)


GOOD_HEAD = ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t31.216472090\t121.547567902\t12\t1\n"
             "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t10\t1\n")


@pytest.mark.parametrize(("body", "message"), [
    ("2\t0\t3\t183\t0\t0\t0\t0\t0\t0\t0\t1\n", ":4: unsupported command 183"),
    ("2\t0\t3\t16\t0\t0\t0\t31.2169775\t121.547\t30\t1\n", ":4: malformed line: 11 fields"),
    ("2\t0\t3\t16\t0\t0\t0\t0\tnorth\t121.547\t30\t1\n", ":4: malformed line: field 9 'north'"),
    ("3\t0\t3\t20\t0\t0\t0\t0\t0\t0\t0\t1\n", ":4: sequence number 3, expected 2"),
    ("2\t0\t6\t16\t0\t0\t0\t0\t31.2169775\t121.547\t30\t1\n",
     ":4: NAV_WAYPOINT: unsupported frame 6"),
    ("2\t0\t3\t16\t0\t0\t0\t0\t31.2169775\t121.547\t300\t1\n", ":4: NAV_WAYPOINT: height 300 m"),
    ("2\t0\t3\t16\t0\t0\t0\t0\t32.2169775\t121.547\t30\t1\n", "m from home (more than 2000 m)"),
    ("2\t0\t3\t16\t-1\t0\t0\t0\t31.2169775\t121.547\t30\t1\n", "negative hold time"),
    ("2\t0\t3\t16\t0\t0\t0\t0\t31.2169775\t121.547\t30\t1\n", ":4: the mission must end with"),
])
def test_bad_missions_name_the_line(tmp_path: Path, body: str, message: str) -> None:
    p = tmp_path / "bad.waypoints"
    p.write_text(GOOD_HEAD + body)
    with pytest.raises(MissionError) as ei:
        load_mission(p)
    assert str(p) in str(ei.value)
    assert message in str(ei.value)


def test_bad_header_and_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "v100.waypoints"
    p.write_text("QGC WPL 100\n")
    with pytest.raises(MissionError, match=r":1: not a QGC WPL 110 mission"):
        load_mission(p)
    with pytest.raises(MissionError, match="cannot read mission"):
        load_mission(tmp_path / "nope.waypoints")
    p2 = tmp_path / "notakeoff.waypoints"
    p2.write_text(GOOD_HEAD.split("1\t0\t3\t22")[0] + "1\t0\t3\t20\t0\t0\t0\t0\t0\t0\t0\t1\n")
    with pytest.raises(MissionError, match=r":3: NAV_RETURN_TO_LAUNCH before NAV_TAKEOFF"):
        load_mission(p2)


def test_cli_reports_the_bad_line_before_touching_a_board(tmp_path: Path) -> None:
    p = tmp_path / "bad.waypoints"
    p.write_text(GOOD_HEAD + "2\t0\t3\t183\t0\t0\t0\t0\t0\t0\t0\t1\n")
    exe = str(Path(sys.executable).with_name("rotorlink"))
    r = subprocess.run([exe, "fly", "socket://127.0.0.1:9", str(p)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert r.stderr.strip() == (f"rotorlink: error: {p}:4: unsupported command 183 (supported: "
                                "16 NAV_WAYPOINT, 20 NAV_RETURN_TO_LAUNCH, 21 NAV_LAND, "
                                "22 NAV_TAKEOFF)")
