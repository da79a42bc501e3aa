"""Flight-mode names from HEARTBEAT (PX4 and ArduPilot), plus autopilot/vehicle type names.

The MQTT bridge, the log tools and the GCS commander name modes through this module; the PX4
names come from the one PX4 mode codec, ``bridge.modes``. Unknown modes read as pymavlink's
``mode_string_v10`` does.
"""

from __future__ import annotations

from types import MappingProxyType

from pymavlink.dialects.v20 import common as mav

from bridge.modes import PX4_AUTO_SUB, PX4_MAIN, PX4_POSCTL_SUB, px4_custom_mode, px4_mode_name

__all__ = ["ARDUPILOT_MODES", "AUTOPILOT_NAMES", "MAV_TYPE_NAMES", "PX4_AUTO_SUB", "PX4_MAIN",
           "PX4_POSCTL_SUB", "is_vehicle", "mode_name", "px4_custom_mode", "px4_mode_name"]

MAV_AUTOPILOT_ARDUPILOTMEGA = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
MAV_AUTOPILOT_INVALID = mav.MAV_AUTOPILOT_INVALID
MAV_AUTOPILOT_PX4 = mav.MAV_AUTOPILOT_PX4
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MAV_MODE_FLAG_SAFETY_ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED

_COPTER = MappingProxyType({
    0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
    7: "CIRCLE", 8: "POSITION", 9: "LAND", 10: "OF_LOITER", 11: "DRIFT", 13: "SPORT",
    14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD", 17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB",
    20: "GUIDED_NOGPS", 21: "SMART_RTL", 22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG",
    25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL", 28: "TURTLE", 29: "RATE_ACRO",
})
_PLANE = MappingProxyType({
    0: "MANUAL", 1: "CIRCLE", 2: "STABILIZE", 3: "TRAINING", 4: "ACRO", 5: "FBWA", 6: "FBWB",
    7: "CRUISE", 8: "AUTOTUNE", 10: "AUTO", 11: "RTL", 12: "LOITER", 13: "TAKEOFF",
    14: "AVOID_ADSB", 15: "GUIDED", 16: "INITIALISING", 17: "QSTABILIZE", 18: "QHOVER",
    19: "QLOITER", 20: "QLAND", 21: "QRTL", 22: "QAUTOTUNE", 23: "QACRO", 24: "THERMAL",
    25: "LOITERALTQLAND", 26: "AUTOLAND",
})
_ROVER = MappingProxyType({
    0: "MANUAL", 1: "ACRO", 2: "LEARNING", 3: "STEERING", 4: "HOLD", 5: "LOITER", 6: "FOLLOW",
    7: "SIMPLE", 8: "DOCK", 9: "CIRCLE", 10: "AUTO", 11: "RTL", 12: "SMART_RTL", 15: "GUIDED",
    16: "INITIALISING",
})
_TRACKER = MappingProxyType({0: "MANUAL", 1: "STOP", 2: "SCAN", 4: "GUIDED", 10: "AUTO",
                             16: "INITIALISING"})
_SUB = MappingProxyType({0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED",
                         7: "CIRCLE", 9: "SURFACE", 16: "POSHOLD", 19: "MANUAL"})
_BLIMP = MappingProxyType({0: "LAND", 1: "MANUAL", 2: "VELOCITY", 3: "LOITER", 4: "RTL",
                           5: "AUTO", 6: "HOLD"})

# MAV_TYPE -> ArduPilot mode table (as pymavlink's AP_MAV_TYPE_MODE_MAP)
ARDUPILOT_MODES: MappingProxyType[int, MappingProxyType[int, str]] = MappingProxyType({
    **dict.fromkeys((2, 3, 4, 13, 14, 15, 29, 35), _COPTER),   # quad, coax, heli, hexa, ...
    **dict.fromkeys((1, 19, 20, 21), _PLANE),                    # fixed wing, VTOLs
    10: _ROVER, 11: _ROVER, 5: _TRACKER, 12: _SUB, 7: _BLIMP,
})

AUTOPILOT_NAMES: MappingProxyType[int, str] = MappingProxyType({
    0: "generic", 3: "ArduPilot", 8: "none (GCS/companion)", 12: "PX4", 18: "AirRails",
})
MAV_TYPE_NAMES: MappingProxyType[int, str] = MappingProxyType({
    0: "generic", 1: "fixed wing", 2: "quadrotor", 3: "coaxial", 4: "helicopter",
    5: "antenna tracker", 6: "GCS", 7: "airship", 10: "ground rover", 11: "surface boat",
    12: "submarine", 13: "hexarotor", 14: "octorotor", 15: "tricopter", 18: "onboard controller",
    19: "VTOL tailsitter duo", 20: "VTOL tailsitter quad", 21: "VTOL tiltrotor",
    22: "VTOL fixed rotor", 26: "gimbal", 27: "ADS-B", 29: "dodecarotor",
})
NON_VEHICLE_TYPES = frozenset({6, 18, 26, 27})   # GCS, onboard controller, gimbal, ADS-B


def mode_name(autopilot: int, mav_type: int, base_mode: int, custom_mode: int) -> str:
    """Flight mode of a HEARTBEAT as the autopilot names it.

    PX4 by its commander names (``POSCTL``, ``AUTO.MISSION``, ``OFFBOARD``); ArduPilot by its
    mode table for the vehicle type (as pymavlink's ``mode_string_v10``); otherwise
    ``Mode(n)``.
    """
    if autopilot == MAV_AUTOPILOT_PX4:
        return px4_mode_name(custom_mode)
    if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return f"Mode(0x{base_mode:08x})"
    table = ARDUPILOT_MODES.get(mav_type)
    if table is not None and custom_mode in table:
        return table[custom_mode]
    return f"Mode({custom_mode})"


def is_vehicle(autopilot: int, mav_type: int, compid: int) -> bool:
    """True for a vehicle's heartbeat (not a GCS, gimbal, ADS-B or companion)."""
    return (mav_type not in NON_VEHICLE_TYPES and autopilot != MAV_AUTOPILOT_INVALID
            and compid != 154)
