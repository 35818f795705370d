"""The geodetic projection of the whole system, defined once: local NED metres about an origin <-> WGS-84
latitude, longitude (deg) and altitude AMSL (m).

The simulator's HIL_GPS fix (sitl/_sensor_kernel.py compiles `ned_to_global_deg`), the flight stack's
GLOBAL_POSITION_INT, HOME_POSITION, mission items and DO_REPOSITION (`LocalProjection`), and the ground CLI's
`goto` (ground/commands.py) all use this one projection, so a position reported by one reads back as the
same position in the others.

The projection is equirectangular about the origin on a sphere of the WGS-84 equatorial radius: north =
dlat * R, east = dlon * R cos(lat0). Within a few hundred metres of the origin it agrees with PX4's
azimuthal-equidistant `map_projection` (and with a local tangent plane) to millimetres.

The functions use only scalar `math`, so numba compiles them unchanged; the association order of each
expression is part of the definition (the simulator's recorded HIL_GPS bits depend on it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6_378_137.0  # WGS-84 semi-major axis, m
RAD2DEG = 180.0 / math.pi  # what math.degrees multiplies by (CPython and numba alike)


def lon_radius_m(lat0_deg: float) -> float:
    """Metres per radian of longitude at latitude lat0_deg (deg): R cos(lat0)."""
    return EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))


def ned_to_global_deg(
    lat0_deg: float, lon0_deg: float, alt0_m: float, lon_r_m: float, n_m: float, e_m: float, d_m: float
) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt m AMSL) of the local NED point (n_m, e_m, d_m) about the origin (lat0_deg,
    lon0_deg, alt0_m AMSL); lon_r_m = lon_radius_m(lat0_deg), passed in so a caller computes it once."""
    return lat0_deg + n_m / EARTH_RADIUS_M * RAD2DEG, lon0_deg + e_m / lon_r_m * RAD2DEG, alt0_m - d_m


def global_to_ned_m(
    lat0_deg: float, lon0_deg: float, alt0_m: float, lon_r_m: float, lat_deg: float, lon_deg: float, alt_m: float
) -> tuple[float, float, float]:
    """The local NED point (m) of (lat_deg, lon_deg, alt_m AMSL) about the origin; the inverse of
    ned_to_global_deg."""
    return (
        math.radians(lat_deg - lat0_deg) * EARTH_RADIUS_M,
        math.radians(lon_deg - lon0_deg) * lon_r_m,
        alt0_m - alt_m,
    )


@dataclass(frozen=True)
class LocalProjection:
    """Local NED metres about an origin (lat0_deg, lon0_deg deg; alt0_m m AMSL)."""

    lat0_deg: float
    lon0_deg: float
    alt0_m: float

    @property
    def lon_r_m(self) -> float:
        return lon_radius_m(self.lat0_deg)

    def to_ned(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]:
        """NED metres of a global position (deg, deg, m AMSL)."""
        return global_to_ned_m(self.lat0_deg, self.lon0_deg, self.alt0_m, self.lon_r_m, lat_deg, lon_deg, alt_amsl_m)

    def to_global(self, ned_m: tuple[float, float, float]) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m AMSL) of a local NED position (m)."""
        return ned_to_global_deg(self.lat0_deg, self.lon0_deg, self.alt0_m, self.lon_r_m, *ned_m)
