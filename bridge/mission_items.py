"""Mission items as PX4 accepts them (MavlinkMissionManager::parse_mavlink_mission_item).

Position items come in a global frame (GLOBAL, GLOBAL_RELATIVE_ALT and their _INT forms);
items without a position in MAV_FRAME_MISSION. Anything else is UNSUPPORTED(_FRAME), as PX4
answers. Stored in MISSION_ITEM_INT units (x/y degE7 in global frames, raw in MISSION frame).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as mav

C = mav
NAV_WAYPOINT = C.MAV_CMD_NAV_WAYPOINT
NAV_LOITER_UNLIM = C.MAV_CMD_NAV_LOITER_UNLIM
NAV_LOITER_TIME = C.MAV_CMD_NAV_LOITER_TIME
NAV_LOITER_TO_ALT = C.MAV_CMD_NAV_LOITER_TO_ALT
NAV_RTL = C.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_LAND = C.MAV_CMD_NAV_LAND
NAV_TAKEOFF = C.MAV_CMD_NAV_TAKEOFF
NAV_VTOL_TAKEOFF = C.MAV_CMD_NAV_VTOL_TAKEOFF
NAV_VTOL_LAND = C.MAV_CMD_NAV_VTOL_LAND
NAV_DELAY = C.MAV_CMD_NAV_DELAY
DO_JUMP = C.MAV_CMD_DO_JUMP
DO_CHANGE_SPEED = C.MAV_CMD_DO_CHANGE_SPEED

GLOBAL_FRAMES = frozenset({C.MAV_FRAME_GLOBAL, C.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                           C.MAV_FRAME_GLOBAL_INT, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
AMSL_FRAMES = frozenset({C.MAV_FRAME_GLOBAL, C.MAV_FRAME_GLOBAL_INT})

# parse_mavlink_mission_item: commands with a position (global frames) ...
POSITION_COMMANDS = frozenset({
    NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF, NAV_LOITER_TO_ALT,
    C.MAV_CMD_NAV_ROI, C.MAV_CMD_DO_SET_ROI, C.MAV_CMD_DO_SET_ROI_LOCATION, NAV_VTOL_TAKEOFF,
    NAV_VTOL_LAND, C.MAV_CMD_CONDITION_GATE, C.MAV_CMD_NAV_FENCE_RETURN_POINT,
    C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    C.MAV_CMD_NAV_RALLY_POINT})
# ... and without (MAV_FRAME_MISSION)
MISSION_FRAME_COMMANDS = frozenset({
    DO_JUMP, C.MAV_CMD_NAV_ROI, C.MAV_CMD_DO_SET_ROI, C.MAV_CMD_DO_WINCH, C.MAV_CMD_DO_GRIPPER,
    DO_CHANGE_SPEED, C.MAV_CMD_DO_SET_HOME, C.MAV_CMD_DO_LAND_START,
    C.MAV_CMD_DO_TRIGGER_CONTROL, C.MAV_CMD_DO_DIGICAM_CONTROL, C.MAV_CMD_DO_MOUNT_CONFIGURE,
    C.MAV_CMD_DO_MOUNT_CONTROL, C.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
    C.MAV_CMD_SET_CAMERA_FOCUS, C.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
    C.MAV_CMD_IMAGE_START_CAPTURE, C.MAV_CMD_IMAGE_STOP_CAPTURE, C.MAV_CMD_VIDEO_START_CAPTURE,
    C.MAV_CMD_VIDEO_STOP_CAPTURE, C.MAV_CMD_DO_CONTROL_VIDEO, C.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
    C.MAV_CMD_OBLIQUE_SURVEY, C.MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL, C.MAV_CMD_SET_CAMERA_MODE,
    C.MAV_CMD_DO_VTOL_TRANSITION, NAV_DELAY, NAV_RTL, C.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET,
    C.MAV_CMD_DO_SET_ROI_NONE, C.MAV_CMD_CONDITION_DELAY, C.MAV_CMD_CONDITION_DISTANCE,
    C.MAV_CMD_DO_SET_ACTUATOR})
ROI_COMMANDS = frozenset({C.MAV_CMD_NAV_ROI, C.MAV_CMD_DO_SET_ROI})
FENCE_COMMANDS = frozenset({
    C.MAV_CMD_NAV_FENCE_RETURN_POINT, C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION})
# what the navigator flies as a navigation item (the rest is passed over)
NAV_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_LOITER_TO_ALT,
                          NAV_RTL, NAV_LAND, NAV_TAKEOFF, NAV_VTOL_TAKEOFF, NAV_VTOL_LAND,
                          NAV_DELAY})
TAKEOFF_COMMANDS = frozenset({NAV_TAKEOFF, NAV_VTOL_TAKEOFF})
LAND_COMMANDS = frozenset({NAV_LAND, NAV_VTOL_LAND})
MAX_ALT_M = 1e5


class MissionItem(NamedTuple):
    """One stored item, in MISSION_ITEM_INT units (x/y degE7 for global frames)."""

    seq: int
    frame: int
    command: int
    autocontinue: int
    params: tuple[float, float, float, float]
    x: int
    y: int
    z: float

    @property
    def is_nav(self) -> bool:
        return self.command in NAV_COMMANDS

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7


def item_from_msg(msg: Any, seq: int, mission_type: int = mav.MAV_MISSION_TYPE_MISSION
                  ) -> MissionItem | int:
    """A MissionItem from MISSION_ITEM_INT / MISSION_ITEM, or its MAV_MISSION_RESULT error
    (PX4's frame and command tables; non-finite or out-of-range positions are INVALID)."""
    ps = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4))
    frame, command = int(msg.frame), int(msg.command)
    if frame in GLOBAL_FRAMES:
        if command not in POSITION_COMMANDS:
            return mav.MAV_MISSION_UNSUPPORTED
        if command in ROI_COMMANDS and int(ps[0]) not in (mav.MAV_ROI_LOCATION,
                                                          mav.MAV_ROI_NONE):
            return mav.MAV_MISSION_INVALID_PARAM1
    elif frame == mav.MAV_FRAME_MISSION:
        if command not in MISSION_FRAME_COMMANDS:
            return mav.MAV_MISSION_UNSUPPORTED
        if command in ROI_COMMANDS and int(ps[0]) not in (
                mav.MAV_ROI_NONE, mav.MAV_ROI_WPNEXT, mav.MAV_ROI_WPINDEX):
            return mav.MAV_MISSION_INVALID_PARAM1
    else:
        return mav.MAV_MISSION_UNSUPPORTED_FRAME
    fence_or_rally = command in FENCE_COMMANDS or command == mav.MAV_CMD_NAV_RALLY_POINT
    if mission_type == mav.MAV_MISSION_TYPE_MISSION and fence_or_rally:
        return mav.MAV_MISSION_ERROR            # "check that we don't get a wrong item"
    z = float(msg.z)
    if msg.get_type() == "MISSION_ITEM_INT":
        x, y = int(msg.x), int(msg.y)
    else:
        fx, fy = float(msg.x), float(msg.y)
        if not (math.isfinite(fx) and math.isfinite(fy)):
            return mav.MAV_MISSION_INVALID
        scale = 1e7 if frame in GLOBAL_FRAMES else 1.0
        x, y = round(fx * scale), round(fy * scale)
    if frame in GLOBAL_FRAMES:
        if not math.isfinite(z) or abs(z) > MAX_ALT_M:
            return mav.MAV_MISSION_INVALID
        if command not in TAKEOFF_COMMANDS and not (
                abs(x) <= 900_000_000 and abs(y) <= 1_800_000_000 and (x or y)):
            return mav.MAV_MISSION_INVALID
    if command == NAV_LOITER_TIME and not (math.isfinite(ps[0]) and 0 <= ps[0] <= 3600):
        return mav.MAV_MISSION_INVALID
    return MissionItem(seq, frame, command, int(msg.autocontinue), ps, x, y, z)
