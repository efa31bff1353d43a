"""Missions in the QGC WPL 110 text format (what Mission Planner and
QGroundControl save), read with pymavlink's `mavwp.MAVWPLoader` after a
line-by-line validation that names the offending line.

A line is `seq current frame command p1 p2 p3 p4 lat lon alt autocontinue`,
tab separated. Line 1 of the items (seq 0) is home, in absolute altitude
(frame 0, MAV_FRAME_GLOBAL). Supported commands (MAVLink common.xml):

| id | command | meaning here |
|---|---|---|
| 16 | MAV_CMD_NAV_WAYPOINT | fly to lat/lon/alt; p1 = hold time s (0: DEFAULT_HOLD_S) |
| 22 | MAV_CMD_NAV_TAKEOFF | climb over home to alt |
| 20 | MAV_CMD_NAV_RETURN_TO_LAUNCH | fly back over home at the current height |
| 21 | MAV_CMD_NAV_LAND | land at lat/lon (0, 0: where it is) |

Frames: 3 (GLOBAL_RELATIVE_ALT: altitude above home, what the reference
mission uses) and 0 (GLOBAL: above mean sea level, home's frame). Anything
else is refused with its line number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from pymavlink import mavwp

from rotorlink.fly.errors import MissionError
from rotorlink.fly.geo import LocalFrame

NAV_WAYPOINT = 16
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
COMMANDS = {
    NAV_WAYPOINT: "NAV_WAYPOINT",
    NAV_RETURN_TO_LAUNCH: "NAV_RETURN_TO_LAUNCH",
    NAV_LAND: "NAV_LAND",
    NAV_TAKEOFF: "NAV_TAKEOFF",
}
FRAME_GLOBAL = 0
FRAME_GLOBAL_RELATIVE_ALT = 3
DEFAULT_HOLD_S = 5.0
"""Seconds a waypoint with hold 0 is held once reached (the settling window)."""
MAX_RANGE_M = 2000.0
"""Waypoints farther than this from home are refused (a typo, not a mission)."""
MAX_ALT_M = 120.0


@dataclass(frozen=True)
class Leg:
    """One mission item in the home frame (NED metres; down = -height above home)."""

    line: int
    seq: int
    command: str
    north: float
    east: float
    down: float
    hold_s: float


@dataclass(frozen=True)
class Mission:
    path: str
    home_lat: float
    home_lon: float
    home_alt: float
    legs: tuple[Leg, ...]

    @property
    def frame(self) -> LocalFrame:
        return LocalFrame(self.home_lat, self.home_lon, self.home_alt)


def _fail(path: str, line: int, msg: str) -> MissionError:
    return MissionError(f"{path}:{line}: {msg}")


def _check_lines(path: str, text: str) -> list[tuple[int, list[str]]]:
    lines = text.splitlines()
    if not lines or lines[0].strip() != "QGC WPL 110":
        first = lines[0].strip() if lines else ""
        raise _fail(path, 1, f"not a QGC WPL 110 mission (first line {first!r})")
    items: list[tuple[int, list[str]]] = []
    for no, raw in enumerate(lines[1:], start=2):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        f = s.split()
        if len(f) != 12:
            raise _fail(path, no, f"malformed line: {len(f)} fields, a QGC WPL 110 item has 12")
        for i in (0, 1, 2, 3, 11):
            try:
                int(f[i])
            except ValueError:
                raise _fail(path, no, f"malformed line: field {i + 1} {f[i]!r} is not an integer"
                            ) from None
        for i in range(4, 11):
            try:
                v = float(f[i])
            except ValueError:
                raise _fail(path, no, f"malformed line: field {i + 1} {f[i]!r} is not a number"
                            ) from None
            if not math.isfinite(v):
                raise _fail(path, no, f"malformed line: field {i + 1} is {f[i]}")
        seq = int(f[0])
        if seq != len(items):
            raise _fail(path, no, f"sequence number {seq}, expected {len(items)}")
        items.append((no, f))
    if not items:
        raise _fail(path, 1, "the mission has no items (not even home)")
    return items


def load_mission(path: str | Path) -> Mission:
    """Read and validate a QGC WPL 110 mission file."""
    p = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionError(f"{p}: cannot read mission: {exc}") from exc
    items = _check_lines(p, text)
    loader = mavwp.MAVWPLoader()
    try:
        loader.load(p)
    except Exception as exc:  # pymavlink raises MAVWPError and ValueError
        raise MissionError(f"{p}: pymavlink could not read the mission: {exc}") from exc
    if loader.count() != len(items):
        raise MissionError(f"{p}: pymavlink read {loader.count()} items, the file has "
                           f"{len(items)}")
    home_line, _ = items[0]
    home = loader.wp(0)
    if home.frame != FRAME_GLOBAL:
        raise _fail(p, home_line, f"home (seq 0) must be in frame 0 (GLOBAL), not {home.frame}")
    if not (-90 < home.x < 90 and -180 <= home.y <= 180) or (home.x == 0 and home.y == 0):
        raise _fail(p, home_line, f"home position {home.x}, {home.y} is not a place")
    frame = LocalFrame(home.x, home.y, home.z)
    legs: list[Leg] = []
    takeoff_seen = False
    for (line, _), i in zip(items[1:], range(1, loader.count()), strict=True):
        w = loader.wp(i)
        if w.command not in COMMANDS:
            raise _fail(p, line, f"unsupported command {w.command} (supported: " + ", ".join(
                f"{k} {v}" for k, v in sorted(COMMANDS.items())) + ")")
        name = COMMANDS[w.command]
        if w.frame not in (FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT):
            raise _fail(p, line, f"{name}: unsupported frame {w.frame} (0 GLOBAL or 3 "
                        "GLOBAL_RELATIVE_ALT)")
        height = w.z - home.z if w.frame == FRAME_GLOBAL else w.z
        if w.command in (NAV_WAYPOINT, NAV_TAKEOFF) and not 1.0 <= height <= MAX_ALT_M:
            raise _fail(p, line, f"{name}: height {height:g} m above home outside 1..{MAX_ALT_M:g}")
        if w.command == NAV_TAKEOFF:
            if legs:
                raise _fail(p, line, "NAV_TAKEOFF must be the first item after home")
            takeoff_seen = True
            n = e = 0.0
        elif w.command == NAV_WAYPOINT or (w.command == NAV_LAND and (w.x, w.y) != (0, 0)):
            if not takeoff_seen:
                raise _fail(p, line, f"{name} before NAV_TAKEOFF")
            n, e, _ = frame.to_ned(w.x, w.y)
            if math.hypot(n, e) > MAX_RANGE_M:
                raise _fail(p, line, f"{name}: {math.hypot(n, e):.0f} m from home (more than "
                            f"{MAX_RANGE_M:g} m)")
        else:
            if not takeoff_seen:
                raise _fail(p, line, f"{name} before NAV_TAKEOFF")
            n = e = math.nan  # RTL: home; LAND at 0,0: where it is
            if w.command == NAV_RETURN_TO_LAUNCH:
                n = e = 0.0
        if w.command == NAV_WAYPOINT and w.param1 < 0:
            raise _fail(p, line, f"NAV_WAYPOINT: negative hold time {w.param1:g} s")
        hold = (w.param1 if w.param1 > 0 else DEFAULT_HOLD_S) if w.command == NAV_WAYPOINT \
            else 0.0
        down = -height if w.command in (NAV_WAYPOINT, NAV_TAKEOFF) else math.nan
        legs.append(Leg(line, i, name, n, e, down, hold))
        if w.command == NAV_LAND and i != loader.count() - 1:
            raise _fail(p, items[i + 1][0], "items after NAV_LAND are never flown")
    if not takeoff_seen:
        raise MissionError(f"{p}: no NAV_TAKEOFF item: the mission cannot start")
    if legs[-1].command not in ("NAV_LAND", "NAV_RETURN_TO_LAUNCH"):
        raise _fail(p, legs[-1].line, "the mission must end with NAV_RETURN_TO_LAUNCH or "
                    "NAV_LAND")
    return Mission(p, home.x, home.y, home.z, tuple(legs))
