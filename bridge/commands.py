"""COMMAND_LONG / COMMAND_INT handling with PX4's results, one handler per MAV_CMD.

Unused params arrive as NaN, so every handler checks finiteness before using a value.
Handlers return a MAV_RESULT; they may queue messages (REQUEST_MESSAGE answers) that go out
before the COMMAND_ACK, as PX4 sends them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

from bridge.geo import to_ned, valid_latlon
from bridge.modes import FlightMode, LandedState, mode_from_set_mode_params

if TYPE_CHECKING:
    from bridge.vehicle import Vehicle

ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4

FORCE_MAGIC = 21196
HOME_POSITION_ID = 242
FRAME_GLOBAL = (0, 5)                  # AMSL altitude
FRAME_GLOBAL_RELATIVE = (3, 6)         # altitude above home


class Command(NamedTuple):
    """A command normalised from COMMAND_LONG or COMMAND_INT (x/y already degrees)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None                  # COMMAND_INT frame; None for COMMAND_LONG
    link: int

    def p(self, i: int) -> float | None:
        """Param ``i`` (1-based) or None when NaN/inf."""
        v = self.params[i - 1]
        return v if math.isfinite(v) else None


def from_long(msg: Any, link: int) -> Command:
    ps = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
    return Command(int(msg.command), tuple(float(p) for p in ps), None, link)  # type: ignore


def from_int(msg: Any, link: int) -> Command:
    frame = int(msg.frame)
    if frame in FRAME_GLOBAL + FRAME_GLOBAL_RELATIVE:
        x, y = msg.x * 1e-7, msg.y * 1e-7
    else:
        x, y = float(msg.x), float(msg.y)
    if int(msg.x) == 0x7FFFFFFF:         # INT32_MAX = unused
        x = math.nan
    if int(msg.y) == 0x7FFFFFFF:
        y = math.nan
    ps = (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z)
    return Command(int(msg.command), tuple(float(p) for p in ps), frame, link)  # type: ignore


def _alt_amsl(v: Vehicle, cmd: Command, z: float | None) -> float | None:
    if z is None:
        return None
    if cmd.frame in FRAME_GLOBAL_RELATIVE:
        return v.home_geo().alt_m + z
    return z


def arm_disarm(v: Vehicle, cmd: Command) -> int:
    p1, p2 = cmd.p(1), cmd.p(2)
    if p1 is None or p1 not in (0.0, 1.0):
        return DENIED
    force = p2 is not None and round(p2) == FORCE_MAGIC
    err = v.arm(force) if p1 == 1.0 else v.disarm(force)
    return ACCEPTED if err is None else TEMPORARILY_REJECTED


def set_mode(v: Vehicle, cmd: Command) -> int:
    mode = mode_from_set_mode_params(*cmd.params[:3])
    if mode is None:
        return DENIED
    return ACCEPTED if v.request_mode(mode) is None else TEMPORARILY_REJECTED


def takeoff(v: Vehicle, cmd: Command) -> int:
    if not v.ready:
        return TEMPORARILY_REJECTED
    if v.landed is not LandedState.ON_GROUND and v.mode is FlightMode.TAKEOFF:
        return ACCEPTED                  # repeat while climbing
    lat, lon = cmd.p(5), cmd.p(6)
    if lat is not None and lon is not None and not valid_latlon(lat, lon):
        return DENIED
    yaw = cmd.p(4)
    if yaw is not None:
        yaw = math.radians(yaw)
    alt = _alt_amsl(v, cmd, cmd.p(7))
    err = v.takeoff(alt, lat, lon, yaw)
    return ACCEPTED if err is None else DENIED


def land(v: Vehicle, cmd: Command) -> int:
    return ACCEPTED if v.request_mode(FlightMode.LAND) is None else TEMPORARILY_REJECTED


def rtl(v: Vehicle, cmd: Command) -> int:
    return ACCEPTED if v.request_mode(FlightMode.RTL) is None else TEMPORARILY_REJECTED


def loiter(v: Vehicle, cmd: Command) -> int:
    return ACCEPTED if v.request_mode(FlightMode.HOLD) is None else TEMPORARILY_REJECTED


def mission_start(v: Vehicle, cmd: Command) -> int:
    first = cmd.p(1)
    if first is not None and 0 <= first < len(v.mission.items):
        v.mission.set_current(int(first))
    return ACCEPTED if v.request_mode(FlightMode.MISSION) is None else TEMPORARILY_REJECTED


def set_mission_current(v: Vehicle, cmd: Command) -> int:
    seq = cmd.p(1)
    if seq is None or not 0 <= seq < max(1, len(v.mission.items)):
        return DENIED
    v.mission.set_current(int(seq))
    return ACCEPTED


def reposition(v: Vehicle, cmd: Command) -> int:
    """DO_REPOSITION (192): p1 speed (-1 default), p2 flags, p4 yaw [rad], p5/6 lat/lon, p7 alt."""
    if not v.armed or v.landed is LandedState.ON_GROUND:
        return TEMPORARILY_REJECTED
    lat, lon = cmd.p(5), cmd.p(6)
    est = v.est
    here = to_geo_point(v)
    if (lat is None) != (lon is None) or (lat is not None and not valid_latlon(lat, lon or 0)):
        return DENIED
    lat = here[0] if lat is None else lat
    lon = here[1] if lon is None else lon
    alt = _alt_amsl(v, cmd, cmd.p(7))
    alt = here[2] if alt is None else alt
    goal = to_ned(v.setup.home, lat, lon, alt)
    if math.dist(goal, est.pos_ned_m) > 10_000.0 or -goal[2] > 1000.0:
        return DENIED
    yaw = cmd.p(4)
    if yaw is not None and abs(yaw) > 4 * math.pi:
        return DENIED
    speed = cmd.p(1)
    speed = speed if speed is not None and 0.1 <= speed <= 20.0 else None
    v.goto(goal, yaw, speed)
    return ACCEPTED


def to_geo_point(v: Vehicle) -> tuple[float, float, float]:
    from bridge.geo import to_geo
    g = to_geo(v.setup.home, v.est.pos_ned_m)
    return (g.lat_deg, g.lon_deg, g.alt_m)


def request_message(v: Vehicle, cmd: Command) -> int:
    from bridge.streams import BUILDERS
    msgid = cmd.p(1)
    if msgid is None or msgid != int(msgid) or int(msgid) not in BUILDERS:
        return DENIED
    if int(msgid) == HOME_POSITION_ID and not v.ready:
        return TEMPORARILY_REJECTED              # no home before the vehicle is initialised
    v.request_stream(cmd.link, int(msgid), None)
    return ACCEPTED


def request_autopilot_version(v: Vehicle, cmd: Command) -> int:
    if cmd.p(1) is not None and cmd.p(1) != 1.0:
        return ACCEPTED
    v.request_stream(cmd.link, 148, None)
    return ACCEPTED


def get_home(v: Vehicle, cmd: Command) -> int:
    if not v.ready:
        return TEMPORARILY_REJECTED
    v.request_stream(cmd.link, 242, None)
    return ACCEPTED


def set_message_interval(v: Vehicle, cmd: Command) -> int:
    from bridge.streams import BUILDERS
    msgid, interval = cmd.p(1), cmd.p(2)
    if msgid is None or interval is None or msgid != int(msgid) or int(msgid) not in BUILDERS:
        return DENIED
    if interval != -1 and not 0 <= interval <= 1e8:
        return DENIED
    v.request_stream(cmd.link, int(msgid), interval)
    return ACCEPTED


def change_speed(v: Vehicle, cmd: Command) -> int:
    speed = cmd.p(2)
    if speed is None or not 0.0 < speed <= 20.0:
        return DENIED
    v.params.set(v.params.index["MPC_XY_CRUISE"], speed)
    return ACCEPTED


HANDLERS: dict[int, Callable[[Vehicle, Command], int]] = {
    400: arm_disarm,                # MAV_CMD_COMPONENT_ARM_DISARM
    176: set_mode,                  # MAV_CMD_DO_SET_MODE
    22: takeoff,                    # MAV_CMD_NAV_TAKEOFF
    21: land,                       # MAV_CMD_NAV_LAND
    20: rtl,                        # MAV_CMD_NAV_RETURN_TO_LAUNCH
    17: loiter,                     # MAV_CMD_NAV_LOITER_UNLIM
    192: reposition,                # MAV_CMD_DO_REPOSITION
    300: mission_start,             # MAV_CMD_MISSION_START
    224: set_mission_current,       # MAV_CMD_DO_SET_MISSION_CURRENT
    512: request_message,           # MAV_CMD_REQUEST_MESSAGE
    520: request_autopilot_version,  # MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
    410: get_home,                  # MAV_CMD_GET_HOME_POSITION
    511: set_message_interval,      # MAV_CMD_SET_MESSAGE_INTERVAL
    178: change_speed,              # MAV_CMD_DO_CHANGE_SPEED
}


def execute(v: Vehicle, cmd: Command) -> int:
    """Run ``cmd`` and return its MAV_RESULT (UNSUPPORTED for unknown commands)."""
    handler = HANDLERS.get(cmd.command)
    if handler is None:
        v.stats["cmd_unsupported"] += 1
        return UNSUPPORTED
    return handler(v, cmd)
