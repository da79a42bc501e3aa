"""Setpoint-vs-actual tracking error from a tlog.

Position and velocity: POSITION_TARGET_LOCAL_NED against LOCAL_POSITION_NED. Attitude and body
rates: ATTITUDE_TARGET against ATTITUDE. Global position (what ArduPilot reports):
POSITION_TARGET_GLOBAL_INT against GLOBAL_POSITION_INT, both mapped to north/east/down metres
around the first fix; that target is the navigation target (waypoint, loiter centre), held
until the next one rather than interpolated. Both sides come from the same system; the target is
linearly interpolated to each actual sample on the vehicle's clock (``time_boot_ms``, the log
time when that clock is unusable), never across a gap longer than ``max_gap_s``. Axes the
target's ``type_mask`` marks as ignored, and targets in frames other than LOCAL_NED, are not
compared. Every sample carries the flight mode of the vehicle's last HEARTBEAT, so errors are
reported per axis and per mode.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np

from bridge.modenames import is_vehicle, mode_name
from tools.logs.reader import Tlog, read_tlog
from tools.logs.table import MessageTable

MAV_FRAME_LOCAL_NED = 1
ATT_IGNORE_RATES = (1, 2, 4)       # ATTITUDE_TARGET type_mask: body roll/pitch/yaw rate
ATT_IGNORE_ATTITUDE = 128
POS_IGNORE = (1, 2, 4)             # POSITION_TARGET_LOCAL_NED type_mask: x, y, z
VEL_IGNORE = (8, 16, 32)           # vx, vy, vz


class Quantity(Enum):
    """What is tracked."""

    POSITION = "position"
    GLOBAL_POSITION = "global position"
    VELOCITY = "velocity"
    ATTITUDE = "attitude"
    RATES = "body rates"


_UNITS = {Quantity.POSITION: "m", Quantity.GLOBAL_POSITION: "m", Quantity.VELOCITY: "m/s",
          Quantity.ATTITUDE: "rad", Quantity.RATES: "rad/s"}
_AXES = {Quantity.POSITION: ("north", "east", "down"),
         Quantity.GLOBAL_POSITION: ("north", "east", "down"), Quantity.VELOCITY: ("vn", "ve", "vd"),
         Quantity.ATTITUDE: ("roll", "pitch", "yaw"), Quantity.RATES: ("p", "q", "r")}


@dataclass(frozen=True)
class AxisStats:
    """Error statistics of one axis (or the norm), in the quantity's units.

    Attributes
    ----------
    axis : str
        Axis name, or ``"norm"`` (Euclidean norm for position/velocity/rates, rotation angle
        between actual and target attitude for attitude).
    n : int
        Samples compared.
    rmse, max_abs, mean : float
        Root-mean-square, largest absolute and mean error (NaN when ``n == 0``).
    """

    axis: str
    n: int
    rmse: float
    max_abs: float
    mean: float


@dataclass(frozen=True)
class ModeStats:
    """Statistics of the samples flown in one mode."""

    mode: str
    n: int
    axes: tuple[AxisStats, ...]


@dataclass(frozen=True)
class TrackingSeries:
    """Aligned actual, target and error of one quantity.

    Attributes
    ----------
    quantity : Quantity
    units : str
        SI units of the values (angles in radians).
    axes : tuple of str
    t : numpy.ndarray
        Time of each actual sample, seconds since the epoch: the vehicle clock shifted onto
        the log clock when ``time_boot_ms`` is usable (ground stations may record bursts),
        else the log time.
    actual, target, error : numpy.ndarray, shape (n, 3)
        ``error = actual - target`` (angles wrapped to ±π); NaN where not compared.
    norm : numpy.ndarray, shape (n,)
        Error norm per sample (rotation angle for attitude).
    mode : numpy.ndarray of str
        Flight mode per sample.
    overall : tuple of AxisStats
        Per axis, then ``norm``.
    by_mode : tuple of ModeStats
    """

    quantity: Quantity
    units: str
    axes: tuple[str, ...]
    t: np.ndarray
    actual: np.ndarray
    target: np.ndarray
    error: np.ndarray
    norm: np.ndarray
    mode: np.ndarray
    overall: tuple[AxisStats, ...]
    by_mode: tuple[ModeStats, ...]

    def stats(self, axis: str, mode: str | None = None) -> AxisStats:
        """Statistics of one axis (or ``"norm"``), overall or in one mode."""
        pool = self.overall if mode is None else next(
            m.axes for m in self.by_mode if m.mode == mode)
        return next(a for a in pool if a.axis == axis)


@dataclass(frozen=True)
class TrackingError:
    """Tracking error of one vehicle; a quantity is None when the log lacks its messages."""

    sysid: int
    position: TrackingSeries | None
    velocity: TrackingSeries | None
    attitude: TrackingSeries | None
    rates: TrackingSeries | None
    global_position: TrackingSeries | None = None

    @property
    def series(self) -> tuple[TrackingSeries, ...]:
        """The quantities present."""
        return tuple(s for s in (self.position, self.global_position, self.velocity,
                                 self.attitude, self.rates) if s is not None)


def _axis_stats(axis: str, e: np.ndarray) -> AxisStats:
    ok = np.isfinite(e)
    n = int(ok.sum())
    if n == 0:
        nan = float("nan")
        return AxisStats(axis, 0, nan, nan, nan)
    v = e[ok]
    return AxisStats(axis, n, float(np.sqrt(np.mean(v * v))), float(np.max(np.abs(v))),
                     float(np.mean(v)))


def _all_stats(axes: tuple[str, ...], err: np.ndarray, norm: np.ndarray) -> tuple[AxisStats, ...]:
    return (*(_axis_stats(a, err[:, i]) for i, a in enumerate(axes)), _axis_stats("norm", norm))


def _boot_clock_usable(t: np.ndarray) -> bool:
    """A few out-of-order samples are fine; a reboot (a big step back) is not."""
    if t.shape[0] < 2 or t[-1] <= t[0]:
        return False
    d = np.diff(t)
    back = d < 0
    return bool(back.mean() < 0.01 and (not back.any() or -d[back].min() < 5.0))


def _clock(actual: MessageTable, target: MessageTable) -> tuple[np.ndarray, np.ndarray,
                                                                  np.ndarray]:
    """Sample times (s) of actual and target on the vehicle clock (``time_boot_ms``) if usable,
    else on the log clock (receive times, which a ground station may bunch up); and the
    actual samples' times on the log clock's epoch (vehicle clock shifted by the median
    offset), for plots and mode lookup."""
    ta = actual["time_boot_ms"].astype(np.float64) * 1e-3
    tt = target["time_boot_ms"].astype(np.float64) * 1e-3
    if _boot_clock_usable(ta) and _boot_clock_usable(tt):
        return ta, tt, ta + float(np.median(actual.t - ta))
    return actual.t, target.t, actual.t


def _interp(t: np.ndarray, tt: np.ndarray, values: np.ndarray, max_gap_s: float,
            hold: bool = False) -> np.ndarray:
    """Linear interpolation (or, with ``hold``, the last value) of target columns to times
    ``t``; NaN outside the targets' span or across gaps longer than ``max_gap_s``."""
    out = np.full((t.shape[0], values.shape[1]), np.nan)
    if tt.shape[0] < 2:
        return out
    order = np.argsort(tt, kind="stable")
    tt, values = tt[order], values[order]
    right = np.searchsorted(tt, t, side="right")
    left = right - 1
    inside = (left >= 0) & (right < tt.shape[0])
    exact_end = (t == tt[-1])
    li = np.clip(left, 0, tt.shape[0] - 1)
    ri = np.clip(right, 0, tt.shape[0] - 1)
    gap = tt[ri] - tt[li]
    ok = inside & (gap <= max_gap_s)
    w = np.where(gap > 0, (t - tt[li]) / np.where(gap > 0, gap, 1.0), 0.0)[:, None]
    if hold:
        w = np.zeros_like(w)
    out[ok] = ((1 - w) * values[li] + w * values[ri])[ok]
    out[exact_end] = values[-1]
    return out


def _modes_at(log: Tlog, sysid: int, t: np.ndarray) -> np.ndarray:
    hb = log.get("HEARTBEAT")
    modes = np.full(t.shape[0], "UNKNOWN", dtype=object)
    if hb is None:
        return modes
    keep = np.array([int(s) == sysid and is_vehicle(int(a), int(ty), int(c)) for s, a, ty, c in
                     zip(hb.sysid, hb["autopilot"], hb["type"], hb.compid, strict=True)],
                    dtype=bool)
    if not keep.any():
        return modes
    hb = hb.take(keep)
    names = np.array([mode_name(int(a), int(ty), int(b), int(c)) for a, ty, b, c in zip(
        hb["autopilot"], hb["type"], hb["base_mode"], hb["custom_mode"], strict=True)],
        dtype=object)
    idx = np.searchsorted(hb.t, t, side="right") - 1
    modes[idx >= 0] = names[idx[idx >= 0]]
    return modes


def _series(log: Tlog, sysid: int, quantity: Quantity, t: np.ndarray, actual: np.ndarray,
            target: np.ndarray, angular: bool) -> TrackingSeries:
    err = actual - target
    if angular:
        err = (err + np.pi) % (2 * np.pi) - np.pi
    if quantity is Quantity.ATTITUDE:
        norm = _rotation_angle(actual, target)
    else:
        norm = np.sqrt(np.sum(err * err, axis=1))
        norm[~np.all(np.isfinite(err), axis=1)] = np.nan
    axes = _AXES[quantity]
    modes = _modes_at(log, sysid, t)
    by_mode = []
    for mode in dict.fromkeys(modes.tolist()):
        sel = modes == mode
        by_mode.append(ModeStats(mode=str(mode), n=int(sel.sum()),
                                 axes=_all_stats(axes, err[sel], norm[sel])))
    return TrackingSeries(quantity=quantity, units=_UNITS[quantity], axes=axes, t=t,
                          actual=actual, target=target, error=err, norm=norm, mode=modes,
                          overall=_all_stats(axes, err, norm), by_mode=tuple(by_mode))


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """Quaternions ``(w, x, y, z)`` (n, 4) to ZYX Euler angles roll, pitch, yaw (n, 3), rad."""
    w, x, y, z = (q[:, i].astype(np.float64) for i in range(4))
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=1)


def euler_to_quat(e: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (n, 3) to quaternions ``(w, x, y, z)`` (n, 4)."""
    cr, sr = np.cos(e[:, 0] / 2), np.sin(e[:, 0] / 2)
    cp, sp = np.cos(e[:, 1] / 2), np.sin(e[:, 1] / 2)
    cy, sy = np.cos(e[:, 2] / 2), np.sin(e[:, 2] / 2)
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=1)


def _rotation_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    dot = np.abs(np.sum(euler_to_quat(a) * euler_to_quat(b), axis=1))
    return 2 * np.arccos(np.clip(dot, -1.0, 1.0))


def _target_sysid(log: Tlog) -> int | None:
    for name in ("POSITION_TARGET_LOCAL_NED", "ATTITUDE_TARGET", "POSITION_TARGET_GLOBAL_INT",
                 "LOCAL_POSITION_NED", "ATTITUDE"):
        table = log.get(name)
        if table is not None and len(table):
            return int(np.bincount(table.sysid).argmax())
    return None


def _ignored(mask: np.ndarray, bits: tuple[int, ...]) -> np.ndarray:
    return np.stack([(mask & b) != 0 for b in bits], axis=1)


Paired = tuple[MessageTable, MessageTable, np.ndarray, np.ndarray, np.ndarray]


def _paired(log: Tlog, actual: str, target: str, sysid: int) -> Paired | None:
    """The ``actual`` and ``target`` tables of ``sysid`` with their clocks, or None when the
    log lacks one of them (or has too few samples to interpolate)."""
    act, tgt = log.get(actual), log.get(target)
    if act is None or tgt is None:
        return None
    act, tgt = act.source(sysid), tgt.source(sysid)
    if len(act) < 1 or len(tgt) < 2:
        return None
    return (act, tgt, *_clock(act, tgt))


def _position_velocity(log: Tlog, sysid: int, max_gap_s: float) -> tuple[
        TrackingSeries | None, TrackingSeries | None]:
    pair = _paired(log, "LOCAL_POSITION_NED", "POSITION_TARGET_LOCAL_NED", sysid)
    if pair is None:
        return None, None
    act, tgt, ta, tt, t_log = pair
    mask = tgt["type_mask"].astype(np.int64)
    local = (tgt["coordinate_frame"] == MAV_FRAME_LOCAL_NED)[:, None]
    out = []
    for quantity, names, tnames, bits in (
            (Quantity.POSITION, ("x", "y", "z"), ("x", "y", "z"), POS_IGNORE),
            (Quantity.VELOCITY, ("vx", "vy", "vz"), ("vx", "vy", "vz"), VEL_IGNORE)):
        values = np.stack([tgt[n].astype(np.float64) for n in tnames], axis=1)
        values[_ignored(mask, bits) | ~local] = np.nan
        target = _interp(ta, tt, values, max_gap_s)
        actual = np.stack([act[n].astype(np.float64) for n in names], axis=1)
        if not np.isfinite(target).any():
            out.append(None)
            continue
        out.append(_series(log, sysid, quantity, t_log, actual, target, angular=False))
    return out[0], out[1]


def _attitude_rates(log: Tlog, sysid: int, max_gap_s: float) -> tuple[
        TrackingSeries | None, TrackingSeries | None]:
    pair = _paired(log, "ATTITUDE", "ATTITUDE_TARGET", sysid)
    if pair is None:
        return None, None
    act, tgt, ta, tt, t_log = pair
    mask = tgt["type_mask"].astype(np.int64)
    euler = quat_to_euler(tgt["q"])
    euler[:, 2] = np.unwrap(euler[:, 2])       # interpolate yaw without the ±π jump
    euler[(mask & ATT_IGNORE_ATTITUDE) != 0] = np.nan
    att_target = _interp(ta, tt, euler, max_gap_s)
    att_target = (att_target + np.pi) % (2 * np.pi) - np.pi
    att_actual = np.stack([act[n].astype(np.float64) for n in ("roll", "pitch", "yaw")], axis=1)
    rates = np.stack([tgt[n].astype(np.float64) for n in
                      ("body_roll_rate", "body_pitch_rate", "body_yaw_rate")], axis=1)
    rates[_ignored(mask, ATT_IGNORE_RATES)] = np.nan
    rate_target = _interp(ta, tt, rates, max_gap_s)
    rate_actual = np.stack([act[n].astype(np.float64) for n in
                            ("rollspeed", "pitchspeed", "yawspeed")], axis=1)
    att = (_series(log, sysid, Quantity.ATTITUDE, t_log, att_actual, att_target, angular=True)
           if np.isfinite(att_target).any() else None)
    rat = (_series(log, sysid, Quantity.RATES, t_log, rate_actual, rate_target, angular=False)
           if np.isfinite(rate_target).any() else None)
    return att, rat


_EARTH_R = 6_378_137.0     # WGS-84 equatorial radius, m (local tangent plane)
MAV_FRAME_GLOBAL_INT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 5, 6


def _global_position(log: Tlog, sysid: int, max_gap_s: float) -> TrackingSeries | None:
    act, tgt = log.get("GLOBAL_POSITION_INT"), log.get("POSITION_TARGET_GLOBAL_INT")
    if act is None or tgt is None:
        return None
    act, tgt = act.source(sysid), tgt.source(sysid)
    fix = (act["lat"] != 0) | (act["lon"] != 0)
    if not fix.any() or len(tgt) < 2:
        return None
    ta, tt, t_log = _clock(act, tgt)
    lat0 = float(act["lat"][fix][0]) * 1e-7
    lon0 = float(act["lon"][fix][0]) * 1e-7
    coslat = np.cos(np.radians(lat0))

    def ned(lat: np.ndarray, lon: np.ndarray, down: np.ndarray) -> np.ndarray:
        north = np.radians(lat.astype(np.float64) * 1e-7 - lat0) * _EARTH_R
        east = np.radians(lon.astype(np.float64) * 1e-7 - lon0) * _EARTH_R * coslat
        return np.stack([north, east, down], axis=1)

    frame = tgt["coordinate_frame"]
    mask = tgt["type_mask"].astype(np.int64)
    alt = tgt["alt"].astype(np.float64)
    target = ned(tgt["lat_int"], tgt["lon_int"], np.where(frame == MAV_FRAME_GLOBAL_INT, -alt,
                                                          np.nan))
    rel = frame == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    actual = ned(act["lat"], act["lon"], -act["alt"].astype(np.float64) * 1e-3)
    if rel.all():      # relative-altitude targets: compare with the relative altitude
        target[:, 2] = -alt
        actual[:, 2] = -act["relative_alt"].astype(np.float64) * 1e-3
    target[_ignored(mask, POS_IGNORE)] = np.nan
    target[~np.isin(frame, (MAV_FRAME_GLOBAL_INT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT))] = np.nan
    actual[~fix] = np.nan
    at = _interp(ta, tt, target, 4 * max_gap_s, hold=True)   # a held target; allow drops
    if not np.isfinite(at).any():
        return None
    return _series(log, sysid, Quantity.GLOBAL_POSITION, t_log, actual, at, angular=False)


def tracking_error(log: Tlog | str | Path, sysid: int | None = None,
                   max_gap_s: float = 0.5) -> TrackingError | None:
    """Setpoint-vs-actual tracking error of one vehicle.

    Parameters
    ----------
    log : Tlog, str or Path
        A decoded log, or the path of a tlog to read.
    sysid : int, optional
        Vehicle system id (default: the one sending the targets).
    max_gap_s : float
        Do not interpolate a target across a gap longer than this, seconds.

    Returns
    -------
    TrackingError or None
        None when the log has neither position nor attitude targets with their actuals.
    """
    if not isinstance(log, Tlog):
        log = read_tlog(log)
    if sysid is None:
        sysid = _target_sysid(log)
        if sysid is None:
            return None
    pos, vel = _position_velocity(log, sysid, max_gap_s)
    att, rat = _attitude_rates(log, sysid, max_gap_s)
    glob = _global_position(log, sysid, max_gap_s)
    if pos is None and vel is None and att is None and rat is None and glob is None:
        return None
    return TrackingError(sysid=sysid, position=pos, velocity=vel, attitude=att, rates=rat,
                         global_position=glob)
