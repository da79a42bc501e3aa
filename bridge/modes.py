"""PX4 flight modes: the custom_mode encoding and the explicit mode state machine.

PX4 packs its mode into HEARTBEAT.custom_mode as ``main << 16 | sub << 24``; base_mode carries
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (1), SAFETY_ARMED (128) and the flags of the mode's family.
"""

from __future__ import annotations

import math
from enum import Enum, IntEnum


class MainMode(IntEnum):
    """PX4 ``PX4_CUSTOM_MAIN_MODE``."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class AutoSub(IntEnum):
    """PX4 ``PX4_CUSTOM_SUB_MODE_AUTO``."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


# base_mode flags (MAV_MODE_FLAG)
CUSTOM_MODE_ENABLED = 1
TEST_ENABLED = 2
AUTO_ENABLED = 4
GUIDED_ENABLED = 8
STABILIZE_ENABLED = 16
HIL_ENABLED = 32
MANUAL_INPUT_ENABLED = 64
SAFETY_ARMED = 128


class FlightMode(Enum):
    """The modes this vehicle flies, valued by PX4 (main, sub)."""

    HOLD = (MainMode.AUTO, AutoSub.LOITER)          # PX4 AUTO.LOITER, MAVSDK "HOLD"
    TAKEOFF = (MainMode.AUTO, AutoSub.TAKEOFF)
    MISSION = (MainMode.AUTO, AutoSub.MISSION)
    RTL = (MainMode.AUTO, AutoSub.RTL)
    LAND = (MainMode.AUTO, AutoSub.LAND)
    OFFBOARD = (MainMode.OFFBOARD, 0)
    POSCTL = (MainMode.POSCTL, 0)                   # accepted, flown as HOLD (no sticks)

    @property
    def main(self) -> int:
        return int(self.value[0])

    @property
    def sub(self) -> int:
        return int(self.value[1])

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode (``main << 16 | sub << 24``)."""
        return (self.main << 16) | (self.sub << 24)

    @property
    def px4_name(self) -> str:
        """The name QGroundControl/MAVProxy show (``AUTO.LOITER`` ...)."""
        if self.main == MainMode.AUTO:
            return f"AUTO.{AutoSub(self.sub).name}"
        return MainMode(self.main).name

    def base_mode(self, armed: bool) -> int:
        """HEARTBEAT.base_mode for this mode, armed or not."""
        flags = CUSTOM_MODE_ENABLED
        if self.main in (MainMode.AUTO, MainMode.OFFBOARD):
            flags |= AUTO_ENABLED | GUIDED_ENABLED | STABILIZE_ENABLED
        elif self.main == MainMode.POSCTL:
            flags |= MANUAL_INPUT_ENABLED | STABILIZE_ENABLED | GUIDED_ENABLED
        else:
            flags |= MANUAL_INPUT_ENABLED | STABILIZE_ENABLED
        return flags | (SAFETY_ARMED if armed else 0)


_BY_MAIN_SUB = {(m.main, m.sub): m for m in FlightMode}


def decode_custom_mode(custom_mode: int) -> FlightMode | None:
    """FlightMode of a HEARTBEAT custom_mode, or None when this vehicle does not fly it."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    return mode_from_main_sub(main, sub)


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

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class Refusal(Enum):
    """Why a mode change request was refused (STATUSTEXT wording)."""

    NO_OFFBOARD_STREAM = "Offboard: no setpoint stream"
    NO_MISSION = "Mission: no valid mission"
    NOT_FLYABLE = "Mode not available"
    LANDED = "Not in air"


def check_transition(target: FlightMode, *, armed: bool, in_air: bool, offboard_live: bool,
                     mission_valid: bool) -> Refusal | None:
    """None when switching to ``target`` is allowed now, else why not (PX4 rules)."""
    if target is FlightMode.OFFBOARD and not offboard_live:
        return Refusal.NO_OFFBOARD_STREAM
    if target is FlightMode.MISSION and not mission_valid:
        return Refusal.NO_MISSION
    if target in (FlightMode.RTL, FlightMode.LAND) and not (armed and in_air):
        return Refusal.LANDED
    return None
