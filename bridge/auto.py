"""The multi-phase auto modes: AUTO.RTL and AUTO.MISSION setpoint logic.

RTL (PX4-like): climb to max(RTL_RETURN_ALT, current altitude) above home, fly home at
MPC_XY_CRUISE, descend at MPC_Z_V_AUTO_DN to 2 m, land at MPC_LAND_SPEED. MISSION: fly each
navigation item on a straight segment; an item is reached when the segment is done and the
vehicle is within its acceptance radius (param2, else NAV_ACC_RAD), after its hold time
(param1); started on the ground, the vehicle first climbs vertically (PX4's implicit takeoff).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from bridge.geo import to_ned
from bridge.guidance import Segment
from bridge.mission import DO_CHANGE_SPEED, NAV_LAND, NAV_RTL, NAV_TAKEOFF, MissionItem
from bridge.modes import FlightMode, LandedState
from flightcore.stages import Estimate, PositionTarget

if TYPE_CHECKING:
    from bridge.vehicle import Vehicle

LAND_START_M = 2.0              # RTL: final landing phase starts this high above home [m]


def rtl_target(v: Vehicle, est: Estimate, t: float) -> PositionTarget | None:
    from bridge.vehicle import Phase
    fs = v.fs
    if v.landed is LandedState.ON_GROUND:
        return None
    home = v.home_ned
    if fs.phase is Phase.NONE or fs.segment is None:
        alt = max(v.param("RTL_RETURN_ALT"), home[2] - est.pos_ned_m[2])
        p = est.pos_ned_m
        fs.segment = v.climb_segment(est, t, (p[0], p[1], home[2] - alt),
                                     v.param("MPC_Z_V_AUTO_UP"))
        fs.phase = Phase.CLIMB
    seg = fs.segment
    if seg.done(t):
        end = seg.end
        if fs.phase is Phase.CLIMB:
            fs.segment = _line(v, end, (home[0], home[1], end[2]), t, seg.yaw_rad)
            fs.phase = Phase.RETURN
        elif fs.phase is Phase.RETURN:
            low = home[2] - LAND_START_M
            fs.segment = _line(v, end, (home[0], home[1], max(end[2], low)), t, seg.yaw_rad)
            fs.phase = Phase.DESCEND
        elif fs.phase is Phase.DESCEND:
            fs.segment = Segment(end, (home[0], home[1], home[2] + 0.5),
                                 v.param("MPC_LAND_SPEED"), 1.0, t, seg.yaw_rad)
            fs.phase = Phase.LAND
            v.statustext(6, "RTL: landing")
        seg = fs.segment
    return seg.sample(t)


def _line(v: Vehicle, start: tuple[float, float, float], end: tuple[float, float, float],
          t: float, yaw: float | None) -> Segment:
    from bridge.guidance import line
    return line(start, end, t, speed_xy=v.param("MPC_XY_CRUISE"),
                speed_up=v.param("MPC_Z_V_AUTO_UP"), speed_down=v.param("MPC_Z_V_AUTO_DN"),
                acc_m_s2=v.param("MPC_ACC_HOR"), yaw_rad=yaw)


def mission_enter(v: Vehicle) -> None:
    m = v.mission
    if m.done:
        m.current = 0
        m.done = False
    mission_restart(v)


def mission_restart(v: Vehicle) -> None:
    """Forget the active segment (new mission, new current item)."""
    from bridge.vehicle import Phase
    if v.mode is FlightMode.MISSION:
        v.fs.segment = None
        v.fs.phase = Phase.NONE
        v.fs.extra.pop("hold_until", None)


def item_ned(v: Vehicle, it: MissionItem, est: Estimate) -> tuple[float, float, float]:
    """Local NED of an item's position (lat/lon 0 = here)."""
    origin = v.setup.home
    home_alt = origin.alt_m - v.home_ned[2]
    if it.frame == 1:
        return (it.x * 1e-4, it.y * 1e-4, it.z)
    alt = it.z if it.frame in (0, 5) else home_alt + it.z
    if it.x == 0 and it.y == 0:
        p = est.pos_ned_m
        return (p[0], p[1], origin.alt_m - alt)
    return to_ned(origin, it.lat_deg, it.lon_deg, alt)


def mission_target(v: Vehicle, est: Estimate, t: float) -> PositionTarget | None:
    from bridge.vehicle import Phase
    m = v.mission
    fs = v.fs
    if not m.items:
        return None
    if m.done:
        if v.landed is LandedState.ON_GROUND:
            return None
        if fs.hold is None:
            fs.hold = PositionTarget(est.pos_ned_m, (0.0, 0.0, 0.0), yaw_rad=est.euler_rad[2])
        return fs.hold
    for _ in range(len(m.items)):                 # skip DO items
        it = m.items[m.current]
        if it.is_nav:
            break
        if it.command == DO_CHANGE_SPEED and math.isfinite(it.params[1]) \
                and 0.0 < it.params[1] <= 20.0:
            v.params.set(v.params.index["MPC_XY_CRUISE"], it.params[1])
        if not m.advance():
            return mission_target(v, est, t)
    else:
        return None
    if it.command == NAV_RTL:
        m.reach(it.seq)
        m.advance()
        v.set_mode_internal(FlightMode.RTL)
        return rtl_target(v, est, t)
    if not v.armed:
        return None
    start = fs.segment.sample(t).pos_ned_m if fs.segment is not None else est.pos_ned_m
    assert start is not None
    goal = item_ned(v, it, est)
    if fs.segment is None:
        on_ground = v.landed is LandedState.ON_GROUND
        if on_ground and it.command != NAV_TAKEOFF:
            alt = max(v.param("MIS_TAKEOFF_ALT"), v.home_ned[2] - goal[2])
            fs.segment = Segment(start, (start[0], start[1], v.home_ned[2] - alt),
                                 v.param("MPC_TKO_SPEED"), 2.0, t, est.euler_rad[2])
            fs.phase = Phase.CLIMB
        elif it.command == NAV_TAKEOFF:
            fs.segment = Segment(start, (start[0], start[1], goal[2]),
                                 v.param("MPC_TKO_SPEED"), 2.0, t, est.euler_rad[2])
            fs.phase = Phase.NONE
        elif it.command == NAV_LAND:
            fs.segment = _line(v, start, (goal[0], goal[1], start[2]), t, est.euler_rad[2])
            fs.phase = Phase.RETURN
        else:
            fs.segment = _line(v, start, goal, t, _item_yaw(it, est))
            fs.phase = Phase.NONE
    seg = fs.segment
    if not seg.done(t):
        return seg.sample(t)
    if fs.phase is Phase.CLIMB:                    # implicit takeoff done: now fly the item
        fs.segment = None
        fs.phase = Phase.NONE
        return mission_target(v, est, t)
    if it.command == NAV_LAND:
        if fs.phase is Phase.RETURN:
            e = seg.end
            fs.segment = Segment(e, (e[0], e[1], v.home_ned[2] + 0.5),
                                 v.param("MPC_LAND_SPEED"), 1.0, t, seg.yaw_rad)
            fs.phase = Phase.LAND
            return fs.segment.sample(t)
        if v.landed is LandedState.ON_GROUND:
            m.reach(it.seq)
            m.advance()
            return None
        return seg.sample(t)
    radius = it.params[1] if math.isfinite(it.params[1]) and it.params[1] > 0.0 \
        else v.param("NAV_ACC_RAD")
    if math.dist(est.pos_ned_m, seg.end) > radius:
        return seg.sample(t)
    hold_s = it.params[0] if math.isfinite(it.params[0]) and it.command != NAV_TAKEOFF else 0.0
    until = fs.extra.setdefault("hold_until", t + max(0.0, hold_s))
    if t < until:
        return seg.sample(t)
    fs.extra.pop("hold_until", None)
    m.reach(it.seq)
    hold = seg.sample(t)
    if m.advance():
        fs.segment = None
        return mission_target(v, est, t)
    fs.hold = hold
    v.statustext(6, "Mission finished, loitering")
    return hold


def _item_yaw(it: MissionItem, est: Estimate) -> float | None:
    yaw = it.params[3]
    if math.isfinite(yaw) and abs(yaw) <= 360.0 and it.command == 16:
        return math.radians(yaw)
    return est.euler_rad[2]
