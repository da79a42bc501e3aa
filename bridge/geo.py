"""Local NED <-> WGS-84 around the home/origin point (flat-earth, fine within a few km)."""

from __future__ import annotations

import math
from typing import NamedTuple

EARTH_RADIUS_M = 6_378_137.0


class Geo(NamedTuple):
    """A geodetic point: latitude/longitude [deg], altitude AMSL [m]."""

    lat_deg: float
    lon_deg: float
    alt_m: float


def to_geo(origin: Geo, ned_m: tuple[float, float, float]) -> Geo:
    """WGS-84 point of local NED ``ned_m`` (origin at ``origin``)."""
    n, e, d = ned_m
    lat = origin.lat_deg + math.degrees(n / EARTH_RADIUS_M)
    lon = origin.lon_deg + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(
        origin.lat_deg))))
    return Geo(lat, lon, origin.alt_m - d)


def to_ned(origin: Geo, lat_deg: float, lon_deg: float, alt_m: float
           ) -> tuple[float, float, float]:
    """Local NED [m] of a WGS-84 point with altitude AMSL ``alt_m``."""
    n = math.radians(lat_deg - origin.lat_deg) * EARTH_RADIUS_M
    e = math.radians(lon_deg - origin.lon_deg) * EARTH_RADIUS_M * math.cos(
        math.radians(origin.lat_deg))
    return (n, e, origin.alt_m - alt_m)


def valid_latlon(lat_deg: float, lon_deg: float) -> bool:
    return (math.isfinite(lat_deg) and math.isfinite(lon_deg) and -90.0 <= lat_deg <= 90.0
            and -180.0 <= lon_deg <= 180.0)
