"""Flat-earth projection around the origin (home), NED [m] <-> WGS-84 [deg, m AMSL].

The same equirectangular approximation PX4 SITL's simple bridges use; fine within a few km.
"""

from __future__ import annotations

import math

from flightcore.frames import Vec3

EARTH_RADIUS_M = 6_378_137.0


def ned_to_lla(origin_lla: Vec3, ned_m: Vec3) -> Vec3:
    """(lat_deg, lon_deg, alt_m) of the local NED point ``ned_m`` around ``origin_lla``."""
    lat0, lon0, alt0 = origin_lla
    n, e, d = ned_m
    return (lat0 + math.degrees(n / EARTH_RADIUS_M),
            lon0 + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(lat0)))),
            alt0 - d)


def lla_to_ned(origin_lla: Vec3, lat_deg: float, lon_deg: float, alt_m: float) -> Vec3:
    """Local NED [m] of a WGS-84 point (inverse of ``ned_to_lla``)."""
    lat0, lon0, alt0 = origin_lla
    return (math.radians(lat_deg - lat0) * EARTH_RADIUS_M,
            math.radians(lon_deg - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0)),
            alt0 - alt_m)


# International Standard Atmosphere, troposphere (the model PX4's SensorBaroSim uses).
ISA_T0_K = 288.15
ISA_P0_PA = 101_325.0
ISA_LAPSE_K_M = 0.0065
ISA_EXPONENT = 5.255877            # g M / (R L)


def pressure_from_altitude(alt_m: float) -> float:
    """ISA static pressure [Pa] at ``alt_m`` AMSL."""
    return ISA_P0_PA * (1.0 - ISA_LAPSE_K_M * alt_m / ISA_T0_K) ** ISA_EXPONENT


def altitude_from_pressure(pressure_pa: float) -> float:
    """ISA altitude AMSL [m] of a static pressure [Pa]."""
    return ISA_T0_K / ISA_LAPSE_K_M * (1.0 - (pressure_pa / ISA_P0_PA) ** (1.0 / ISA_EXPONENT))
