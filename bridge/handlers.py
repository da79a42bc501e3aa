"""The receiver: received MAVLink -> typed messages for the owner each one concerns.

Each handler validates its input: malformed or out-of-range fields are ignored (or NACK'd where
the protocol has a NACK) and counted in ``Core.stats``; none may raise. A handler decides
nothing itself: commands go to the command table (the commander and navigator answer them),
setpoints to the offboard input, parameter and mission messages to their owners.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mav

from bridge import commands, paramproto
from bridge.core import Core
from bridge.modes import mode_from_main_sub
from bridge.offboard import Reject, decode_attitude_target, decode_position_target, global_to_local

FTP_NAK = 129
FTP_ERR_UNKNOWN_COMMAND = 9


def _for_us(v: Core, msg: Any, *, component: bool = True) -> bool:
    ts = getattr(msg, "target_system", 0)
    if ts not in (0, v.setup.sysid):
        return False
    if component:
        tc = getattr(msg, "target_component", 0)
        if tc not in (0, v.setup.compid):
            return False
    return True


BROADCAST_COMMANDS = frozenset({mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                                mav.MAV_CMD_REQUEST_PROTOCOL_VERSION})


def command_target_ok(v: Core, command: int, target_system: int, target_component: int
                      ) -> bool:
    """PX4 MavlinkReceiver::evaluate_target_ok: our system id exactly (0 only for the
    broadcast requests, which ignore the component), component ours or 0."""
    if command in BROADCAST_COMMANDS:
        return target_system in (0, v.setup.sysid)
    return target_system == v.setup.sysid and target_component in (0, v.setup.compid)


def on_command(v: Core, msg: Any, link: int) -> None:
    """COMMAND_LONG / COMMAND_INT (handle_message_command_both): a command not for us is
    answered MAV_RESULT_FAILED (no forwarding here), else executed and ACK'd."""
    cmd = commands.from_long(msg, link) if msg.get_type() == "COMMAND_LONG" \
        else commands.from_int(msg, link)
    if not command_target_ok(v, cmd.command, int(msg.target_system),
                             int(msg.target_component)):
        v.stats["not_for_us"] += 1
        v.outbox.send(mav.MAVLink_command_ack_message(
            cmd.command, mav.MAV_RESULT_FAILED, 0, 0, msg.get_srcSystem(),
            msg.get_srcComponent()), link)
        return
    v.stats["rx_command"] += 1
    try:
        result = commands.execute(v, cmd)
    except (ValueError, OverflowError, ArithmeticError):
        v.stats["bad_input"] += 1
        v.stats["bad_command"] += 1
        result = commands.DENIED
    if result == commands.DENIED:                # malformed / out-of-range params: NACK'd
        v.stats["cmd_denied"] += 1
        v.stats["bad_input"] += 1
    v.outbox.send(mav.MAVLink_command_ack_message(cmd.command, result, 0, 0,
                                                  msg.get_srcSystem(), msg.get_srcComponent()),
                  link)


def on_set_mode(v: Core, msg: Any, link: int) -> None:
    """Legacy SET_MODE (11): base_mode + custom_mode; answered with a COMMAND_ACK(176)."""
    if msg.target_system not in (0, v.setup.sysid):
        return
    cm = int(msg.custom_mode)
    mode = mode_from_main_sub((cm >> 16) & 0xFF, (cm >> 24) & 0xFF)
    if mode is None or not int(msg.base_mode) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        v.stats["bad_input"] += 1
        result = commands.DENIED
    else:
        result = commands.ACCEPTED if commands.request_mode(v, mode) \
            else commands.TEMPORARILY_REJECTED
    v.outbox.send(mav.MAVLink_command_ack_message(mav.MAV_CMD_DO_SET_MODE, result, 0, 0,
                                                  msg.get_srcSystem(), msg.get_srcComponent()),
                  link)


def on_position_target(v: Core, msg: Any, link: int) -> None:
    if not _for_us(v, msg):
        v.stats["not_for_us"] += 1
        return
    v.offboard.accept(decode_position_target(msg, v.rx_t_s, v.est.euler_rad),
                      "position_target")


def on_global_target(v: Core, msg: Any, link: int) -> None:
    if not _for_us(v, msg):
        v.stats["not_for_us"] += 1
        return
    local = global_to_local(msg, v.setup.home, v.home_geo().alt_m)
    if isinstance(local, Reject):
        v.offboard.accept(local, "global_target")
        return
    v.offboard.accept(decode_position_target(local, v.rx_t_s, v.est.euler_rad),
                      "global_target")


def on_attitude_target(v: Core, msg: Any, link: int) -> None:
    if not _for_us(v, msg):
        v.stats["not_for_us"] += 1
        return
    v.offboard.accept(decode_attitude_target(msg, v.rx_t_s), "attitude_target")


def on_timesync(v: Core, msg: Any, link: int) -> None:
    if msg.tc1 == 0:
        now_ns = int(v.t * 1e9)
        v.outbox.send(mav.MAVLink_timesync_message(now_ns, msg.ts1), link)


def on_ping(v: Core, msg: Any, link: int) -> None:
    if msg.target_system == 0 and msg.target_component == 0:
        v.outbox.send(mav.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                               msg.get_srcComponent()), link)


def on_ftp(v: Core, msg: Any, link: int) -> None:
    """MAVLink FTP is not offered: NAK every request (MAVProxy then falls back to params)."""
    if msg.target_system not in (0, v.setup.sysid):
        return
    req = bytes(msg.payload)
    if len(req) < 12:
        v.stats["bad_input"] += 1
        return
    payload = bytearray(251)
    payload[0:2] = req[0:2]                       # seq number echoed
    payload[2] = req[2]                           # session
    payload[3] = FTP_NAK                          # opcode
    payload[4] = 1                                # size
    payload[5] = req[3]                           # req_opcode
    payload[12] = FTP_ERR_UNKNOWN_COMMAND
    v.outbox.send(mav.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(),
                                                             msg.get_srcComponent(),
                                                             list(payload)), link)
    v.stats["ftp_nak"] += 1


def _mission(name: str) -> Callable[[Core, Any, int], None]:
    def handler(v: Core, msg: Any, link: int) -> None:
        if not v.mission.for_us(msg):
            v.stats["not_for_us"] += 1
            return
        getattr(v.mission, name)(msg, link)
    return handler


def _params(fn: Callable[[paramproto.Parameters, Any, int], None]
            ) -> Callable[[Core, Any, int], None]:
    def handler(v: Core, msg: Any, link: int) -> None:
        fn(v.parameters, msg, link)
    return handler


def on_heartbeat(v: Core, msg: Any, link: int) -> None:
    """A ground station's HEARTBEAT keeps the GCS link alive (PX4 telemetry_status
    heartbeat_type_gcs -> Commander::dataLinkCheck)."""
    if int(msg.type) == mav.MAV_TYPE_GCS:
        v.commander.safety.gcs_heartbeat(v.clock())


HANDLERS: dict[str, Callable[[Core, Any, int], None]] = {
    "HEARTBEAT": on_heartbeat,
    "COMMAND_LONG": on_command,
    "COMMAND_INT": on_command,
    "SET_MODE": on_set_mode,
    "SET_POSITION_TARGET_LOCAL_NED": on_position_target,
    "SET_ATTITUDE_TARGET": on_attitude_target,
    "SET_POSITION_TARGET_GLOBAL_INT": on_global_target,
    "TIMESYNC": on_timesync,
    "PING": on_ping,
    "FILE_TRANSFER_PROTOCOL": on_ftp,
    "PARAM_REQUEST_LIST": _params(paramproto.on_request_list),
    "PARAM_REQUEST_READ": _params(paramproto.on_request_read),
    "PARAM_SET": _params(paramproto.on_set),
    "MISSION_COUNT": _mission("on_count"),
    "MISSION_ITEM_INT": _mission("on_item"),
    "MISSION_ITEM": _mission("on_item"),
    "MISSION_REQUEST_LIST": _mission("on_request_list"),
    "MISSION_REQUEST_INT": _mission("on_request"),
    "MISSION_REQUEST": _mission("on_request"),
    "MISSION_CLEAR_ALL": _mission("on_clear_all"),
    "MISSION_SET_CURRENT": _mission("on_set_current"),
    "MISSION_ACK": _mission("on_ack"),
}


def dispatch(v: Core, msg: Any, link: int) -> None:
    """Route ``msg`` to its handler; unknown types are ignored, bad ones counted."""
    name = msg.get_type()
    if name == "BAD_DATA":
        v.stats["bad_data"] += 1
        return
    handler = HANDLERS.get(name)
    if handler is None:
        v.stats["ignored"] += 1
        return
    try:
        handler(v, msg, link)
    except (ValueError, TypeError, OverflowError, ArithmeticError, IndexError, KeyError):
        v.stats["bad_input"] += 1
        v.stats[f"bad_{name.lower()}"] += 1


def finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)
