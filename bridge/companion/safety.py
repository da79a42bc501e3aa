"""When flightcore stops streaming: pure decisions on typed inputs.

Stop conditions (each leaves the autopilot to its own failsafe / HOLD; we never command
against it): the estimate is older than a bound, the autopilot link is silent, the position
error exceeds a bound, or someone else switched the autopilot out of OFFBOARD (its heartbeat
no longer shows OFFBOARD after it did, or it ACCEPTED a mode-changing command from another
component, which we see in the router before the next 1 Hz heartbeat).

    check(inputs, limits) -> Stop | None        takeover(cmd_id, mode args) -> bool
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mav

from bridge.modes import FlightMode, mode_from_main_sub


class StopReason(Enum):
    """Why flightcore stopped streaming."""

    STALE_ESTIMATE = "stale estimate"
    LINK_LOST = "autopilot link lost"
    POSITION_ERROR = "position error beyond bound"
    MODE_CHANGED = "autopilot left OFFBOARD"


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """Bounds [s, m]."""

    estimate_timeout_s: float = 0.5
    link_loss_s: float = 1.0
    max_error_m: float = 3.0


class SafetyInputs(NamedTuple):
    """What the monitor looks at, all times on our monotonic clock [s]."""

    now_s: float
    estimate_rx_s: float          # receipt of the oldest part of the current estimate
    link_rx_s: float              # last message of any kind from the autopilot
    pos_error_m: float            # predicted position vs the setpoint [m] (nan: unknown;
                                  # counted only while in control)
    in_control: bool              # the autopilot showed OFFBOARD since we switched
    mode_offboard: bool           # its latest heartbeat shows OFFBOARD
    takeover: str = ""            # a mode change by another component we saw ACCEPTED


class Stop(NamedTuple):
    """A stop decision: the reason and a one-line explanation (fits a STATUSTEXT)."""

    reason: StopReason
    detail: str

    def text(self) -> str:
        return f"{self.reason.value}: {self.detail}"


def check(inp: SafetyInputs, limits: SafetyLimits) -> Stop | None:
    """The first stop condition that holds, in the order link, estimate, mode, error."""
    link_age = inp.now_s - inp.link_rx_s
    est_age = inp.now_s - inp.estimate_rx_s
    # A silent link is noticed first as a stale estimate: when the rest of the link (hundreds
    # of messages a second) has been silent for half as long, it is the link.
    if link_age > limits.link_loss_s or (est_age > limits.estimate_timeout_s
                                         and link_age > 0.5 * limits.estimate_timeout_s):
        return Stop(StopReason.LINK_LOST, f"no message for {link_age:.1f} s")
    if est_age > limits.estimate_timeout_s:
        return Stop(StopReason.STALE_ESTIMATE, f"estimate {est_age * 1000:.0f} ms old")
    if inp.takeover:
        return Stop(StopReason.MODE_CHANGED, inp.takeover)
    if inp.in_control and not inp.mode_offboard:
        return Stop(StopReason.MODE_CHANGED, "heartbeat shows another mode")
    if inp.in_control and math.isfinite(inp.pos_error_m) and \
            inp.pos_error_m > limits.max_error_m:
        return Stop(StopReason.POSITION_ERROR,
                    f"{inp.pos_error_m:.2f} m > {limits.max_error_m:g} m")
    return None


# Commands that move a PX4 multicopter out of OFFBOARD when ACCEPTED (commander's
# handle_command: NAV_* start their navigator mode, DO_SET_MODE selects one).
MODE_COMMANDS = {
    mav.MAV_CMD_NAV_LAND: "LAND", mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: "RTL",
    mav.MAV_CMD_NAV_TAKEOFF: "TAKEOFF", mav.MAV_CMD_NAV_LOITER_UNLIM: "HOLD",
    mav.MAV_CMD_DO_REPOSITION: "HOLD (reposition)", mav.MAV_CMD_MISSION_START: "MISSION",
    mav.MAV_CMD_NAV_VTOL_LAND: "LAND",
}


def takeover(command: int, param2: float, param3: float) -> str:
    """The mode an ACCEPTED command from another component selects ('' if it keeps OFFBOARD)."""
    if command == mav.MAV_CMD_DO_SET_MODE:
        if not (math.isfinite(param2) and math.isfinite(param3)):
            return ""
        mode = mode_from_main_sub(int(param2) & 0xFF, int(param3) & 0xFF)
        if mode is FlightMode.OFFBOARD:
            return ""
        return f"mode {mode.name if mode is not None else 'unknown'} selected by a GCS"
    name = MODE_COMMANDS.get(command)
    return f"{name} commanded by a GCS" if name else ""
