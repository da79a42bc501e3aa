"""bridge.geofence against PX4's navigator/geofence.cpp."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mav

from bridge.geo import Geo, to_geo
from bridge.geofence import (
    FenceError,
    FenceItem,
    GeofenceParams,
    check,
    fence_from_items,
)

HOME = Geo(47.397742, 8.545594, 488.0)
ORIGIN = (0.0, 0.0, 0.0)


def item(cmd: int, p1: float, n: float, e: float) -> FenceItem:
    g = to_geo(HOME, (n, e, 0.0))
    return FenceItem(cmd, p1, g.lat_deg, g.lon_deg)


def square(cmd: int, half: float) -> list[FenceItem]:
    return [item(cmd, 4, n, e) for n, e in ((-half, -half), (-half, half), (half, half),
                                            (half, -half))]


def test_cylinder_around_home():
    """Geofence::isCloserThanMaxDistToHome / isBelowMaxAltitude (0 = off)."""
    p = GeofenceParams(gf_max_hor_dist_m=10.0, gf_max_ver_dist_m=5.0)
    assert not check((6.0, 7.0, -4.0), ORIGIN, (), p).breached
    r = check((8.0, 7.0, -4.0), ORIGIN, (), p)
    assert r.breached and r.reason == "Maximum distance from home reached (10.00000)"
    assert check((0.0, 0.0, -5.5), ORIGIN, (), p).breached
    assert check((0.0, 2.0, -7.0), (0.0, 2.0, -3.0), (), p).breached is False   # above home
    assert not check((500.0, 0.0, -500.0), ORIGIN, (), GeofenceParams()).breached
    assert not check((500.0, 0.0, -500.0), None, (), p).breached              # no home yet


def test_polygon_inclusion_and_exclusion():
    """Geofence::insidePolygon (PNPOLY) via checkPointAgainstPolygonCircle."""
    fence = fence_from_items(square(mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 20.0), HOME)
    p = GeofenceParams()
    assert not check((19.0, -19.0, -3.0), ORIGIN, fence, p).breached
    assert check((21.0, 0.0, -3.0), ORIGIN, fence, p).breached
    hole = fence + fence_from_items(square(mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, 5.0),
                                    HOME)
    assert check((1.0, 1.0, -3.0), ORIGIN, hole, p).breached
    assert not check((10.0, 1.0, -3.0), ORIGIN, hole, p).breached


def test_circles():
    """Geofence::insideCircle."""
    fence = fence_from_items([item(mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 15.0, 5.0, 0.0),
                              item(mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 2.0, 5.0, 5.0)], HOME)
    p = GeofenceParams()
    assert not check((5.0, -14.0, 0.0), ORIGIN, fence, p).breached
    assert check((5.0, -15.5, 0.0), ORIGIN, fence, p).breached
    assert check((5.0, 5.5, 0.0), ORIGIN, fence, p).breached


def test_bad_plans_are_rejected():
    with pytest.raises(FenceError) as err:
        fence_from_items(square(mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 5.0)[:3], HOME)
    assert err.value.result == mav.MAV_MISSION_INVALID_PARAM1
    with pytest.raises(FenceError):
        fence_from_items([FenceItem(mav.MAV_CMD_NAV_WAYPOINT, 0, 47.0, 8.0)], HOME)
    with pytest.raises(FenceError):
        fence_from_items([item(mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, -1.0, 0, 0)], HOME)
    with pytest.raises(FenceError):
        fence_from_items([FenceItem(mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 5, 95.0, 8.0)], HOME)
    ret = item(mav.MAV_CMD_NAV_FENCE_RETURN_POINT, 0, 0, 0)
    assert fence_from_items([ret], HOME) == ()
