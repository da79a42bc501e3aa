"""COMMAND_LONG / COMMAND_INT handling with PX4's results, one handler per MAV_CMD.

Unused params arrive as NaN, so every handler checks finiteness before using a value.
Handlers return a MAV_RESULT and change state only through the owner concerned (commander for
arming and modes, navigator for takeoff and reposition, mission, parameters); they may queue
messages (REQUEST_MESSAGE answers) that go out before the COMMAND_ACK, as PX4 sends them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mav

from bridge.core import Core
from bridge.geo import to_geo, to_ned, valid_latlon
from bridge.modes import FlightMode, LandedState, mode_from_set_mode_params
from bridge.streams import BUILDERS
from bridge.topics import Command

ACCEPTED = mav.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mav.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mav.MAV_RESULT_DENIED
UNSUPPORTED = mav.MAV_RESULT_UNSUPPORTED
FAILED = mav.MAV_RESULT_FAILED

FORCE_MAGIC = 21196
HOME_POSITION_ID = mav.MAVLINK_MSG_ID_HOME_POSITION
AUTOPILOT_VERSION_ID = mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION
FRAME_GLOBAL = (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT)          # AMSL altitude
FRAME_GLOBAL_RELATIVE = (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                         mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)          # above home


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


def request_mode(v: Core, mode: FlightMode) -> bool:
    """A client asks for ``mode``: True when accepted (repeats are harmless)."""
    cmdr = v.commander
    if mode is cmdr.mode:
        return True
    if cmdr.check_mode(mode, offboard_live=v.offboard_live(),
                       mission_valid=v.mission.valid) is not None:
        return False
    if mode is FlightMode.TAKEOFF:
        v.navigator.takeoff(None, None, None, None)
        return True
    cmdr.set_mode(mode)
    return True


def _mode_result(v: Core, mode: FlightMode) -> int:
    return ACCEPTED if request_mode(v, mode) else TEMPORARILY_REJECTED


def _alt_amsl(v: Core, cmd: Command, z: float | None) -> float | None:
    if z is None:
        return None
    if cmd.frame in FRAME_GLOBAL_RELATIVE:
        return v.home_geo().alt_m + z
    return z


def arm_disarm(v: Core, cmd: Command) -> int:
    p1, p2 = cmd.p(1), cmd.p(2)
    if p1 is None or p1 not in (0.0, 1.0):
        return DENIED
    force = p2 is not None and round(p2) == FORCE_MAGIC
    cmdr = v.commander
    err = cmdr.arm(force, offboard_live=v.offboard_live(), mission_valid=v.mission.valid) \
        if p1 == 1.0 else cmdr.disarm(force)
    return ACCEPTED if err is None else TEMPORARILY_REJECTED


def set_mode(v: Core, cmd: Command) -> int:
    mode = mode_from_set_mode_params(*cmd.params[:3])
    if mode is None:
        return DENIED
    return _mode_result(v, mode)


def takeoff(v: Core, cmd: Command) -> int:
    cmdr = v.commander
    if not cmdr.ready:
        return TEMPORARILY_REJECTED
    if cmdr.landed is not LandedState.ON_GROUND and cmdr.mode is FlightMode.TAKEOFF:
        return ACCEPTED                  # repeat while climbing
    lat, lon = cmd.p(5), cmd.p(6)
    if lat is not None and lon is not None and not valid_latlon(lat, lon):
        return DENIED
    yaw = cmd.p(4)
    if yaw is not None:
        yaw = math.radians(yaw)
    alt = _alt_amsl(v, cmd, cmd.p(7))
    err = v.navigator.takeoff(alt, lat, lon, yaw)
    return ACCEPTED if err is None else DENIED


def land(v: Core, cmd: Command) -> int:
    return _mode_result(v, FlightMode.LAND)


def rtl(v: Core, cmd: Command) -> int:
    return _mode_result(v, FlightMode.RTL)


def loiter(v: Core, cmd: Command) -> int:
    return _mode_result(v, FlightMode.HOLD)


def mission_start(v: Core, cmd: Command) -> int:
    first = cmd.p(1)
    if first is not None and 0 <= first < len(v.mission.items):
        v.mission.set_current(int(first))
    return _mode_result(v, FlightMode.MISSION)


def set_mission_current(v: Core, cmd: Command) -> int:
    seq = cmd.p(1)
    if seq is None or not 0 <= seq < max(1, len(v.mission.items)):
        return DENIED
    v.mission.set_current(int(seq))
    return ACCEPTED


def reposition(v: Core, cmd: Command) -> int:
    """DO_REPOSITION (192): p1 speed (-1 default), p2 flags, p4 yaw [rad], p5/6 lat/lon, p7 alt."""
    if not v.commander.armed or v.commander.landed is LandedState.ON_GROUND:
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
    v.navigator.goto(goal, yaw, speed)
    return ACCEPTED


def to_geo_point(v: Core) -> tuple[float, float, float]:
    g = to_geo(v.setup.home, v.est.pos_ned_m)
    return (g.lat_deg, g.lon_deg, g.alt_m)


def request_message(v: Core, cmd: Command) -> int:
    """MavlinkReceiver::handle_request_message_command: any message with a stream is sent once
    (before the ACK), anything else is DENIED."""
    msgid = cmd.p(1)
    if msgid is None or msgid != int(msgid) or int(msgid) not in BUILDERS:
        return DENIED
    if int(msgid) == HOME_POSITION_ID and not v.commander.ready:
        return TEMPORARILY_REJECTED              # no home before the vehicle is initialised
    v.outbox.request_stream(cmd.link, int(msgid), None)
    return ACCEPTED


def request_autopilot_version(v: Core, cmd: Command) -> int:
    if cmd.p(1) is not None and cmd.p(1) != 1.0:
        return ACCEPTED
    v.outbox.request_stream(cmd.link, AUTOPILOT_VERSION_ID, None)
    return ACCEPTED


def get_home(v: Core, cmd: Command) -> int:
    if not v.commander.ready:
        return TEMPORARILY_REJECTED
    v.outbox.request_stream(cmd.link, HOME_POSITION_ID, None)
    return ACCEPTED


def set_message_interval(v: Core, cmd: Command) -> int:
    """PX4 MavlinkReceiver::set_message_interval: interval < 0 stops the stream, 0 restores the
    link mode's default, else the interval [us]; a message without a stream is FAILED.
    Unlike PX4 the HEARTBEAT rate may be set too (test clients watch every mode change).
    Non-finite values or an interval over 100 s are refused as bad input (DENIED)."""
    msgid, interval = cmd.p(1), cmd.p(2)
    if msgid is None or interval is None or not 0 <= msgid < 1 << 24 or interval > 1e8:
        return DENIED
    mid = round(msgid)
    if mid not in BUILDERS:
        return FAILED
    v.outbox.request_stream(cmd.link, mid, -1.0 if interval < 0 else interval)
    return ACCEPTED


def get_message_interval(v: Core, cmd: Command) -> int:
    """MAV_CMD_GET_MESSAGE_INTERVAL: MESSAGE_INTERVAL with the link's interval [us] (0 when
    not streamed), then the ACK (MavlinkReceiver::get_message_interval)."""
    msgid = cmd.p(1)
    if msgid is None or not 0 <= msgid < 1 << 24:
        return DENIED
    v.outbox.query_stream(cmd.link, round(msgid))
    return ACCEPTED


def change_speed(v: Core, cmd: Command) -> int:
    speed = cmd.p(2)
    if speed is None or not 0.0 < speed <= 20.0:
        return DENIED
    store = v.parameters.params
    store.set(store.index["MPC_XY_CRUISE"], speed)
    return ACCEPTED


def inject_failure(v: Core, cmd: Command) -> int:
    """MAV_CMD_INJECT_FAILURE (PX4 FailureInjector): motors off / ok, only with SYS_FAILURE_EN;
    instance 0 = every motor. Other units and types are UNSUPPORTED."""
    if int(v.param("SYS_FAILURE_EN")) != 1:
        v.outbox.statustext(mav.MAV_SEVERITY_CRITICAL, "Failure injection disabled")
        return DENIED
    unit, kind, instance = cmd.p(1), cmd.p(2), cmd.p(3)
    if unit is None or kind is None or round(unit) != mav.FAILURE_UNIT_SYSTEM_MOTOR \
            or round(kind) not in (mav.FAILURE_TYPE_OK, mav.FAILURE_TYPE_OFF):
        return UNSUPPORTED
    which = round(instance) if instance is not None else 0
    if not 0 <= which <= 4:
        return DENIED
    for rotor in (1, 2, 3, 4) if which == 0 else (which,):
        v.sim.set_rotor_failed(rotor, round(kind) == mav.FAILURE_TYPE_OFF)
    v.outbox.statustext(mav.MAV_SEVERITY_WARNING, f"CMD_INJECT_FAILURE, motor {which} "
                        f"{'off' if round(kind) == mav.FAILURE_TYPE_OFF else 'ok'}")
    return ACCEPTED


HANDLERS: dict[int, Callable[[Core, Command], int]] = {
    mav.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    mav.MAV_CMD_DO_SET_MODE: set_mode,
    mav.MAV_CMD_NAV_TAKEOFF: takeoff,
    mav.MAV_CMD_NAV_LAND: land,
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: rtl,
    mav.MAV_CMD_NAV_LOITER_UNLIM: loiter,
    mav.MAV_CMD_DO_REPOSITION: reposition,
    mav.MAV_CMD_MISSION_START: mission_start,
    mav.MAV_CMD_DO_SET_MISSION_CURRENT: set_mission_current,
    mav.MAV_CMD_REQUEST_MESSAGE: request_message,
    mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: request_autopilot_version,
    mav.MAV_CMD_GET_HOME_POSITION: get_home,
    mav.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval,
    mav.MAV_CMD_GET_MESSAGE_INTERVAL: get_message_interval,
    mav.MAV_CMD_DO_CHANGE_SPEED: change_speed,
    mav.MAV_CMD_INJECT_FAILURE: inject_failure,
}


def execute(v: Core, cmd: Command) -> int:
    """Run ``cmd`` and return its MAV_RESULT (UNSUPPORTED for unknown commands)."""
    handler = HANDLERS.get(cmd.command)
    if handler is None:
        v.stats["cmd_unsupported"] += 1
        return UNSUPPORTED
    return handler(v, cmd)
