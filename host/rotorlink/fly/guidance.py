"""Mission guidance: turns the mission's legs into a moving reference in
board time (takeoff, waypoints with hold, return to launch, land), and says
when each phase is done. Deterministic: it sees only the estimate and board
time."""

from __future__ import annotations

import math
from dataclasses import dataclass

from rotorlink.fly.control import Reference, wrap_pi
from rotorlink.fly.estimator import State
from rotorlink.fly.mission import Leg, Mission


@dataclass
class GuidanceConfig:
    cruise_mps: float = 4.0
    climb_mps: float = 1.5
    sink_mps: float = 1.0
    land_fast_mps: float = 1.0
    land_slow_mps: float = 0.4
    land_slow_below_m: float = 2.5
    accept_h_m: float = 1.0
    accept_v_m: float = 0.5
    yaw_rate_dps: float = 45.0
    face_leg_min_m: float = 5.0
    spool_s: float = 2.0
    spool_to: float = 0.5
    rtl_hold_s: float = 2.0
    touchdown_s: float = 0.6
    leg_margin_s: float = 40.0


@dataclass
class Phase:
    name: str
    """spool | takeoff | waypoint | hold | rtl | land | done"""
    leg: int
    """index into mission.legs (-1 while spooling)"""


class Guidance:
    def __init__(self, mission: Mission, cfg: GuidanceConfig | None = None) -> None:
        self.m = mission
        self.cfg = cfg or GuidanceConfig()
        self.phase = Phase("spool", -1)
        self.t_phase = 0
        self.ref_n = self.ref_e = self.ref_d = 0.0
        self.speed = 0.0
        self.yaw = 0.0
        self.target: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.t_arrived: int | None = None
        self.t_touch: int | None = None
        self.deadline = 0
        self.events: list[tuple[int, str, str]] = []

    def start(self, t_us: int, s: State) -> None:
        self.t_phase = t_us
        self.yaw = s.yaw
        self.ref_n, self.ref_e, self.ref_d = s.north, s.east, 0.0

    def _event(self, t: int, kind: str, text: str) -> None:
        self.events.append((t, kind, text))

    def _begin_leg(self, t: int, i: int, s: State) -> None:
        legs = self.m.legs
        if i >= len(legs):
            self.phase = Phase("done", i)
            return
        leg = legs[i]
        self.t_arrived = None
        self.t_phase = t
        if leg.command == "NAV_LAND":
            if not math.isnan(leg.north):
                self.target = (leg.north, leg.east, self.ref_d)
                self.phase = Phase("waypoint", i)
            else:
                self.phase = Phase("land", i)
        elif leg.command == "NAV_RETURN_TO_LAUNCH":
            self.target = (0.0, 0.0, self.ref_d)
            self.phase = Phase("rtl", i)
        elif leg.command == "NAV_TAKEOFF":
            self.target = (self.ref_n, self.ref_e, leg.down)
            self.phase = Phase("takeoff", i)
        else:
            self.target = (leg.north, leg.east, leg.down)
            self.phase = Phase("waypoint", i)
        dn, de = self.target[0] - self.ref_n, self.target[1] - self.ref_e
        horiz = math.hypot(dn, de)
        vert = abs(self.target[2] - self.ref_d)
        c = self.cfg
        self.deadline = t + int(1e6 * (horiz / c.cruise_mps + vert / c.sink_mps
                                       + c.leg_margin_s))
        self._event(t, "leg", f"leg {leg.seq} ({leg.command}, line {leg.line}): "
                    f"{self.phase.name} to N {self.target[0]:.1f} E {self.target[1]:.1f} "
                    f"h {-self.target[2]:.1f} m")
        self.speed = 0.0

    def _advance(self, dt: float) -> tuple[float, float, float]:
        """Move the reference towards the target; returns its velocity."""
        c = self.cfg
        tn, te, td = self.target
        dn, de, dd = tn - self.ref_n, te - self.ref_e, td - self.ref_d
        dist = math.sqrt(dn * dn + de * de + dd * dd)
        if dist < 1e-6:
            self.speed = 0.0
            return 0.0, 0.0, 0.0
        ux, uy, uz = dn / dist, de / dist, dd / dist
        h = math.hypot(ux, uy)
        vmax = c.cruise_mps
        if h > 1e-9:
            vmax = min(vmax, c.cruise_mps / h)
        if uz < -1e-9:
            vmax = min(vmax, c.climb_mps / -uz)
        elif uz > 1e-9:
            vmax = min(vmax, c.sink_mps / uz)
        # accelerate at 1 m/s^2, brake to stop at the target
        v = min(vmax, self.speed + 1.0 * dt, math.sqrt(2 * 0.8 * dist))
        self.speed = v
        step = min(v * dt, dist)
        self.ref_n += ux * step
        self.ref_e += uy * step
        self.ref_d += uz * step
        if h * dist > self.cfg.face_leg_min_m:
            want = math.atan2(uy, ux)
            err = wrap_pi(want - self.yaw)
            lim = math.radians(c.yaw_rate_dps) * dt
            self.yaw = wrap_pi(self.yaw + max(-lim, min(lim, err)))
        return ux * v, uy * v, uz * v

    def update(self, t: int, s: State, dt: float) -> Reference:
        c = self.cfg
        ph = self.phase
        if ph.name == "spool":
            frac = min((t - self.t_phase) / 1e6 / c.spool_s, 1.0)
            if frac >= 1.0:
                self._begin_leg(t, 0, s)
                return self.update(t, s, dt)
            return Reference(self.ref_n, self.ref_e, 0.0, 0.0, 0.0, frac * c.spool_to,
                             self.yaw, "spool")
        if ph.name in ("takeoff", "waypoint", "rtl"):
            vn, ve, vd = self._advance(dt)
            tn, te, td = self.target
            at_ref = (self.ref_n, self.ref_e, self.ref_d) == self.target or self.speed == 0.0
            close = (math.hypot(s.north - tn, s.east - te) < c.accept_h_m
                     and abs(s.down - td) < c.accept_v_m)
            if at_ref and close and self.t_arrived is None:
                self.t_arrived = t
                self._event(t, "arrived", f"leg {self.m.legs[ph.leg].seq} reached")
            if self.t_arrived is not None:
                leg: Leg = self.m.legs[ph.leg]
                hold = leg.hold_s if ph.name == "waypoint" else (
                    c.rtl_hold_s if ph.name == "rtl" else 0.0)
                if ph.name == "waypoint" and leg.command == "NAV_WAYPOINT":
                    self.phase = Phase("hold", ph.leg)
                elif (t - self.t_arrived) / 1e6 >= hold:
                    self._begin_leg(t, ph.leg + 1, s)
            elif t > self.deadline:
                self._event(t, "abort", f"leg {self.m.legs[ph.leg].seq} not reached in time: "
                            f"{math.hypot(s.north - tn, s.east - te):.1f} m off horizontally, "
                            f"{abs(s.down - td):.1f} m vertically")
                self.phase = Phase("land", ph.leg)
            return Reference(self.ref_n, self.ref_e, self.ref_d, vn, ve, vd, self.yaw)
        if ph.name == "hold":
            leg = self.m.legs[ph.leg]
            assert self.t_arrived is not None
            if (t - self.t_arrived) / 1e6 >= leg.hold_s:
                self._begin_leg(t, ph.leg + 1, s)
                return self.update(t, s, dt)
            return Reference(self.ref_n, self.ref_e, self.ref_d, 0.0, 0.0, 0.0, self.yaw)
        if ph.name == "land":
            height = -s.down
            sink = c.land_fast_mps if height > c.land_slow_below_m else c.land_slow_mps
            self.ref_d = s.down
            if height < 0.15 and abs(s.vd) < 0.2:
                if self.t_touch is None:
                    self.t_touch = t
                elif (t - self.t_touch) / 1e6 >= c.touchdown_s:
                    self._event(t, "landed", f"touchdown at N {s.north:.2f} E {s.east:.2f} m")
                    self.phase = Phase("done", ph.leg)
            else:
                self.t_touch = None
            return Reference(self.ref_n, self.ref_e, s.down, 0.0, 0.0, sink, self.yaw, "land")
        return Reference(self.ref_n, self.ref_e, s.down, 0.0, 0.0, 0.0, self.yaw, "idle")
