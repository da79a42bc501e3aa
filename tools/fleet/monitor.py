"""The fleet table of ``flightcore fleet monitor``, built from MQTT messages alone (no I/O here).

``FleetView.update(topic, payload, now)`` takes every message under ``<prefix>/<sysid>/...``
as published by ``flightcore mqtt`` / ``flightcore sitl --mqtt`` (flat JSON, see
``bridge.mqtt_codec``); ``rows(now)`` gives one ``Row`` per vehicle: flight mode, armed, link
state, position (lat/lon, altitude above home), ground speed, battery, link age (since the
last message from it reached us), message rate (over the last ``window_s``) and the last
STATUSTEXT. Malformed payloads are counted and ignored.
"""

from __future__ import annotations

import json
import math
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

RATE_WINDOW_S = 5.0


@dataclass(slots=True)
class Track:
    """What is known of one vehicle (mutable, one per sysid)."""

    sysid: int
    state: str = "?"
    mode: str = "?"
    armed: bool | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    rel_alt_m: float | None = None
    speed_m_s: float | None = None
    battery_pct: float | None = None
    battery_v: float | None = None
    text: str = ""
    last_rx: float = -math.inf          # monitor clock [s] of the last message
    first_rx: float = math.inf          # ... and of the first (the rate window starts there)
    arrivals: deque[float] = field(default_factory=deque)


@dataclass(frozen=True, slots=True)
class Row:
    """One line of the table (None: not known yet)."""

    sysid: int
    state: str
    mode: str
    armed: bool | None
    lat_deg: float | None
    lon_deg: float | None
    rel_alt_m: float | None
    speed_m_s: float | None
    battery_pct: float | None
    battery_v: float | None
    link_age_s: float | None
    msg_rate_hz: float
    text: str

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        for k, v in out.items():
            if isinstance(v, float):
                out[k] = round(v, 7 if k.endswith("_deg") else 2)
        return out


def _num(obj: dict[str, Any], key: str) -> float | None:
    v = obj.get(key)
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def _status(t: Track, m: dict[str, Any]) -> None:
    if isinstance(m.get("state"), str):
        t.state = m["state"]
    if isinstance(m.get("mode"), str):
        t.mode = m["mode"]
    if isinstance(m.get("armed"), bool):
        t.armed = m["armed"]


def _global_position(t: Track, m: dict[str, Any]) -> None:
    lat, lon, rel = _num(m, "lat"), _num(m, "lon"), _num(m, "relative_alt")
    t.lat_deg = lat / 1e7 if lat is not None else None
    t.lon_deg = lon / 1e7 if lon is not None else None
    t.rel_alt_m = rel / 1e3 if rel is not None else None
    vx, vy = _num(m, "vx"), _num(m, "vy")
    if vx is not None and vy is not None:
        t.speed_m_s = math.hypot(vx, vy) / 100.0       # ground speed, cm/s on the wire


def _sys_status(t: Track, m: dict[str, Any]) -> None:
    pct, mv = _num(m, "battery_remaining"), _num(m, "voltage_battery")
    t.battery_pct = pct if pct is not None and pct >= 0 else None
    t.battery_v = mv / 1000.0 if mv is not None and mv < 65535 else None


def _statustext(t: Track, m: dict[str, Any]) -> None:
    if isinstance(m.get("text"), str):
        t.text = m["text"]


HANDLERS: dict[str, Callable[[Track, dict[str, Any]], None]] = {
    "status": _status, "GLOBAL_POSITION_INT": _global_position,
    "SYS_STATUS": _sys_status, "STATUSTEXT": _statustext,
}


class FleetView:
    """Per-vehicle state from MQTT messages under ``prefix``.

    Parameters
    ----------
    prefix : str
        Topic prefix (``flightcore``).
    window_s : float
        Message-rate window [s].
    """

    def __init__(self, prefix: str = "flightcore", window_s: float = RATE_WINDOW_S) -> None:
        self.prefix = prefix
        self.window_s = window_s
        self.tracks: dict[int, Track] = {}
        self.bad = 0
        self.received = 0

    def update(self, topic: str, payload: bytes, now: float, retained: bool = False) -> None:
        """One MQTT message received at monitor time ``now`` [s]."""
        parts = topic.split("/")
        base = self.prefix.split("/")
        if len(parts) < len(base) + 2 or parts[:len(base)] != base:
            return
        rest = parts[len(base):]
        try:
            sysid = int(rest[0])
        except ValueError:
            return
        if not 0 < sysid < 256 or rest[-1] == "result" or rest[1] == "cmd":
            return
        handler = HANDLERS.get(rest[1]) if len(rest) == 2 else None
        track = self.tracks.get(sysid)
        if track is None:
            track = self.tracks[sysid] = Track(sysid)
        self.received += 1
        if not retained:                 # a retained message is old news, not link activity
            track.last_rx = now
            track.first_rx = min(track.first_rx, now)
            track.arrivals.append(now)
        if handler is None:
            return
        try:
            obj = json.loads(payload)
        except (ValueError, UnicodeDecodeError):
            self.bad += 1
            return
        if not isinstance(obj, dict):
            self.bad += 1
            return
        handler(track, obj)

    def rows(self, now: float) -> list[Row]:
        """The table at monitor time ``now`` [s], by sysid."""
        out = []
        for sysid in sorted(self.tracks):
            t = self.tracks[sysid]
            arr = t.arrivals
            while arr and arr[0] < now - self.window_s:
                arr.popleft()
            age = now - t.last_rx if math.isfinite(t.last_rx) else None
            span = min(self.window_s, max(1.0, now - t.first_rx)) if arr else self.window_s
            out.append(Row(sysid, t.state, t.mode, t.armed, t.lat_deg, t.lon_deg, t.rel_alt_m,
                           t.speed_m_s, t.battery_pct, t.battery_v, age,
                           len(arr) / span, t.text))
        return out


COLUMNS = ("sysid", "state", "mode", "armed", "lat", "lon", "alt_m", "speed", "batt",
           "age_s", "msg/s", "last STATUSTEXT")


def _fmt(v: float | None, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def table_lines(rows: list[Row], width: int = 120) -> list[str]:
    """The table as text lines (header first), cut to ``width`` characters."""
    fmt = "{:>5} {:<7} {:<14} {:<5} {:>11} {:>11} {:>6} {:>5} {:>9} {:>6} {:>6}  {}"
    lines = [fmt.format(*COLUMNS)]
    for r in rows:
        armed = "-" if r.armed is None else ("ARMED" if r.armed else "no")
        batt = "-" if r.battery_pct is None else (
            f"{r.battery_pct:.0f}%" + (f" {r.battery_v:.1f}V" if r.battery_v else ""))
        lines.append(fmt.format(r.sysid, r.state[:7], r.mode[:14], armed,
                                _fmt(r.lat_deg, ".6f"), _fmt(r.lon_deg, ".6f"),
                                _fmt(r.rel_alt_m, ".1f"), _fmt(r.speed_m_s, ".1f"), batt,
                                _fmt(r.link_age_s, ".1f"), f"{r.msg_rate_hz:.1f}", r.text))
    return [ln[:width] for ln in lines]


def json_line(rows: list[Row], t_unix: float) -> str:
    """One JSON object for ``--json``: the time and every vehicle's row."""
    return json.dumps({"t": round(t_unix, 3), "count": len(rows),
                       "vehicles": [r.to_json() for r in rows]}, separators=(",", ":"),
                      allow_nan=False)
