"""MAVLink message -> flat JSON, and the derived per-vehicle status (for ``bridge.mqtt``).

A message becomes ``{"t": receive time [unix s], "sysid": .., "compid": .., <fields>}`` with the
fields in XML order: numbers as numbers (float32 as the shortest decimal that is the same
float32), arrays as lists, char arrays as str, and NaN/±inf as ``null`` so that every payload is
strict JSON. A field named like one of the metadata keys
(MANUAL_CONTROL has a ``t``) is published with a trailing underscore (``t_``).

The status of a vehicle is derived from its autopilot's HEARTBEAT: online/lost/offline, armed,
the flight mode by name (PX4 ``AUTO.LOITER`` style, ArduPilot names from pymavlink's tables),
autopilot, vehicle type and system_status.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from bridge.modenames import MAV_AUTOPILOT_INVALID, MAV_MODE_FLAG_SAFETY_ARMED, mode_name

META_KEYS = ("t", "sysid", "compid")



def _clean(value: Any) -> Any:
    """A field value as a JSON-safe Python value (NaN/inf -> None, bytes -> str, arrays -> list)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, int | str):
        return value
    if isinstance(value, bytes | bytearray):
        return bytes(value).split(b"\x00", 1)[0].decode("utf-8", "replace")
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return str(value)


def _f32(x: float) -> float | None:
    """The shortest decimal that is the same float32 (0.1f as 0.1, not 0.10000000149011612)."""
    if not math.isfinite(x):
        return None
    for digits in (6, 7, 8):
        y = float(f"{x:.{digits}g}")
        if _F32.unpack(_F32.pack(y))[0] == x:
            return y
    return x


_F32 = struct.Struct("<f")
_LAYOUT: dict[type, tuple[tuple[str, str, int], ...]] = {}
PLAIN, F32, F32_ARRAY = 0, 1, 2


def _layout(msg: Any) -> tuple[tuple[str, str, int], ...]:
    """(field, JSON key, PLAIN | F32 | F32_ARRAY) per field of the message's class, cached.

    ``fieldtypes`` is in XML order, ``array_lengths`` in wire order (``ordered_fieldnames``).
    """
    cls = type(msg)
    lay = _LAYOUT.get(cls)
    if lay is None:
        names = list(msg.get_fieldnames())
        types = dict(zip(names, getattr(msg, "fieldtypes", ()), strict=False))
        lengths = dict(zip(getattr(msg, "ordered_fieldnames", ()),
                           getattr(msg, "array_lengths", ()), strict=False))
        lay = tuple((n, n + "_" if n in META_KEYS else n,
                     (F32_ARRAY if lengths.get(n) else F32) if types.get(n) == "float"
                     else PLAIN)
                    for n in names)
        _LAYOUT[cls] = lay
    return lay


def message_fields(msg: Any, t: float) -> dict[str, Any]:
    """Flat JSON-ready dict of a decoded pymavlink message received at unix time ``t`` [s].

    Parameters
    ----------
    msg : pymavlink MAVLink_message
        A decoded message (``get_srcSystem``, ``get_srcComponent``, ``get_fieldnames``).
    t : float
        Receive time, seconds since the Unix epoch.

    Returns
    -------
    dict
        ``{"t", "sysid", "compid", <fields in XML order>}``; only JSON-safe values.
    """
    out: dict[str, Any] = {"t": round(t, 6), "sysid": msg.get_srcSystem(),
                           "compid": msg.get_srcComponent()}
    for name, key, kind in _layout(msg):
        v = getattr(msg, name)
        if kind == F32 and isinstance(v, float):
            out[key] = _f32(v)
        elif kind == F32_ARRAY and isinstance(v, list | tuple):
            out[key] = [_f32(float(x)) for x in v]
        else:
            out[key] = _clean(v)
    return out


def encode(payload: dict[str, Any]) -> bytes:
    """Strict JSON (no NaN) as compact ASCII bytes; raises ValueError on a non-finite float."""
    return json.dumps(payload, separators=(",", ":"), allow_nan=False).encode("ascii")


class LinkState(StrEnum):
    """What the bridge knows about a vehicle."""

    ONLINE = "online"          # autopilot heartbeats arriving
    LOST = "lost"              # no autopilot heartbeat for the link timeout (bridge still up)
    OFFLINE = "offline"        # the bridge stopped (or died: the broker's last will)


def _enum_name(enum: str, value: int, strip: str) -> str:
    from pymavlink.dialects.v20 import ardupilotmega as mav
    entry = mav.enums.get(enum, {}).get(value)
    return entry.name.removeprefix(strip) if entry is not None else str(value)


@dataclass(frozen=True, slots=True)
class VehicleStatus:
    """The derived ``<prefix>/<sysid>/status`` of one vehicle (its autopilot's last HEARTBEAT)."""

    sysid: int
    compid: int
    state: LinkState
    armed: bool
    mode: str
    autopilot: str
    vehicle_type: str
    system_status: str
    base_mode: int
    custom_mode: int
    autopilot_id: int
    vehicle_type_id: int
    last_heartbeat: float          # receive time of that HEARTBEAT [unix s]

    @classmethod
    def from_heartbeat(cls, msg: Any, t: float) -> VehicleStatus:
        """Status from an autopilot HEARTBEAT received at unix time ``t`` [s]."""
        ap, typ = int(msg.autopilot), int(msg.type)
        base, custom = int(msg.base_mode), int(msg.custom_mode)
        return cls(sysid=msg.get_srcSystem(), compid=msg.get_srcComponent(),
                   state=LinkState.ONLINE, armed=bool(base & MAV_MODE_FLAG_SAFETY_ARMED),
                   mode=mode_name(ap, typ, base, custom),
                   autopilot=_enum_name("MAV_AUTOPILOT", ap, "MAV_AUTOPILOT_"),
                   vehicle_type=_enum_name("MAV_TYPE", typ, "MAV_TYPE_"),
                   system_status=_enum_name("MAV_STATE", int(msg.system_status), "MAV_STATE_"),
                   base_mode=base, custom_mode=custom, autopilot_id=ap, vehicle_type_id=typ,
                   last_heartbeat=t)

    @property
    def online(self) -> bool:
        return self.state is LinkState.ONLINE

    def with_state(self, state: LinkState) -> VehicleStatus:
        """The same status with another link state."""
        from dataclasses import replace
        return replace(self, state=state)

    def payload(self, t: float) -> dict[str, Any]:
        """The status JSON object published at unix time ``t`` [s]."""
        return {"t": round(t, 6), "sysid": self.sysid, "compid": self.compid,
                "online": self.online, "state": str(self.state), "armed": self.armed,
                "mode": self.mode, "autopilot": self.autopilot, "type": self.vehicle_type,
                "system_status": self.system_status, "base_mode": self.base_mode,
                "custom_mode": self.custom_mode,
                "last_heartbeat": round(self.last_heartbeat, 6)}


def offline_payload(sysid: int, reason: str, t: float | None = None) -> dict[str, Any]:
    """The status published when the bridge goes away; the broker-held last will has no ``t``
    (it is written at connect time)."""
    out: dict[str, Any] = {} if t is None else {"t": round(t, 6)}
    out.update(sysid=sysid, online=False, state=str(LinkState.OFFLINE), reason=reason)
    return out


def is_autopilot_heartbeat(msg: Any) -> bool:
    """True for a HEARTBEAT from a flight controller (not a GCS, camera, gimbal, ...)."""
    return int(msg.autopilot) != MAV_AUTOPILOT_INVALID and int(msg.type) != 6  # 6: MAV_TYPE_GCS
