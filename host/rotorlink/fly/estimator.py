"""Host-side state estimator: attitude from the IMU, position and velocity
from IMU + GPS, height from IMU + GPS + sonar.

- Attitude: a complementary (Mahony-style) filter on the quaternion: the
  gyro, less the bias averaged while the vehicle sat still before arming,
  is integrated at every IMU sample; the accelerometer pulls roll and pitch
  towards gravity when the specific force is within 1 m/s^2 of 1 g (in
  unaccelerated flight, thrust plus drag balance gravity, so the
  accelerometer reads -g even tilted). There is no magnetometer: heading is
  the integrated gyro from `initial_heading`.
- Translation, per NED axis, a 3-state Kalman filter [position, velocity,
  GPS position error]: predicted with the IMU's specific force rotated into
  NED plus gravity; GPS position measures position + error, the error being
  a first-order Gauss-Markov process (u-blox position errors are correlated
  over tens of seconds), GPS velocity measures velocity with white noise.
  Height also takes the sonar (tilt-corrected range less its mounting
  height) while it reads in range, which pins the GPS height error near the
  ground. So height far from the ground rests on integrated GPS velocity,
  which is far better than raw GPS height.

Pure Python floats per step (numpy per sample costs more than it saves).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class EstimatorConfig:
    accel_gain: float = 0.3
    """Accelerometer correction gain of the attitude filter, rad/s per unit error."""
    accel_gate: float = 1.0
    """m/s^2: |specific force| must be this close to g for the correction."""
    gps_h_sigma: float = 0.8
    """m: rms of the GPS horizontal position error process (u-blox M10 class)."""
    gps_v_sigma: float = 1.5
    """m: rms of the GPS vertical position error process."""
    gps_tau_s: float = 30.0
    """s: correlation time of the GPS position errors."""
    gps_white: float = 0.1
    """m: white part of the GPS position noise."""
    gps_vel_sigma: float = 0.05
    """m/s: GPS velocity noise."""
    accel_sigma: float = 0.15
    """m/s^2: acceleration process noise (IMU noise, bias, vibration)."""
    sonar_sigma: float = 0.03
    sonar_offset: float = 0.05
    """m: sonar height above the skids (what it reads on the ground)."""
    sonar_max: float = 6.0
    """m: ranges beyond this are not used (MB1240 beam on a tilted body)."""
    sonar_max_tilt_deg: float = 25.0
    initial_heading_deg: float = 0.0


def _quat_mul(a: list[float], b: list[float]) -> list[float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return [aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw]


class _Axis:
    """[p, v, b] Kalman filter: p' = v, v' = a, b Gauss-Markov; z_gps = p + b."""

    def __init__(self, b_sigma: float, tau: float) -> None:
        self.x = [0.0, 0.0, 0.0]
        self.P = [[1.0, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, b_sigma * b_sigma]]
        self.b_sigma = b_sigma
        self.tau = tau

    def predict(self, a: float, dt: float, q_a: float) -> None:
        x, P = self.x, self.P
        x[0] += x[1] * dt + 0.5 * a * dt * dt
        x[1] += a * dt
        phi = math.exp(-dt / self.tau)
        x[2] *= phi
        F = [[1.0, dt, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, phi]]
        FP = [[sum(F[i][k] * P[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
        P2 = [[sum(FP[i][k] * F[j][k] for k in range(3)) for j in range(3)] for i in range(3)]
        qa = q_a * q_a
        P2[0][0] += qa * dt**4 / 4
        P2[0][1] += qa * dt**3 / 2
        P2[1][0] += qa * dt**3 / 2
        P2[1][1] += qa * dt * dt
        P2[2][2] += self.b_sigma**2 * (1 - phi * phi)
        self.P = P2

    def update(self, h: tuple[float, float, float], z: float, r: float) -> None:
        x, P = self.x, self.P
        Ph = [sum(P[i][k] * h[k] for k in range(3)) for i in range(3)]
        s = sum(h[i] * Ph[i] for i in range(3)) + r * r
        k = [Ph[i] / s for i in range(3)]
        innov = z - sum(h[i] * x[i] for i in range(3))
        for i in range(3):
            x[i] += k[i] * innov
        self.P = [[P[i][j] - k[i] * Ph[j] for j in range(3)] for i in range(3)]

    def reset(self, p: float) -> None:
        self.x = [p, 0.0, 0.0]


@dataclass
class State:
    """The estimate the controller sees (SI units, NED home frame, FRD body)."""

    t_us: int = 0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    p: float = 0.0
    q: float = 0.0
    r: float = 0.0
    north: float = 0.0
    east: float = 0.0
    down: float = 0.0
    vn: float = 0.0
    ve: float = 0.0
    vd: float = 0.0
    gps_ok: bool = False
    sonar_ok: bool = False
    quat: list[float] = field(default_factory=lambda: [1.0, 0.0, 0.0, 0.0])


class Estimator:
    """Feed samples in board-time order (`imu`, `gps`, `sonar`), read `state`."""

    G = 9.80665

    def __init__(self, cfg: EstimatorConfig | None = None) -> None:
        self.cfg = cfg or EstimatorConfig()
        c = self.cfg
        h = math.radians(c.initial_heading_deg) / 2
        self.q = [math.cos(h), 0.0, 0.0, math.sin(h)]
        self.gyro_bias = [0.0, 0.0, 0.0]
        self.axes = [_Axis(c.gps_h_sigma, c.gps_tau_s), _Axis(c.gps_h_sigma, c.gps_tau_s),
                     _Axis(c.gps_v_sigma, c.gps_tau_s)]
        self.t_imu: int | None = None
        self.t_pred: int | None = None
        self.acc_sum = [0.0, 0.0, 0.0]
        self.acc_n = 0
        self.rates = (0.0, 0.0, 0.0)
        self.gps_ok = False
        self.t_gps: int | None = None
        self.t_sonar: int | None = None
        self.sonar_ok = False

    # ---------------------------------------------------------------- set-up
    def level(self, t_us: int, accel_mean: tuple[float, float, float],
              gyro_mean: tuple[float, float, float], ned: tuple[float, float, float]) -> None:
        """Initialise at rest at board time `t_us`: gyro bias, roll/pitch from
        gravity, position; everything fed before is forgotten, so the estimate
        depends only on what comes after (and on these means)."""
        c = self.cfg
        self.axes = [_Axis(c.gps_h_sigma, c.gps_tau_s), _Axis(c.gps_h_sigma, c.gps_tau_s),
                     _Axis(c.gps_v_sigma, c.gps_tau_s)]
        self.acc_sum = [0.0, 0.0, 0.0]
        self.acc_n = 0
        self.t_pred = t_us
        self.rates = (0.0, 0.0, 0.0)
        self.gyro_bias = list(gyro_mean)
        ax, ay, az = accel_mean
        roll = math.atan2(-ay, -az)
        pitch = math.atan2(ax, math.hypot(ay, az))
        yaw = math.radians(self.cfg.initial_heading_deg)
        self.q = _euler_to_quat(roll, pitch, yaw)
        for axis, p in zip(self.axes, ned, strict=True):
            axis.reset(p)

    # ---------------------------------------------------------------- samples
    def imu(self, t_us: int, accel: tuple[float, float, float],
            gyro: tuple[float, float, float]) -> None:
        if self.t_imu is None:
            self.t_imu = t_us
            self.t_pred = t_us
            return
        dt = (t_us - self.t_imu) * 1e-6
        self.t_imu = t_us
        if not 0.0 < dt < 0.1:
            return
        c = self.cfg
        gx = gyro[0] - self.gyro_bias[0]
        gy = gyro[1] - self.gyro_bias[1]
        gz = gyro[2] - self.gyro_bias[2]
        self.rates = (gx, gy, gz)
        w, x, y, z = self.q
        # gravity direction predicted in body (NED down rotated into body)
        vx = 2 * (x * z - w * y)
        vy = 2 * (y * z + w * x)
        vz = w * w - x * x - y * y + z * z
        ax, ay, az = accel
        na = math.sqrt(ax * ax + ay * ay + az * az)
        if abs(na - self.G) < c.accel_gate and na > 0:
            # measured "down" is -f/|f|; error = measured x predicted
            mx, my, mz = -ax / na, -ay / na, -az / na
            ex = my * vz - mz * vy
            ey = mz * vx - mx * vz
            ez = mx * vy - my * vx
            gx += c.accel_gain * ex
            gy += c.accel_gain * ey
            gz += c.accel_gain * ez
        dq = _quat_mul(self.q, [0.0, gx, gy, gz])
        q = [self.q[i] + 0.5 * dt * dq[i] for i in range(4)]
        n = math.sqrt(sum(v * v for v in q))
        self.q = [v / n for v in q]
        # specific force to NED, plus gravity: the acceleration
        f = _rotate(self.q, (ax, ay, az))
        self.acc_sum[0] += f[0]
        self.acc_sum[1] += f[1]
        self.acc_sum[2] += f[2] + self.G
        self.acc_n += 1

    def _propagate(self, t_us: int) -> None:
        if self.t_pred is None:
            self.t_pred = t_us
            return
        dt = (t_us - self.t_pred) * 1e-6
        if dt <= 0:
            return
        n = max(self.acc_n, 1)
        acc = [s / n for s in self.acc_sum] if self.acc_n else [0.0, 0.0, 0.0]
        self.acc_sum = [0.0, 0.0, 0.0]
        self.acc_n = 0
        for axis, a in zip(self.axes, acc, strict=True):
            axis.predict(a, dt, self.cfg.accel_sigma)
        self.t_pred = t_us

    def gps(self, t_us: int, ned: tuple[float, float, float] | None,
            vel: tuple[float, float, float] | None) -> None:
        """A GPS solution (None when it has no 3D fix)."""
        self._propagate(t_us)
        if ned is None or vel is None:
            self.gps_ok = False
            return
        self.gps_ok = True
        self.t_gps = t_us
        c = self.cfg
        for axis, p, v in zip(self.axes, ned, vel, strict=True):
            axis.update((1.0, 0.0, 1.0), p, c.gps_white)
            axis.update((0.0, 1.0, 0.0), v, c.gps_vel_sigma)

    def sonar(self, t_us: int, distance: float | None, below_min: bool = False) -> None:
        """A sonar reading (None when it has no echo / is out of range).
        `below_min`: the target is nearer than the sonar's minimum range
        `distance` (the MB1240 then reports its minimum, 20 cm): the height is
        somewhere between 0 and what that range gives, taken as its middle."""
        c = self.cfg
        w, x, y, z = self.q
        cos_tilt = w * w - x * x - y * y + z * z
        ok = (distance is not None and distance < c.sonar_max
              and cos_tilt > math.cos(math.radians(c.sonar_max_tilt_deg)))
        self.sonar_ok = ok
        if not ok or distance is None:
            return
        self._propagate(t_us)
        self.t_sonar = t_us
        height = distance * cos_tilt - c.sonar_offset
        if below_min:
            height = max(height, 0.0) / 2
            self.axes[2].update((1.0, 0.0, 0.0), -height, max(height, c.sonar_sigma))
            return
        self.axes[2].update((1.0, 0.0, 0.0), -height, c.sonar_sigma)

    def state(self, t_us: int) -> State:
        self._propagate(t_us)
        roll, pitch, yaw = quat_to_euler(self.q)
        n, e, d = self.axes
        return State(t_us, roll, pitch, yaw, *self.rates, n.x[0], e.x[0], d.x[0],
                     n.x[1], e.x[1], d.x[1], self.gps_ok, self.sonar_ok, list(self.q))


def _rotate(q: list[float], v: tuple[float, float, float]) -> tuple[float, float, float]:
    w, x, y, z = q
    r00 = 1 - 2 * (y * y + z * z)
    r01 = 2 * (x * y - w * z)
    r02 = 2 * (x * z + w * y)
    r10 = 2 * (x * y + w * z)
    r11 = 1 - 2 * (x * x + z * z)
    r12 = 2 * (y * z - w * x)
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    r22 = 1 - 2 * (x * x + y * y)
    return (r00 * v[0] + r01 * v[1] + r02 * v[2], r10 * v[0] + r11 * v[1] + r12 * v[2],
            r20 * v[0] + r21 * v[1] + r22 * v[2])


def quat_to_euler(q: list[float]) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) of a body-to-NED quaternion."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    s = 2 * (w * y - z * x)
    pitch = math.copysign(math.pi / 2, s) if abs(s) >= 1 else math.asin(s)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _euler_to_quat(roll: float, pitch: float, yaw: float) -> list[float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]
