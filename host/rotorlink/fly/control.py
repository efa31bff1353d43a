"""Controllers: a small interface and the default cascade of PID loops.

Interface (what `rotorlink fly --controller` loads)::

    class MyController:
        def reset(self) -> None: ...
        def update(self, state: State, ref: Reference, dt: float) -> Command: ...

`State` is the estimator's output (rotorlink.fly.estimator), `Reference`
what the mission wants now, `Command` the normalised inputs of the
"Modeling and Simulation of a New Coaxial Helicopter" paper:

- u_lat in -1..1, lateral cyclic: positive rolls right (positive roll rate);
- u_lon in -1..1, longitudinal cyclic: positive pitches nose up;
- u_thr in 0..1, collective (both rotors' throttle);
- u_ped in -1..1, pedal: positive yaws right, through the rotor speed
  difference.

The mixer (rotorlink.fly.mixer) turns a Command into pulse widths.

The default, `PidController`, is the paper's four PID loops -- roll and pitch
attitude to u_lat/u_lon, heading to u_ped, height to u_thr with a yaw
feed-forward term -- with outer loops for waypoint following: position
error to a velocity demand (P), velocity error to an acceleration demand
(PI), acceleration to roll/pitch references in the heading frame. Gains are
set for the emulator's CoaX-class rig from its physics (see `PidGains`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Protocol

from rotorlink.fly.errors import ConfigError
from rotorlink.fly.estimator import State

G = 9.80665


@dataclass(frozen=True)
class Reference:
    """Position (NED m, home frame), velocity feed-forward (NED m/s), heading (rad).
    `mode` is "idle" (on the ground, motors at idle), "fly" or "land" (descend
    at `vd` until touchdown, horizontal position held)."""

    north: float = 0.0
    east: float = 0.0
    down: float = 0.0
    vn: float = 0.0
    ve: float = 0.0
    vd: float = 0.0
    yaw: float = 0.0
    mode: str = "fly"


@dataclass(frozen=True)
class Command:
    u_lat: float = 0.0
    u_lon: float = 0.0
    u_thr: float = 0.0
    u_ped: float = 0.0


class Controller(Protocol):
    def reset(self) -> None: ...

    def update(self, state: State, ref: Reference, dt: float) -> Command: ...


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@dataclass
class Pid:
    """PID on an error, derivative taken on the measured rate (no kick on a
    step of the reference), integrator clamped to +-i_limit and frozen while
    `hold` is set (on the ground, so it does not wind up)."""

    kp: float
    ki: float
    kd: float
    i_limit: float
    out_limit: float
    integral: float = 0.0

    def step(self, error: float, rate: float, dt: float, hold: bool = False) -> float:
        if not hold:
            self.integral = _clamp(self.integral + self.ki * error * dt, -self.i_limit,
                                   self.i_limit)
        out = self.kp * error + self.integral - self.kd * rate
        return _clamp(out, -self.out_limit, self.out_limit)

    def reset(self) -> None:
        self.integral = 0.0


@dataclass
class PidGains:
    """Gains of the default controller. Derivation for the emulator's coaxial
    rig (mass 0.302 kg, Ixx 1.837e-3 kg m^2, arm d 0.08 m, cyclic +-0.26 rad):
    a full cyclic gives d*T*sin(0.26) = 0.061 N m, i.e. 33 rad/s^2 per unit u;
    kp 1.1 and kd 0.26 place the roll/pitch loop at about 6 rad/s, damping
    0.8, leaving phase margin for the 20 ms control period and PWM frame.
    The velocity loop (1.2 /s) sits a factor 5 below; the position loop
    (0.6 /s) below that."""

    att_kp: float = 1.1
    att_ki: float = 0.3
    att_kd: float = 0.26
    yaw_kp: float = 2.0
    """heading error (rad) -> yaw rate demand (rad/s)"""
    yaw_rate_max: float = 1.0
    ped_kp: float = 0.12
    ped_ki: float = 0.15
    ped_kd: float = 0.0
    pos_kp: float = 0.6
    vel_kp: float = 1.2
    vel_ki: float = 0.15
    vel_max: float = 6.0
    tilt_max_deg: float = 20.0
    hgt_kp: float = 1.0
    """height error (m) -> climb rate demand (m/s)"""
    climb_max: float = 2.0
    sink_max: float = 1.2
    vz_kp: float = 2.5
    """climb rate error (m/s) -> vertical acceleration demand (m/s^2)"""
    vz_ki: float = 1.0
    thr_hover: float = 0.57
    """collective that carries the weight (the integrator trims the rest)"""
    thr_per_accel: float = 0.029
    """collective per m/s^2 of vertical acceleration: m / (dT/du) = 0.302 / 10.4"""
    blind_sink_accel: float = 0.7
    """m/s^2 below the trimmed hover in a blind descent (drag limits the sink
    rate: 0.7 m/s^2 x 0.302 kg / 0.1 N s/m = 2.1 m/s)"""
    yaw_ff: float = 0.009
    """collective added per unit pedal, the paper's yaw feed-forward into the
    height loop: with the mixer's +-0.05 throttle split, positive pedal speeds
    the upper rotor (k_T 2.26e-5) and slows the lower (3.15e-5), losing
    1.9 N x 0.05 of thrust per unit; 0.095 N / 10.4 N per unit collective"""

    @classmethod
    def from_dict(cls, d: dict[str, object], where: str = "gains") -> PidGains:
        names = {f.name for f in fields(cls)}
        out = cls()
        for k, v in d.items():
            if k not in names:
                raise ConfigError(f"{where}: unknown gain {k!r} "
                                  f"(known: {', '.join(sorted(names))})")
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ConfigError(f"{where}: gain {k} must be a finite number, got {v!r}")
            setattr(out, k, float(v))
        return out


@dataclass
class PidController:
    """The paper's four PID loops plus outer position loops (see module doc)."""

    gains: PidGains = field(default_factory=PidGains)

    def __post_init__(self) -> None:
        g = self.gains
        self.roll = Pid(g.att_kp, g.att_ki, g.att_kd, 0.2, 1.0)
        self.pitch = Pid(g.att_kp, g.att_ki, g.att_kd, 0.2, 1.0)
        self.ped = Pid(g.ped_kp, g.ped_ki, g.ped_kd, 0.3, 1.0)
        self.height = Pid(g.vz_kp, g.vz_ki, 0.0, 6.0, 15.0)
        self.vel_n = Pid(g.vel_kp, g.vel_ki, 0.0, 1.5, 10.0)
        self.vel_e = Pid(g.vel_kp, g.vel_ki, 0.0, 1.5, 10.0)
        self.last_ped = 0.0
        self.attitude_ref = (0.0, 0.0)

    def reset(self) -> None:
        for p in (self.roll, self.pitch, self.ped, self.height, self.vel_n, self.vel_e):
            p.reset()
        self.last_ped = 0.0

    def update(self, s: State, ref: Reference, dt: float) -> Command:
        g = self.gains
        if ref.mode == "idle":
            self.reset()
            return Command(0.0, 0.0, 0.0, 0.0)
        ground = ref.mode == "spool"
        # without GPS the horizontal estimate drifts: hold the attitude level
        level = ground or not s.gps_ok
        # outer: position -> velocity -> acceleration (NED)
        vn = ref.vn + g.pos_kp * (ref.north - s.north)
        ve = ref.ve + g.pos_kp * (ref.east - s.east)
        sp = math.hypot(vn, ve)
        if sp > g.vel_max:
            vn, ve = vn * g.vel_max / sp, ve * g.vel_max / sp
        an = self.vel_n.step(vn - s.vn, 0.0, dt, ground)
        ae = self.vel_e.step(ve - s.ve, 0.0, dt, ground)
        # to the heading frame, then to tilt references
        cy, sy = math.cos(s.yaw), math.sin(s.yaw)
        a_fwd = cy * an + sy * ae
        a_right = -sy * an + cy * ae
        tmax = math.radians(g.tilt_max_deg)
        pitch_ref = _clamp(-math.atan2(a_fwd, G), -tmax, tmax)
        roll_ref = _clamp(math.atan2(a_right * math.cos(pitch_ref), G), -tmax, tmax)
        if level:
            roll_ref = pitch_ref = 0.0
        self.attitude_ref = (roll_ref, pitch_ref)
        u_lat = self.roll.step(roll_ref - s.roll, s.p, dt, ground)
        u_lon = self.pitch.step(pitch_ref - s.pitch, s.q, dt, ground)
        # heading -> yaw rate -> pedal
        r_ref = _clamp(g.yaw_kp * wrap_pi(ref.yaw - s.yaw), -g.yaw_rate_max, g.yaw_rate_max)
        u_ped = self.ped.step(r_ref - s.r, 0.0, dt, ground)
        # height: climb-rate loop with hover feed-forward, tilt and yaw compensation
        vd_ref = ref.vd if ref.mode == "land" else ref.vd + g.hgt_kp * (ref.down - s.down)
        vd_ref = _clamp(vd_ref, -g.climb_max, g.sink_max)
        if ref.mode == "blind":
            # no height estimate worth the name: the trimmed hover collective, less a
            # little, sinks at a rate the drag limits, until the sonar sees the ground
            a_up = self.height.integral - self.gains.blind_sink_accel
        else:
            a_up = self.height.step(s.vd - vd_ref, 0.0, dt, ground)
        tilt = max(math.cos(s.roll) * math.cos(s.pitch), 0.7)
        u_thr = (g.thr_hover + g.thr_per_accel * a_up) / tilt + g.yaw_ff * u_ped
        if ground:
            u_thr = ref.vd  # spool-up: the reference carries the collective ramp
        self.last_ped = u_ped
        return Command(u_lat, u_lon, _clamp(u_thr, 0.0, 1.0), u_ped)
