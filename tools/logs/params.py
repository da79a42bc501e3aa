"""``flightcore log params``: parameter dump and diff from PARAM_VALUE messages."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import Enum

import numpy as np

from bridge.modenames import MAV_AUTOPILOT_PX4
from tools.logs.errors import TlogError
from tools.logs.reader import Tlog

# MAV_PARAM_TYPE: 1..8 integer types, 9 REAL32, 10 REAL64
_INT_TYPES = frozenset(range(1, 9))
# PX4 sends integers bytewise in the float's 4 bytes (little-endian)
_BYTEWISE = {1: "<B3x", 2: "<b3x", 3: "<H2x", 4: "<h2x", 5: "<I", 6: "<i", 7: "<I", 8: "<i"}


@dataclass(frozen=True)
class Param:
    """The last value of one parameter seen in the log.

    Attributes
    ----------
    name : str
        Parameter id.
    value : float or int
        Value (integers decoded as the autopilot encodes them: PX4 bytewise, ArduPilot cast).
    param_type : int
        MAV_PARAM_TYPE.
    t_s : float
        Log time of the last PARAM_VALUE, seconds since the epoch.
    changes : int
        How many different values the log shows for it.
    """

    name: str
    value: float | int
    param_type: int
    t_s: float
    changes: int

    def text(self) -> str:
        """Value as text (integers without a decimal point, floats round-trip exact)."""
        if isinstance(self.value, int):
            return str(self.value)
        return str(np.float32(self.value))   # shortest text that round-trips the float32


class Change(Enum):
    """Kind of difference between two parameter sets."""

    CHANGED = "changed"
    ADDED = "added"
    REMOVED = "removed"


@dataclass(frozen=True)
class ParamDiff:
    """One parameter that differs between two logs."""

    name: str
    change: Change
    old: str
    new: str


def _px4_sysids(log: Tlog) -> set[int]:
    hb = log.get("HEARTBEAT")
    if hb is None:
        return set()
    return set(hb.sysid[hb["autopilot"] == MAV_AUTOPILOT_PX4].tolist())


def _decode(value: float, param_type: int, bytewise: bool) -> float | int:
    if param_type not in _INT_TYPES:
        return value
    if bytewise:
        return int(struct.unpack(_BYTEWISE[param_type], struct.pack("<f", value))[0])
    return int(value) if math.isfinite(value) else 0


def parameters(log: Tlog, sysid: int | None = None) -> dict[str, Param]:
    """Last value of every parameter of one system (default: the one sending most).

    Raises
    ------
    TlogError
        The log has no PARAM_VALUE.
    """
    pv = log.get("PARAM_VALUE")
    if pv is None or len(pv) == 0:
        raise TlogError(f"{log.path.name}: no PARAM_VALUE messages (parameters were not "
                        "downloaded while this log was recorded)")
    if sysid is None:
        sysid = int(np.bincount(pv.sysid).argmax())
    pv = pv.source(sysid)
    if len(pv) == 0:
        raise TlogError(f"{log.path.name}: no PARAM_VALUE from system {sysid}")
    bytewise = sysid in _px4_sysids(log)
    seen: dict[str, set[float]] = {}
    last: dict[str, int] = {}
    names = pv["param_id"].tolist()
    values = pv["param_value"].tolist()
    for i, name in enumerate(names):
        seen.setdefault(name, set()).add(values[i])
        last[name] = i
    out = {}
    for name in sorted(last):
        i = last[name]
        ptype = int(pv["param_type"][i])
        out[name] = Param(name=name, value=_decode(values[i], ptype, bytewise), param_type=ptype,
                          t_s=float(pv.t_us[i]) * 1e-6, changes=len(seen[name]))
    return out


def diff(old: dict[str, Param], new: dict[str, Param]) -> list[ParamDiff]:
    """Parameters that differ between ``old`` and ``new``, sorted by name."""
    out = []
    for name in sorted(set(old) | set(new)):
        a, b = old.get(name), new.get(name)
        if a is None and b is not None:
            out.append(ParamDiff(name, Change.ADDED, "", b.text()))
        elif b is None and a is not None:
            out.append(ParamDiff(name, Change.REMOVED, a.text(), ""))
        elif a is not None and b is not None and a.text() != b.text():
            out.append(ParamDiff(name, Change.CHANGED, a.text(), b.text()))
    return out


def render_params(params: dict[str, Param]) -> str:
    """``NAME VALUE`` lines (the MAVProxy/QGC parameter file layout)."""
    width = max((len(n) for n in params), default=0)
    return "\n".join(f"{p.name:<{width}s} {p.text()}" for p in params.values())


def render_diff(diffs: list[ParamDiff]) -> str:
    """One line per difference."""
    if not diffs:
        return "no parameter differences"
    width = max(len(d.name) for d in diffs)
    lines = []
    for d in diffs:
        if d.change is Change.CHANGED:
            lines.append(f"{d.name:<{width}s} {d.old} -> {d.new}")
        elif d.change is Change.ADDED:
            lines.append(f"{d.name:<{width}s} + {d.new}")
        else:
            lines.append(f"{d.name:<{width}s} - {d.old}")
    return "\n".join(lines)
