"""A host-side attitude estimate from the IMU: Mahony's explicit
complementary filter on the quaternion.

R. Mahony, T. Hamel, J.-M. Pflimlin, "Nonlinear Complementary Filters on
the Special Orthogonal Group", IEEE TAC 53(5), 2008, section V (the
"explicit complementary filter" with bias estimation, eq. 32). The gyro is
integrated; the accelerometer's direction pulls roll and pitch back with a
proportional gain `kp` and an integral gain `ki` that estimates the gyro
bias. Yaw is unobservable without a magnetometer: it is the integrated
gyro, starting at 0.

Frames (sim/README.md "Frames"): body FRD, world NED. At rest the
accelerometer measures the specific force (0, 0, -g): the negated
accelerometer reading is the world's "down" seen in the body frame, which
is what the filter compares with the estimate's third row.

`Mahony` is the C version of the forwarder's helper (`_fastmav.c`, `make
forward-ext`) where it is built, else `PyMahony`: the reference, which the C
follows operation for operation, so both give the same bits (the tests run
both on the same samples).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

DEFAULT_KP = 2.0
"""Proportional gain (rad/s per unit of direction error): a crossover near
0.3 Hz, the usual choice for a small rotorcraft's vibration levels."""
DEFAULT_KI = 0.05
"""Integral gain: gyro-bias tracking with a time constant of tens of seconds."""
MAX_DT_S = 0.1
"""A gap longer than this (a link drop) is not integrated: the gyro step is
skipped and only the accelerometer correction is applied."""
ACCEL_TRUST = (0.5, 1.5)
"""The accelerometer corrects only while |a| / g is in this band (not in
free fall or a hard manoeuvre)."""
G = 9.80665


class PyMahony:
    """Quaternion (w, x, y, z), body to world."""

    __slots__ = ("_t_us", "bx", "by", "bz", "ki", "kp", "q0", "q1", "q2", "q3", "samples")

    def __init__(self, kp: float = DEFAULT_KP, ki: float = DEFAULT_KI) -> None:
        self.kp = kp
        self.ki = ki
        self.reset()

    def reset(self) -> None:
        self.q0, self.q1, self.q2, self.q3 = 1.0, 0.0, 0.0, 0.0
        self.bx = self.by = self.bz = 0.0
        self._t_us: int | None = None
        self.samples = 0

    def update(self, t_us: int, ax: float, ay: float, az: float,
               gx: float, gy: float, gz: float) -> None:
        """One IMU sample: board time (µs, 64-bit), specific force (m/s²),
        rates (rad/s), body FRD."""
        prev = self._t_us
        self._t_us = t_us
        dt = (t_us - prev) * 1e-6 if prev is not None else 0.0
        if self.samples == 0:
            self._level_from(ax, ay, az)
        self.samples += 1
        if not 0.0 < dt <= MAX_DT_S:
            return
        q0, q1, q2, q3 = self.q0, self.q1, self.q2, self.q3
        # measured "down" in the body frame
        dx, dy, dz = -ax, -ay, -az
        norm = math.sqrt(dx * dx + dy * dy + dz * dz)
        ex = ey = ez = 0.0
        if ACCEL_TRUST[0] * G < norm < ACCEL_TRUST[1] * G:
            dx, dy, dz = dx / norm, dy / norm, dz / norm
            # estimated "down": third row of the body-to-world rotation
            vx = 2.0 * (q1 * q3 - q0 * q2)
            vy = 2.0 * (q0 * q1 + q2 * q3)
            vz = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
            ex = dy * vz - dz * vy
            ey = dz * vx - dx * vz
            ez = dx * vy - dy * vx
            if self.ki > 0.0:
                self.bx -= self.ki * ex * dt
                self.by -= self.ki * ey * dt
                self.bz -= self.ki * ez * dt
        wx = gx - self.bx + self.kp * ex
        wy = gy - self.by + self.kp * ey
        wz = gz - self.bz + self.kp * ez
        h = 0.5 * dt
        n0 = q0 + h * (-q1 * wx - q2 * wy - q3 * wz)
        n1 = q1 + h * (q0 * wx + q2 * wz - q3 * wy)
        n2 = q2 + h * (q0 * wy - q1 * wz + q3 * wx)
        n3 = q3 + h * (q0 * wz + q1 * wy - q2 * wx)
        inv = 1.0 / math.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
        self.q0, self.q1, self.q2, self.q3 = n0 * inv, n1 * inv, n2 * inv, n3 * inv

    def _level_from(self, ax: float, ay: float, az: float) -> None:
        """Start at the accelerometer's roll and pitch (yaw 0), not at level:
        the estimate is right from the first sample instead of after 1/kp s."""
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        if not ACCEL_TRUST[0] * G < norm < ACCEL_TRUST[1] * G:
            return
        roll = math.atan2(-ay, -az)
        # sqrt, not math.hypot: CPython's own hypot is not C's, and the C
        # filter must give the same bits
        pitch = math.atan2(ax, math.sqrt(ay * ay + az * az))
        cr, sr = math.cos(roll / 2), math.sin(roll / 2)
        cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
        self.q0, self.q1, self.q2, self.q3 = cr * cp, sr * cp, cr * sp, -sr * sp

    @property
    def t_us(self) -> int | None:
        """Board time of the last sample (None before the first)."""
        return self._t_us

    def euler(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in rad, aerospace Z-Y-X order."""
        q0, q1, q2, q3 = self.q0, self.q1, self.q2, self.q3
        roll = math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
        s = 2.0 * (q0 * q2 - q3 * q1)
        pitch = math.asin(1.0 if s > 1.0 else -1.0 if s < -1.0 else s)
        yaw = math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
        return roll, pitch, yaw

    def rates(self, gx: float, gy: float, gz: float) -> tuple[float, float, float]:
        """Body rates with the estimated gyro bias removed."""
        return gx - self.bx, gy - self.by, gz - self.bz


if TYPE_CHECKING:
    Mahony = PyMahony
else:
    try:
        from rotorlink.forward._fastmav import Mahony
    except ImportError:  # the helper is not built: the reference does the work
        Mahony = PyMahony
