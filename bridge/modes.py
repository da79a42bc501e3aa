"""The PX4 mode codec (the one in the project) and the vehicle's mode state machine.

PX4 packs its mode into HEARTBEAT.custom_mode as ``main << 16 | sub << 24``
(px4_custom_mode.h); base_mode carries MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, SAFETY_ARMED and the
flags of the mode's family. ``encode``/``decode`` and the name tables below are used by the
vehicle, the GCS commander (tools/fly), the MQTT bridge, the log tools and the tests.
"""

from __future__ import annotations

import math
from enum import Enum, IntEnum
from types import MappingProxyType

from pymavlink.dialects.v20 import common as mav


class MainMode(IntEnum):
    """PX4 ``PX4_CUSTOM_MAIN_MODE``."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8
    SIMPLE = 9
    TERMINATION = 10


class AutoSub(IntEnum):
    """PX4 ``PX4_CUSTOM_SUB_MODE_AUTO``."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    RTGS = 7
    FOLLOW_TARGET = 8
    PRECLAND = 9
    VTOL_TAKEOFF = 10


class PosctlSub(IntEnum):
    """PX4 ``PX4_CUSTOM_SUB_MODE_POSCTL``."""

    POSCTL = 0
    ORBIT = 1
    SLOW = 2


def encode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode of a PX4 (main, sub) mode."""
    return (int(main) & 0xFF) << 16 | (int(sub) & 0xFF) << 24


def decode(custom_mode: int) -> tuple[int, int]:
    """PX4 (main, sub) of a HEARTBEAT.custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


# names as PX4's commander shows them
PX4_MAIN: MappingProxyType[int, str] = MappingProxyType({m.value: m.name for m in MainMode})
PX4_AUTO_SUB: MappingProxyType[int, str] = MappingProxyType(
    {s.value: f"AUTO.{s.name}" for s in AutoSub})
PX4_POSCTL_SUB: MappingProxyType[int, str] = MappingProxyType(
    {s.value: f"POSCTL.{s.name}" for s in PosctlSub if s.value})


def px4_mode_name(custom_mode: int) -> str:
    """PX4 mode name of a HEARTBEAT ``custom_mode`` (``AUTO.LOITER``, ``OFFBOARD`` ...)."""
    main, sub = decode(custom_mode)
    if main == MainMode.AUTO and sub:
        return PX4_AUTO_SUB.get(sub, f"AUTO.{sub}")
    if main == MainMode.POSCTL and sub in PX4_POSCTL_SUB:
        return PX4_POSCTL_SUB[sub]
    return PX4_MAIN.get(main, f"PX4({main}.{sub})")


def px4_custom_mode(name: str) -> int:
    """Inverse of :func:`px4_mode_name`: ``custom_mode`` for a PX4 mode name."""
    for sub, sub_name in PX4_AUTO_SUB.items():
        if sub_name == name:
            return encode(MainMode.AUTO, sub)
    for sub, sub_name in PX4_POSCTL_SUB.items():
        if sub_name == name:
            return encode(MainMode.POSCTL, sub)
    for main, main_name in PX4_MAIN.items():
        if main_name == name:
            return encode(main)
    raise ValueError(f"unknown PX4 mode {name!r}")


# base_mode flags (MAV_MODE_FLAG)
CUSTOM_MODE_ENABLED = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
TEST_ENABLED = mav.MAV_MODE_FLAG_TEST_ENABLED
AUTO_ENABLED = mav.MAV_MODE_FLAG_AUTO_ENABLED
GUIDED_ENABLED = mav.MAV_MODE_FLAG_GUIDED_ENABLED
STABILIZE_ENABLED = mav.MAV_MODE_FLAG_STABILIZE_ENABLED
HIL_ENABLED = mav.MAV_MODE_FLAG_HIL_ENABLED
MANUAL_INPUT_ENABLED = mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
SAFETY_ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED


def base_mode(main: int, armed: bool, attitude_controlled: bool = True) -> int:
    """HEARTBEAT.base_mode as PX4's HEARTBEAT stream builds it from vehicle_control_mode
    (mode_util::getVehicleControlMode): AUTO modes auto|guided|stabilize, OFFBOARD stabilize
    only when the attitude is controlled (not for body rates), manual modes manual input
    (+ stabilize but in ACRO)."""
    flags = CUSTOM_MODE_ENABLED
    if main == MainMode.AUTO:
        flags |= AUTO_ENABLED | GUIDED_ENABLED | STABILIZE_ENABLED
    elif main == MainMode.OFFBOARD:
        flags |= STABILIZE_ENABLED if attitude_controlled else 0
    elif main == MainMode.ACRO:
        flags |= MANUAL_INPUT_ENABLED
    else:
        flags |= MANUAL_INPUT_ENABLED | STABILIZE_ENABLED
    return flags | (SAFETY_ARMED if armed else 0)


class FlightMode(Enum):
    """The modes this vehicle flies, valued by PX4 (main, sub)."""

    HOLD = (MainMode.AUTO, AutoSub.LOITER)          # PX4 AUTO.LOITER, MAVSDK "HOLD"
    TAKEOFF = (MainMode.AUTO, AutoSub.TAKEOFF)
    MISSION = (MainMode.AUTO, AutoSub.MISSION)
    RTL = (MainMode.AUTO, AutoSub.RTL)
    LAND = (MainMode.AUTO, AutoSub.LAND)
    OFFBOARD = (MainMode.OFFBOARD, 0)
    POSCTL = (MainMode.POSCTL, 0)                   # accepted, flown as HOLD (no sticks)
    TERMINATION = (MainMode.TERMINATION, 0)         # failsafe only (motors off), not selectable

    @property
    def main(self) -> int:
        return int(self.value[0])

    @property
    def sub(self) -> int:
        return int(self.value[1])

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode (``main << 16 | sub << 24``)."""
        return encode(self.main, self.sub)

    @property
    def px4_name(self) -> str:
        """The name QGroundControl/MAVProxy show (``AUTO.LOITER`` ...)."""
        return px4_mode_name(self.custom_mode)

    def base_mode(self, armed: bool, attitude_controlled: bool = True) -> int:
        """HEARTBEAT.base_mode for this mode, armed or not."""
        return base_mode(self.main, armed, attitude_controlled)


_BY_MAIN_SUB = {(m.main, m.sub): m for m in FlightMode}


def decode_custom_mode(custom_mode: int) -> FlightMode | None:
    """FlightMode of a HEARTBEAT custom_mode, or None when this vehicle does not fly it."""
    return mode_from_main_sub(*decode(custom_mode))


def mode_from_main_sub(main: int, sub: int) -> FlightMode | None:
    """FlightMode of a PX4 (main, sub) pair; sub is ignored outside AUTO."""
    if main != MainMode.AUTO:
        sub = 0
    return _BY_MAIN_SUB.get((main, sub))


def mode_from_set_mode_params(p1: float, p2: float, p3: float) -> FlightMode | None:
    """DO_SET_MODE params (base mode, main, sub, each read as uint8) to a FlightMode.

    None when the params are not finite, the custom-mode flag is missing or the mode is unknown.
    """
    if not all(math.isfinite(p) for p in (p1, p2)):
        return None
    p3 = p3 if math.isfinite(p3) else 0.0
    if not 0 <= p1 < 256 or not 0 <= p2 < 256 or not 0 <= p3 < 256:
        return None
    if not int(p1) & CUSTOM_MODE_ENABLED:
        return None
    return mode_from_main_sub(int(p2), int(p3))


class LandedState(IntEnum):
    """MAV_LANDED_STATE (EXTENDED_SYS_STATE.landed_state; MAVSDK's only in_air source)."""

    UNDEFINED = mav.MAV_LANDED_STATE_UNDEFINED
    ON_GROUND = mav.MAV_LANDED_STATE_ON_GROUND
    IN_AIR = mav.MAV_LANDED_STATE_IN_AIR
    TAKEOFF = mav.MAV_LANDED_STATE_TAKEOFF
    LANDING = mav.MAV_LANDED_STATE_LANDING


class Refusal(Enum):
    """Why a mode change request was refused (STATUSTEXT wording)."""

    NO_OFFBOARD_STREAM = "Offboard: no setpoint stream"
    NO_MISSION = "Mission: no valid mission"
    NO_HOME = "RTL: no home position"
    NOT_FLYABLE = "Mode not available"


def can_run(mode: FlightMode, *, offboard_live: bool, mission_valid: bool, home_valid: bool
            ) -> Refusal | None:
    """None when ``mode``'s requirements hold, else the one that does not (PX4
    mode_util::getModeRequirements: OFFBOARD needs the offboard signal, MISSION a valid
    mission, RTL a home position; position and attitude are always valid here)."""
    if mode is FlightMode.OFFBOARD and not offboard_live:
        return Refusal.NO_OFFBOARD_STREAM
    if mode is FlightMode.MISSION and not mission_valid:
        return Refusal.NO_MISSION
    if mode is FlightMode.RTL and not home_valid:
        return Refusal.NO_HOME
    return None


PREVENTS_ARMING = frozenset({FlightMode.LAND, FlightMode.RTL})   # mode_req_prevent_arming


def check_transition(target: FlightMode, *, armed: bool, offboard_live: bool,
                     mission_valid: bool, home_valid: bool) -> Refusal | None:
    """None when a user may switch to ``target`` now, else why not.

    PX4 UserModeIntention::change: always allowed while disarmed (arming then checks that the
    mode can run); armed, only when the mode can run; LAND is always allowed (Commander's
    DO_SET_MODE forces it, the emergency mode). Only the failsafe terminates.
    """
    if target is FlightMode.TERMINATION:
        return Refusal.NOT_FLYABLE
    if not armed or target is FlightMode.LAND:
        return None
    return can_run(target, offboard_live=offboard_live, mission_valid=mission_valid,
                   home_valid=home_valid)
