"""PX4's geofence check (navigator/geofence.cpp), pure.

    GeofenceParams (GF_ACTION, GF_MAX_HOR_DIST, GF_MAX_VER_DIST) + home + Fence (inclusion /
    exclusion polygons and circles uploaded with mission_type FENCE)
      -> check(position) -> GeofenceResult(breached, reason text)

``check`` is ``Geofence::checkPointAgainstAllGeofences``: the cylinder around home
(``isCloserThanMaxDistToHome``, ``isBelowMaxAltitude``) and every polygon/circle
(``isInsidePolygonOrCircle``). Positions are local NED around the vehicle's origin; fence
vertices are projected once (flat earth, like PX4's MapProjection).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mav

from bridge.geo import Geo, to_ned

FLT_EPSILON = 1.1920929e-07


@dataclass(frozen=True, slots=True)
class GeofenceParams:
    """PX4 names and defaults (navigator geofence_params)."""

    gf_action: int = 2                 # GF_ACTION: 0 none, 1 warn, 2 Hold, 3 RTL, 4 Term., 5 Land
    gf_max_hor_dist_m: float = 0.0     # GF_MAX_HOR_DIST: 0 = off
    gf_max_ver_dist_m: float = 0.0     # GF_MAX_VER_DIST: 0 = off


PARAM_NAMES = {"GF_ACTION": "gf_action", "GF_MAX_HOR_DIST": "gf_max_hor_dist_m",
               "GF_MAX_VER_DIST": "gf_max_ver_dist_m"}


class FenceKind(Enum):
    POLYGON_INCLUSION = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    POLYGON_EXCLUSION = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
    CIRCLE_INCLUSION = mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
    CIRCLE_EXCLUSION = mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION

    @property
    def inclusion(self) -> bool:
        return self in (FenceKind.POLYGON_INCLUSION, FenceKind.CIRCLE_INCLUSION)


class FenceRegion(NamedTuple):
    """One polygon (``vertices_ne_m``) or circle (one centre + ``radius_m``), NED [m]."""

    kind: FenceKind
    vertices_ne_m: tuple[tuple[float, float], ...]
    radius_m: float = 0.0

    def contains(self, n: float, e: float) -> bool:
        if self.kind in (FenceKind.CIRCLE_INCLUSION, FenceKind.CIRCLE_EXCLUSION):
            cn, ce = self.vertices_ne_m[0]
            return (n - cn) ** 2 + (e - ce) ** 2 < self.radius_m ** 2   # Geofence::insideCircle
        return _inside_polygon(self.vertices_ne_m, n, e)


def _inside_polygon(v: tuple[tuple[float, float], ...], n: float, e: float) -> bool:
    """``Geofence::insidePolygon`` (PNPOLY, W. R. Franklin), north as "lat", east as "lon"."""
    inside = False
    j = len(v) - 1
    for i in range(len(v)):
        (ni, ei), (nj, ej) = v[i], v[j]
        if (ei >= e) != (ej >= e) and n <= (nj - ni) * (e - ei) / (ej - ei) + ni:
            inside = not inside
        j = i
    return inside


class FenceItem(NamedTuple):
    """A fence item as uploaded (MISSION_ITEM_INT with mission_type FENCE)."""

    command: int
    param1: float                      # polygon: vertex count; circle: radius [m]
    lat_deg: float
    lon_deg: float


class FenceError(ValueError):
    """A fence plan PX4 would reject (MAV_MISSION_RESULT to send in ``result``)."""

    def __init__(self, text: str, result: int = mav.MAV_MISSION_INVALID) -> None:
        super().__init__(text)
        self.result = result


def fence_from_items(items: Sequence[FenceItem], origin: Geo) -> tuple[FenceRegion, ...]:
    """Regions of a fence plan: polygons as runs of ``param1`` vertices, circles one item each
    (``MAV_CMD_NAV_FENCE_RETURN_POINT`` is accepted and ignored). Raises FenceError."""
    regions: list[FenceRegion] = []
    i = 0
    while i < len(items):
        it = items[i]
        if it.command == mav.MAV_CMD_NAV_FENCE_RETURN_POINT:
            i += 1
            continue
        try:
            kind = FenceKind(it.command)
        except ValueError:
            raise FenceError(f"fence item {i}: command {it.command} is not a fence item",
                             mav.MAV_MISSION_UNSUPPORTED) from None
        if kind in (FenceKind.CIRCLE_INCLUSION, FenceKind.CIRCLE_EXCLUSION):
            if not (math.isfinite(it.param1) and it.param1 > 0.0):
                raise FenceError(f"fence item {i}: circle radius must be > 0",
                                 mav.MAV_MISSION_INVALID_PARAM1)
            regions.append(FenceRegion(kind, (_ne(origin, it),), float(it.param1)))
            i += 1
            continue
        count = int(it.param1) if math.isfinite(it.param1) else 0
        if count < 3 or i + count > len(items):
            raise FenceError(f"fence item {i}: a polygon needs >= 3 vertices (param1 {count})",
                             mav.MAV_MISSION_INVALID_PARAM1)
        run = items[i:i + count]
        if any(v.command != it.command or int(v.param1) != count for v in run):
            raise FenceError(f"fence items {i}..{i + count - 1}: polygon vertices disagree")
        regions.append(FenceRegion(kind, tuple(_ne(origin, v) for v in run)))
        i += count
    return tuple(regions)


def _ne(origin: Geo, it: FenceItem) -> tuple[float, float]:
    if not (math.isfinite(it.lat_deg) and math.isfinite(it.lon_deg)
            and -90.0 <= it.lat_deg <= 90.0 and -180.0 <= it.lon_deg <= 180.0):
        raise FenceError("fence vertex outside WGS-84 bounds", mav.MAV_MISSION_INVALID_PARAM5_X)
    n, e, _ = to_ned(origin, it.lat_deg, it.lon_deg, origin.alt_m)
    return (n, e)


class GeofenceResult(NamedTuple):
    breached: bool
    reason: str = ""


def check(pos_ned_m: tuple[float, float, float], home_ned_m: tuple[float, float, float] | None,
          fence: tuple[FenceRegion, ...], params: GeofenceParams) -> GeofenceResult:
    """``Geofence::checkPointAgainstAllGeofences`` at ``pos_ned_m`` (home None = not valid)."""
    n, e, d = pos_ned_m
    if home_ned_m is not None:
        hor = params.gf_max_hor_dist_m
        if hor > FLT_EPSILON and not math.hypot(n - home_ned_m[0], e - home_ned_m[1]) < hor:
            return GeofenceResult(True, f"Maximum distance from home reached ({hor:.5f})")
        ver = params.gf_max_ver_dist_m
        if ver > FLT_EPSILON and not home_ned_m[2] - d < ver:
            return GeofenceResult(True, f"Maximum altitude above home reached ({ver:.5f})")
    for region in fence:
        if region.contains(n, e) != region.kind.inclusion:
            return GeofenceResult(True, "Geofence breached" if region.kind.inclusion
                                  else "Geofence breached: inside an exclusion zone")
    return GeofenceResult(False)
