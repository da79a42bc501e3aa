"""PX4 flight modes and the MAVLink numbers the commander uses (see MAVLINK-INTEROP.md)."""

from __future__ import annotations

from enum import Enum, IntEnum

from bridge.modes import LandedState

__all__ = ["Cmd", "LandedState", "Px4Mode", "Result"]


class Px4Mode(Enum):
    """PX4 (main, sub) custom modes; custom_mode = sub << 24 | main << 16."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    AUTO_READY = (4, 1)
    TAKEOFF = (4, 2)
    HOLD = (4, 3)          # AUTO.LOITER
    MISSION = (4, 4)
    RTL = (4, 5)
    LAND = (4, 6)
    ACRO = (5, 0)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (sub << 24) | (main << 16)

    @classmethod
    def from_custom(cls, custom_mode: int) -> Px4Mode | None:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        for m in cls:
            if m.value == (main, sub) or (m.value[1] == 0 and m.value[0] == main and main != 4):
                return m
        return None


class Cmd(IntEnum):
    """MAV_CMD values."""

    NAV_WAYPOINT = 16
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_CHANGE_SPEED = 178
    DO_SET_MODE = 176
    COMPONENT_ARM_DISARM = 400
    SET_MESSAGE_INTERVAL = 511


class Result(IntEnum):
    """MAV_RESULT values."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6


MAV_MODE_FLAG_CUSTOM = 1
MAV_MODE_FLAG_ARMED = 128
MAV_AUTOPILOT_INVALID = 8
MAV_TYPE_GCS = 6
FRAME_LOCAL_NED = 1
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
TYPE_MASK_PVA_YAW_RATE = 0          # position, velocity, acceleration, yaw and yaw rate used
SENSOR_GYRO, SENSOR_ACCEL, SENSOR_MAG, SENSOR_GPS = 0x1, 0x2, 0x4, 0x20
SENSOR_PREARM = 0x10000000
HEALTH_REQUIRED = SENSOR_GYRO | SENSOR_ACCEL
FORCE_DISARM_MAGIC = 21196.0

# message ids for SET_MESSAGE_INTERVAL
MSG_LOCAL_POSITION_NED = 32
MSG_GLOBAL_POSITION_INT = 33
MSG_POSITION_TARGET_LOCAL_NED = 85
MSG_EXTENDED_SYS_STATE = 245
MSG_SYS_STATUS = 1
