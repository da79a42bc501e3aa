"""Waypoint files: CSV or JSON rows of timed waypoints, relative to the takeoff point.

Coordinates are NED metres from the takeoff point on the ground (``down`` negative above it),
time in seconds, yaw in radians (``yaw_deg`` for degrees). CSV: an optional header naming the
columns (``t, north, east, down[, yaw|yaw_deg]``; also ``t_s``/``time``, ``n``/``x``,
``e``/``y``, ``d``/``z``), ``#`` comments. JSON: a list of rows ``[t, n, e, d(, yaw)]`` or of
objects with those keys, optionally under ``{"waypoints": [...]}``. Flown as minimum-jerk
segments (rest at every waypoint). Every problem raises one ``ConfigError`` naming the file.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

from flightcore.errors import ConfigError
from flightcore.trajectory import MinimumJerk, waypoints_from_rows

MAX_PEAK_SPEED_M_S = 15.0
_ALIASES = {
    "t": "t", "t_s": "t", "time": "t", "time_s": "t",
    "n": "n", "north": "n", "x": "n", "north_m": "n",
    "e": "e", "east": "e", "y": "e", "east_m": "e",
    "d": "d", "down": "d", "z": "d", "down_m": "d",
    "yaw": "yaw", "yaw_rad": "yaw", "yaw_deg": "yaw_deg",
}
_REQUIRED = ("t", "n", "e", "d")


def is_waypoint_file(name: str) -> bool:
    """True when ``name`` looks like a file (has a .csv/.json suffix or exists)."""
    return name.lower().endswith((".csv", ".json")) or Path(name).is_file()


def load_waypoints(path: str | Path) -> MinimumJerk:
    """Load and validate a waypoint file (see the module docstring)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"waypoint file {p}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"waypoint file {p}: not a text file") from None
    try:
        rows = _json_rows(text) if p.suffix.lower() == ".json" else _csv_rows(text)
        traj = waypoints_from_rows(rows)
        _check(traj)
    except ConfigError as exc:
        raise ConfigError(f"waypoint file {p}: {exc}") from None
    return traj


def _row_from_mapping(item: dict[str, Any], where: str) -> list[Any]:
    keys: dict[str, Any] = {}
    for k, v in item.items():
        canon = _ALIASES.get(str(k).strip().lower())
        if canon is None:
            raise ConfigError(f"{where}: unknown key {k!r} (use t, north, east, down, yaw)")
        keys[canon] = v
    missing = [k for k in _REQUIRED if k not in keys]
    if missing:
        raise ConfigError(f"{where}: missing {', '.join(missing)}")
    row = [keys[k] for k in _REQUIRED]
    if "yaw" in keys:
        row.append(keys["yaw"])
    elif "yaw_deg" in keys:
        row.append(math.radians(_number(keys["yaw_deg"], where)))
    return row


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool):
        raise ConfigError(f"{where}: not a number: {v!r}")
    try:
        return float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: not a number: {v!r}") from None


def _json_rows(text: str) -> list[list[Any]]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"invalid JSON at line {exc.lineno}: {exc.msg}") from None
    if isinstance(data, dict):
        if "waypoints" not in data:
            raise ConfigError('expected a list of waypoints or {"waypoints": [...]}')
        data = data["waypoints"]
    if not isinstance(data, list):
        raise ConfigError("expected a list of waypoints")
    rows = []
    for i, item in enumerate(data):
        where = f"waypoint {i}"
        if isinstance(item, dict):
            rows.append(_row_from_mapping(item, where))
        elif isinstance(item, list):
            rows.append([_number(v, where) for v in item])
        else:
            raise ConfigError(f"{where}: expected a list or an object, got {item!r}")
    return rows


def _csv_rows(text: str) -> list[list[Any]]:
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    records = list(csv.reader(io.StringIO("\n".join(lines))))
    if not records:
        raise ConfigError("no waypoints")
    header: list[str] | None = None
    first = [c.strip() for c in records[0]]
    if any(c and not _is_number(c) for c in first):
        header = [c.lower() for c in first]
        records = records[1:]
    rows = []
    for i, rec in enumerate(records):
        where = f"waypoint {i} (line {i + (2 if header else 1)} of the data)"
        cells = [c.strip() for c in rec]
        if header is None:
            rows.append([_number(c, where) for c in cells])
            continue
        if len(cells) != len(header):
            raise ConfigError(f"{where}: {len(cells)} columns, header has {len(header)}")
        rows.append(_row_from_mapping(dict(zip(header, cells, strict=True)), where))
    return rows


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _check(traj: MinimumJerk) -> None:
    wps = traj.waypoints
    for i, wp in enumerate(wps):
        if wp.pos_ned_m[2] > 0.0:
            raise ConfigError(f"waypoint {i} is below the takeoff point (down = "
                              f"{wp.pos_ned_m[2]:g} m > 0; down is negative above ground)")
    for i in range(len(wps) - 1):
        a, b = wps[i], wps[i + 1]
        peak = 1.875 * math.dist(a.pos_ned_m, b.pos_ned_m) / (b.t_s - a.t_s)
        if peak > MAX_PEAK_SPEED_M_S:
            raise ConfigError(f"waypoints {i}->{i + 1} need {peak:.1f} m/s peak speed "
                              f"(limit {MAX_PEAK_SPEED_M_S:g} m/s): give them more time")
