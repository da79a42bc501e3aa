"""MQTT -> MAVLink commands (opt-in ``--commands``): a strict whitelist turned into COMMAND_LONG.

A command is a JSON object ``{"cmd": NAME}`` on ``<prefix>/<sysid>/cmd`` with NAME one of
``arm``, ``disarm``, ``land``, ``rtl``, ``hold``; an optional ``"id"`` (str or int, at most 64
characters) is echoed in the result. Anything else (not JSON, other keys, other names, an unknown
vehicle, a retained message, more than 256 bytes) is rejected with a reason. No force-arm, no
parameters, no setpoints: MQTT is a telemetry path, not a flight-control link.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mav

from bridge.modenames import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4
from bridge.modes import AutoSub, MainMode
from bridge.mqtt_codec import VehicleStatus

MAX_PAYLOAD = 256
NAMES = ("arm", "disarm", "land", "rtl", "hold")
MAV_CMD_COMPONENT_ARM_DISARM = mav.MAV_CMD_COMPONENT_ARM_DISARM
MAV_CMD_NAV_LAND = mav.MAV_CMD_NAV_LAND
MAV_CMD_NAV_RETURN_TO_LAUNCH = mav.MAV_CMD_NAV_RETURN_TO_LAUNCH
MAV_CMD_DO_SET_MODE = mav.MAV_CMD_DO_SET_MODE
PX4_AUTO, PX4_AUTO_LOITER = MainMode.AUTO, AutoSub.LOITER
NAN = math.nan


class CommandRejectedError(ValueError):
    """An MQTT command that is not forwarded; the message is the reason."""


@dataclass(frozen=True, slots=True)
class CommandRequest:
    """A validated command for one vehicle."""

    name: str
    request_id: str | int | None = None


@dataclass(frozen=True, slots=True)
class MavCommand:
    """One COMMAND_LONG: command id and its seven parameters."""

    name: str
    command: int
    params: tuple[float, float, float, float, float, float, float]


def parse_request(payload: bytes, *, retained: bool = False) -> CommandRequest:
    """Validate an MQTT command payload.

    Parameters
    ----------
    payload : bytes
        The MQTT message payload.
    retained : bool
        The message came from the broker's retained store (never acted on: it would replay on
        every reconnect).

    Returns
    -------
    CommandRequest

    Raises
    ------
    CommandRejectedError
        With the reason.
    """
    if retained:
        raise CommandRejectedError("retained command ignored (publish commands without retain)")
    if len(payload) > MAX_PAYLOAD:
        raise CommandRejectedError(f"payload of {len(payload)} bytes > {MAX_PAYLOAD}")
    try:
        obj = json.loads(payload)
    except (ValueError, UnicodeDecodeError):
        raise CommandRejectedError("payload is not JSON") from None
    if not isinstance(obj, dict):
        raise CommandRejectedError('payload must be a JSON object like {"cmd": "land"}')
    extra = sorted(set(obj) - {"cmd", "id"})
    if extra:
        raise CommandRejectedError(f"unexpected key(s) {', '.join(extra)} (only cmd, id)")
    name = obj.get("cmd")
    if not isinstance(name, str) or name not in NAMES:
        raise CommandRejectedError(f"cmd {name!r} not allowed (one of {', '.join(NAMES)})")
    rid = obj.get("id")
    if rid is not None and (isinstance(rid, bool) or not isinstance(rid, str | int)
                            or len(str(rid)) > 64):
        raise CommandRejectedError("id must be a string or integer of at most 64 characters")
    return CommandRequest(name, rid)


def to_mavlink(req: CommandRequest, vehicle: VehicleStatus) -> MavCommand:
    """The COMMAND_LONG for ``req`` on ``vehicle`` (hold depends on the autopilot).

    Raises
    ------
    CommandRejectedError
        When the vehicle's autopilot has no known hold mode.
    """
    z = (0.0,) * 7
    if req.name in ("arm", "disarm"):
        return MavCommand(req.name, MAV_CMD_COMPONENT_ARM_DISARM,
                          (1.0 if req.name == "arm" else 0.0, *z[1:]))
    if req.name == "land":            # NaN position/yaw: land here, keep heading
        return MavCommand(req.name, MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, NAN, NAN, NAN, NAN))
    if req.name == "rtl":
        return MavCommand(req.name, MAV_CMD_NAV_RETURN_TO_LAUNCH, z)
    # hold
    if vehicle.autopilot_id == MAV_AUTOPILOT_PX4:
        return MavCommand(req.name, MAV_CMD_DO_SET_MODE,
                          (1.0, float(PX4_AUTO), float(PX4_AUTO_LOITER), 0.0, 0.0, 0.0, 0.0))
    if vehicle.autopilot_id == MAV_AUTOPILOT_ARDUPILOTMEGA:
        from pymavlink import mavutil
        table = mavutil.mode_mapping_byname(vehicle.vehicle_type_id) or {}
        for mode in ("HOLD", "LOITER"):       # Rover HOLD, Copter/Plane LOITER
            if mode in table:
                return MavCommand(req.name, MAV_CMD_DO_SET_MODE,
                                  (1.0, float(table[mode]), 0.0, 0.0, 0.0, 0.0, 0.0))
    raise CommandRejectedError(f"hold is not known for autopilot {vehicle.autopilot} "
                          f"type {vehicle.vehicle_type}")


def result_payload(t: float, sysid: int, req: CommandRequest | None, accepted: bool,
                   reason: str = "") -> dict[str, Any]:
    """The ``<prefix>/<sysid>/cmd/result`` JSON: forwarded or rejected, and why."""
    out: dict[str, Any] = {"t": round(t, 6), "sysid": sysid,
                           "cmd": req.name if req else None,
                           "id": req.request_id if req else None, "forwarded": accepted}
    if reason:
        out["reason"] = reason
    return out
