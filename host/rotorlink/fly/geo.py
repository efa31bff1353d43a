"""Geodesy on the WGS84 ellipsoid: Vincenty's inverse and direct solutions
(T. Vincenty, "Direct and inverse solutions of geodesics on the ellipsoid with
application of nested equations", Survey Review XXIII, 176, 1975), and a
local north-east-down frame about a home point.

The local frame uses the ellipsoid's meridian and prime-vertical radii of
curvature at home; over the few hundred metres of a mission it agrees with
the geodesic to millimetres (the tests check it against `inverse`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

WGS84_A = 6378137.0
"""Semi-major axis, m (NIMA TR8350.2, table 3.1)."""
WGS84_F = 1.0 / 298.257223563
"""Flattening (NIMA TR8350.2, table 3.1)."""
WGS84_B = WGS84_A * (1.0 - WGS84_F)
_E2 = WGS84_F * (2.0 - WGS84_F)


class GeodesyError(ValueError):
    """An iteration that did not converge (nearly antipodal points)."""


@dataclass(frozen=True)
class Geodesic:
    distance_m: float
    azimuth1_deg: float
    """Forward azimuth at the first point, degrees clockwise from north, 0..360."""
    azimuth2_deg: float
    """Forward azimuth at the second point."""


def inverse(lat1: float, lon1: float, lat2: float, lon2: float) -> Geodesic:
    """Distance and azimuths between two points (degrees), Vincenty 1975."""
    a, b, f = WGS84_A, WGS84_B, WGS84_F
    if lat1 == lat2 and lon1 == lon2:
        return Geodesic(0.0, 0.0, 0.0)
    u1 = math.atan((1 - f) * math.tan(math.radians(lat1)))
    u2 = math.atan((1 - f) * math.tan(math.radians(lat2)))
    big_l = math.radians(lon2 - lon1)
    lam = big_l
    su1, cu1, su2, cu2 = math.sin(u1), math.cos(u1), math.sin(u2), math.cos(u2)
    for _ in range(200):
        sl, cl = math.sin(lam), math.cos(lam)
        sin_s = math.hypot(cu2 * sl, cu1 * su2 - su1 * cu2 * cl)
        cos_s = su1 * su2 + cu1 * cu2 * cl
        sigma = math.atan2(sin_s, cos_s)
        sin_a = cu1 * cu2 * sl / sin_s
        cos2_a = 1 - sin_a * sin_a
        cos_2sm = cos_s - 2 * su1 * su2 / cos2_a if cos2_a != 0 else 0.0
        c = f / 16 * cos2_a * (4 + f * (4 - 3 * cos2_a))
        lam_prev = lam
        lam = big_l + (1 - c) * f * sin_a * (
            sigma + c * sin_s * (cos_2sm + c * cos_s * (-1 + 2 * cos_2sm**2)))
        if abs(lam - lam_prev) < 1e-13:
            break
    else:
        raise GeodesyError("Vincenty inverse did not converge (nearly antipodal points)")
    u_sq = cos2_a * (a * a - b * b) / (b * b)
    big_a = 1 + u_sq / 16384 * (4096 + u_sq * (-768 + u_sq * (320 - 175 * u_sq)))
    big_b = u_sq / 1024 * (256 + u_sq * (-128 + u_sq * (74 - 47 * u_sq)))
    d_sigma = big_b * sin_s * (cos_2sm + big_b / 4 * (
        cos_s * (-1 + 2 * cos_2sm**2)
        - big_b / 6 * cos_2sm * (-3 + 4 * sin_s**2) * (-3 + 4 * cos_2sm**2)))
    s = b * big_a * (sigma - d_sigma)
    az1 = math.atan2(cu2 * math.sin(lam), cu1 * su2 - su1 * cu2 * math.cos(lam))
    az2 = math.atan2(cu1 * math.sin(lam), -su1 * cu2 + cu1 * su2 * math.cos(lam))
    return Geodesic(s, math.degrees(az1) % 360.0, math.degrees(az2) % 360.0)


def direct(lat1: float, lon1: float, azimuth_deg: float, distance_m: float) -> tuple[float, float]:
    """The point `distance_m` from (lat1, lon1) along `azimuth_deg`, Vincenty 1975."""
    a, b, f = WGS84_A, WGS84_B, WGS84_F
    alpha1 = math.radians(azimuth_deg)
    sa1, ca1 = math.sin(alpha1), math.cos(alpha1)
    tu1 = (1 - f) * math.tan(math.radians(lat1))
    cu1 = 1 / math.sqrt(1 + tu1 * tu1)
    su1 = tu1 * cu1
    sigma1 = math.atan2(tu1, ca1)
    sin_a = cu1 * sa1
    cos2_a = 1 - sin_a * sin_a
    u_sq = cos2_a * (a * a - b * b) / (b * b)
    big_a = 1 + u_sq / 16384 * (4096 + u_sq * (-768 + u_sq * (320 - 175 * u_sq)))
    big_b = u_sq / 1024 * (256 + u_sq * (-128 + u_sq * (74 - 47 * u_sq)))
    sigma = distance_m / (b * big_a)
    for _ in range(200):
        cos_2sm = math.cos(2 * sigma1 + sigma)
        sin_s, cos_s = math.sin(sigma), math.cos(sigma)
        d_sigma = big_b * sin_s * (cos_2sm + big_b / 4 * (
            cos_s * (-1 + 2 * cos_2sm**2)
            - big_b / 6 * cos_2sm * (-3 + 4 * sin_s**2) * (-3 + 4 * cos_2sm**2)))
        prev = sigma
        sigma = distance_m / (b * big_a) + d_sigma
        if abs(sigma - prev) < 1e-13:
            break
    else:
        raise GeodesyError("Vincenty direct did not converge")
    sin_s, cos_s = math.sin(sigma), math.cos(sigma)
    cos_2sm = math.cos(2 * sigma1 + sigma)
    x = su1 * sin_s - cu1 * cos_s * ca1
    lat2 = math.atan2(su1 * cos_s + cu1 * sin_s * ca1, (1 - f) * math.hypot(sin_a, x))
    lam = math.atan2(sin_s * sa1, cu1 * cos_s - su1 * sin_s * ca1)
    c = f / 16 * cos2_a * (4 + f * (4 - 3 * cos2_a))
    big_l = lam - (1 - c) * f * sin_a * (
        sigma + c * sin_s * (cos_2sm + c * cos_s * (-1 + 2 * cos_2sm**2)))
    return math.degrees(lat2), lon1 + math.degrees(big_l)


def home_from(lat: float, lon: float, distance_m: float, azimuth_deg: float) -> tuple[float, float]:
    """The home H from which (lat, lon) lies `distance_m` away on an azimuth
    of `azimuth_deg` (measured at H): walk back along the geodesic from the
    point, then correct the start azimuth until `inverse(H, point)` matches."""
    back = (azimuth_deg + 180.0) % 360.0
    for _ in range(50):
        h_lat, h_lon = direct(lat, lon, back, distance_m)
        g = inverse(h_lat, h_lon, lat, lon)
        err = (g.azimuth1_deg - azimuth_deg + 180.0) % 360.0 - 180.0
        if abs(err) < 1e-10:
            break
        back -= err
    return h_lat, h_lon


class LocalFrame:
    """North-east-down metres about a home point (lat, lon in degrees, alt in m)."""

    def __init__(self, lat: float, lon: float, alt: float = 0.0) -> None:
        self.lat = lat
        self.lon = lon
        self.alt = alt
        phi = math.radians(lat)
        w = math.sqrt(1 - _E2 * math.sin(phi) ** 2)
        self.r_north = WGS84_A * (1 - _E2) / w**3   # meridian radius of curvature
        self.r_east = WGS84_A / w * math.cos(phi)   # prime vertical radius x cos(lat)

    def to_ned(self, lat: float, lon: float,
               alt: float | None = None) -> tuple[float, float, float]:
        n = math.radians(lat - self.lat) * self.r_north
        e = math.radians(lon - self.lon) * self.r_east
        d = 0.0 if alt is None else -(alt - self.alt)
        return n, e, d

    def to_geodetic(self, n: float, e: float, d: float = 0.0) -> tuple[float, float, float]:
        return (self.lat + math.degrees(n / self.r_north),
                self.lon + math.degrees(e / self.r_east), self.alt - d)
