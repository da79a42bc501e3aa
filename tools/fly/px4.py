"""PX4 flight modes and the MAVLink numbers the commander uses (see MAVLINK-INTEROP.md).

The modes are the project's one PX4 mode codec (``bridge.modes``); the numbers are pymavlink's
generated constants.
"""

from __future__ import annotations

from enum import Enum, IntEnum

from pymavlink.dialects.v20 import common as mav

from bridge.modes import AutoSub, LandedState, MainMode, decode, encode

__all__ = ["Cmd", "LandedState", "Px4Mode", "Result"]


class Px4Mode(Enum):
    """PX4 (main, sub) custom modes; custom_mode = sub << 24 | main << 16."""

    MANUAL = (MainMode.MANUAL, 0)
    ALTCTL = (MainMode.ALTCTL, 0)
    POSCTL = (MainMode.POSCTL, 0)
    AUTO_READY = (MainMode.AUTO, AutoSub.READY)
    TAKEOFF = (MainMode.AUTO, AutoSub.TAKEOFF)
    HOLD = (MainMode.AUTO, AutoSub.LOITER)          # AUTO.LOITER
    MISSION = (MainMode.AUTO, AutoSub.MISSION)
    RTL = (MainMode.AUTO, AutoSub.RTL)
    LAND = (MainMode.AUTO, AutoSub.LAND)
    ACRO = (MainMode.ACRO, 0)
    OFFBOARD = (MainMode.OFFBOARD, 0)
    STABILIZED = (MainMode.STABILIZED, 0)

    @property
    def custom_mode(self) -> int:
        return encode(*self.value)

    @classmethod
    def from_custom(cls, custom_mode: int) -> Px4Mode | None:
        main, sub = decode(custom_mode)
        if main != MainMode.AUTO:
            sub = 0
        return _BY_VALUE.get((main, sub))


_BY_VALUE = {(int(m.value[0]), int(m.value[1])): m for m in Px4Mode}


class Cmd(IntEnum):
    """MAV_CMD values."""

    NAV_WAYPOINT = mav.MAV_CMD_NAV_WAYPOINT
    NAV_LAND = mav.MAV_CMD_NAV_LAND
    NAV_TAKEOFF = mav.MAV_CMD_NAV_TAKEOFF
    DO_CHANGE_SPEED = mav.MAV_CMD_DO_CHANGE_SPEED
    DO_SET_MODE = mav.MAV_CMD_DO_SET_MODE
    COMPONENT_ARM_DISARM = mav.MAV_CMD_COMPONENT_ARM_DISARM
    SET_MESSAGE_INTERVAL = mav.MAV_CMD_SET_MESSAGE_INTERVAL


class Result(IntEnum):
    """MAV_RESULT values."""

    ACCEPTED = mav.MAV_RESULT_ACCEPTED
    TEMPORARILY_REJECTED = mav.MAV_RESULT_TEMPORARILY_REJECTED
    DENIED = mav.MAV_RESULT_DENIED
    UNSUPPORTED = mav.MAV_RESULT_UNSUPPORTED
    FAILED = mav.MAV_RESULT_FAILED
    IN_PROGRESS = mav.MAV_RESULT_IN_PROGRESS
    CANCELLED = 6                    # MAV_RESULT_CANCELLED (newer than this pymavlink)


MAV_MODE_FLAG_CUSTOM = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MAV_MODE_FLAG_ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED
MAV_AUTOPILOT_INVALID = mav.MAV_AUTOPILOT_INVALID
MAV_TYPE_GCS = mav.MAV_TYPE_GCS
FRAME_LOCAL_NED = mav.MAV_FRAME_LOCAL_NED
FRAME_GLOBAL_RELATIVE_ALT_INT = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
FRAME_MISSION = mav.MAV_FRAME_MISSION
TYPE_MASK_PVA_YAW_RATE = 0          # position, velocity, acceleration, yaw and yaw rate used
SENSOR_GYRO = mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
SENSOR_ACCEL = mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
SENSOR_MAG = mav.MAV_SYS_STATUS_SENSOR_3D_MAG
SENSOR_GPS = mav.MAV_SYS_STATUS_SENSOR_GPS
SENSOR_PREARM = mav.MAV_SYS_STATUS_PREARM_CHECK
HEALTH_REQUIRED = SENSOR_GYRO | SENSOR_ACCEL
FORCE_DISARM_MAGIC = 21196.0

# message ids for SET_MESSAGE_INTERVAL
MSG_LOCAL_POSITION_NED = mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED
MSG_GLOBAL_POSITION_INT = mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
MSG_POSITION_TARGET_LOCAL_NED = mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED
MSG_EXTENDED_SYS_STATE = mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
MSG_SYS_STATUS = mav.MAVLINK_MSG_ID_SYS_STATUS
