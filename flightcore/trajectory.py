"""Reference trajectories with analytic derivatives (NED, metres, seconds, radians).

Contract: a trajectory is a callable ``traj(t_s) -> FlatRef`` plus ``duration_s``. ``FlatRef``
holds the flat outputs of a quadrotor (position and yaw) with their derivatives up to snap, which
the ``default`` controller uses as feed-forward. All trajectories here start at ``origin_ned_m``
offsets of their own shape; callers shift them with ``Shifted``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import NamedTuple, Protocol

from flightcore.errors import ConfigError

Vec3 = tuple[float, float, float]
ZERO: Vec3 = (0.0, 0.0, 0.0)


class FlatRef(NamedTuple):
    """Reference at one instant: NED position [m] and its derivatives, yaw [rad] and rates."""

    pos_ned_m: Vec3
    vel_ned_m_s: Vec3 = ZERO
    acc_ned_m_s2: Vec3 = ZERO
    jerk_ned_m_s3: Vec3 = ZERO
    snap_ned_m_s4: Vec3 = ZERO
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0


class Trajectory(Protocol):
    """A reference: ``duration_s`` [s] and ``__call__(t_s) -> FlatRef``."""

    duration_s: float

    def __call__(self, t_s: float) -> FlatRef: ...


@dataclass(frozen=True, slots=True)
class PaperHelix:
    """The paper's eq. (16): x = 5t, y = 5 cos t, altitude t (down = -t), yaw 0.

    ``speed_m_s`` is the x rate, ``radius_m`` the y amplitude, ``omega_rad_s`` its frequency and
    ``climb_m_s`` the climb rate; the defaults are the paper's.
    """

    duration_s: float = 50.0
    speed_m_s: float = 5.0
    radius_m: float = 5.0
    omega_rad_s: float = 1.0
    climb_m_s: float = 1.0

    def __call__(self, t_s: float) -> FlatRef:
        a, w = self.radius_m, self.omega_rad_s
        c, s = math.cos(w * t_s), math.sin(w * t_s)
        return FlatRef(
            pos_ned_m=(self.speed_m_s * t_s, a * c, -self.climb_m_s * t_s),
            vel_ned_m_s=(self.speed_m_s, -a * w * s, -self.climb_m_s),
            acc_ned_m_s2=(0.0, -a * w * w * c, 0.0),
            jerk_ned_m_s3=(0.0, a * w**3 * s, 0.0),
            snap_ned_m_s4=(0.0, a * w**4 * c, 0.0),
        )


@dataclass(frozen=True, slots=True)
class Hover:
    """Hold ``pos_ned_m`` at ``yaw_rad``."""

    pos_ned_m: Vec3 = (0.0, 0.0, -2.0)
    duration_s: float = 10.0
    yaw_rad: float = 0.0

    def __call__(self, t_s: float) -> FlatRef:
        return FlatRef(pos_ned_m=self.pos_ned_m, yaw_rad=self.yaw_rad)


@dataclass(frozen=True, slots=True)
class Circle:
    """Horizontal circle of ``radius_m`` about ``center_ned_m`` at ``speed_m_s``, starting north.

    The vehicle starts on the circle at (center_n + r, center_e); with ``ramp_s`` > 0 the angular
    speed ramps up smoothly (quintic) so the start is at rest.
    """

    center_ned_m: Vec3 = (0.0, 0.0, -2.0)
    radius_m: float = 2.0
    speed_m_s: float = 1.0
    duration_s: float = 20.0
    ramp_s: float = 0.0

    def __call__(self, t_s: float) -> FlatRef:
        w = self.speed_m_s / self.radius_m
        th, dth, ddth, d3, d4 = _ramped_phase(t_s, w, self.ramp_s)
        r = self.radius_m
        c, s = math.cos(th), math.sin(th)
        cn, ce, cd = self.center_ned_m
        # Derivatives of (r cos th, r sin th) with th(t) having derivatives dth, ddth, d3, d4.
        pos = (cn + r * c, ce + r * s, cd)
        vel = (-r * s * dth, r * c * dth, 0.0)
        acc = (-r * (c * dth**2 + s * ddth), r * (-s * dth**2 + c * ddth), 0.0)
        jerk = (r * (s * dth**3 - 3 * c * dth * ddth - s * d3),
                r * (-c * dth**3 - 3 * s * dth * ddth + c * d3), 0.0)
        snap = (r * (c * dth**4 + 6 * s * dth**2 * ddth - 3 * c * ddth**2 - 4 * c * dth * d3
                     - s * d4),
                r * (s * dth**4 - 6 * c * dth**2 * ddth - 3 * s * ddth**2 - 4 * s * dth * d3
                     + c * d4), 0.0)
        return FlatRef(pos, vel, acc, jerk, snap)


@dataclass(frozen=True, slots=True)
class FigureEight:
    """Horizontal figure-eight (Gerono lemniscate) of half-width ``size_m`` about ``center_ned_m``.

    n = size sin(th), e = size sin(th) cos(th), th = w t with w = 2 pi / period_s; starts at the
    centre moving north-east.
    """

    center_ned_m: Vec3 = (0.0, 0.0, -2.0)
    size_m: float = 2.0
    period_s: float = 12.0
    duration_s: float = 24.0

    def __call__(self, t_s: float) -> FlatRef:
        w = 2.0 * math.pi / self.period_s
        a, th = self.size_m, w * t_s
        s, c = math.sin(th), math.cos(th)
        s2, c2 = math.sin(2 * th), math.cos(2 * th)
        cn, ce, cd = self.center_ned_m
        return FlatRef(
            pos_ned_m=(cn + a * s, ce + 0.5 * a * s2, cd),
            vel_ned_m_s=(a * w * c, a * w * c2, 0.0),
            acc_ned_m_s2=(-a * w**2 * s, -2 * a * w**2 * s2, 0.0),
            jerk_ned_m_s3=(-a * w**3 * c, -4 * a * w**3 * c2, 0.0),
            snap_ned_m_s4=(a * w**4 * s, 8 * a * w**4 * s2, 0.0),
        )


@dataclass(frozen=True, slots=True)
class Waypoint:
    """A timed waypoint: arrive at ``pos_ned_m`` at ``t_s`` [s] with ``yaw_rad``."""

    t_s: float
    pos_ned_m: Vec3
    yaw_rad: float = 0.0


@dataclass(frozen=True, slots=True)
class MinimumJerk:
    """Rest-to-rest minimum-jerk (quintic) segments through timed waypoints.

    The vehicle stops at every waypoint (zero velocity and acceleration), which is the minimum-jerk
    path between two rest states. Yaw follows the same quintic profile.
    """

    waypoints: tuple[Waypoint, ...]
    duration_s: float = field(init=False)

    def __post_init__(self) -> None:
        if len(self.waypoints) < 2:
            raise ConfigError("a waypoint trajectory needs at least two waypoints")
        for i, wp in enumerate(self.waypoints):
            for v in (wp.t_s, *wp.pos_ned_m, wp.yaw_rad):
                if not math.isfinite(v):
                    raise ConfigError(f"waypoint {i}: values must be finite")
        times = [wp.t_s for wp in self.waypoints]
        if any(b <= a for a, b in itertools.pairwise(times)):
            raise ConfigError("waypoint times must be strictly increasing")
        object.__setattr__(self, "duration_s", times[-1])

    def __call__(self, t_s: float) -> FlatRef:
        wps = self.waypoints
        if t_s <= wps[0].t_s:
            return FlatRef(wps[0].pos_ned_m, yaw_rad=wps[0].yaw_rad)
        if t_s >= wps[-1].t_s:
            return FlatRef(wps[-1].pos_ned_m, yaw_rad=wps[-1].yaw_rad)
        k = next(i for i in range(len(wps) - 1) if t_s < wps[i + 1].t_s)
        a, b = wps[k], wps[k + 1]
        T = b.t_s - a.t_s
        s, ds, dds, d3s, d4s = _quintic(t_s - a.t_s, T)
        pa, pb = a.pos_ned_m, b.pos_ned_m
        dpos: Vec3 = (pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2])
        dyaw = b.yaw_rad - a.yaw_rad
        return FlatRef(
            pos_ned_m=(pa[0] + dpos[0] * s, pa[1] + dpos[1] * s, pa[2] + dpos[2] * s),
            vel_ned_m_s=_scale(dpos, ds),
            acc_ned_m_s2=_scale(dpos, dds),
            jerk_ned_m_s3=_scale(dpos, d3s),
            snap_ned_m_s4=_scale(dpos, d4s),
            yaw_rad=a.yaw_rad + dyaw * s,
            yaw_rate_rad_s=dyaw * ds,
        )


@dataclass(frozen=True, slots=True)
class Line:
    """Straight line from ``start_ned_m`` to ``end_ned_m``, minimum-jerk, in ``duration_s``."""

    start_ned_m: Vec3 = (0.0, 0.0, -2.0)
    end_ned_m: Vec3 = (10.0, 0.0, -2.0)
    duration_s: float = 10.0

    def __call__(self, t_s: float) -> FlatRef:
        mj = MinimumJerk((Waypoint(0.0, self.start_ned_m), Waypoint(self.duration_s,
                                                                    self.end_ned_m)))
        return mj(t_s)


@dataclass(frozen=True, slots=True)
class Shifted:
    """``inner`` shifted by ``offset_ned_m`` and delayed by ``delay_s`` (holding its start)."""

    inner: Trajectory
    offset_ned_m: Vec3 = ZERO
    delay_s: float = 0.0

    @property
    def duration_s(self) -> float:
        return self.inner.duration_s + self.delay_s

    def __call__(self, t_s: float) -> FlatRef:
        if t_s < self.delay_s:
            r0 = self.inner(0.0)
            ref = FlatRef(r0.pos_ned_m, yaw_rad=r0.yaw_rad)
        else:
            ref = self.inner(t_s - self.delay_s)
        p = ref.pos_ned_m
        o = self.offset_ned_m
        return FlatRef((p[0] + o[0], p[1] + o[1], p[2] + o[2]), ref.vel_ned_m_s,
                       ref.acc_ned_m_s2, ref.jerk_ned_m_s3, ref.snap_ned_m_s4, ref.yaw_rad,
                       ref.yaw_rate_rad_s)


class TrajectoryKind(Enum):
    """Built-in trajectories by name."""

    PAPER_HELIX = "paper-helix"
    HOVER = "hover"
    LINE = "line"
    CIRCLE = "circle"
    FIGURE_EIGHT = "figure-eight"


def builtin(kind: TrajectoryKind | str, *, duration_s: float | None = None) -> Trajectory:
    """A built-in trajectory with its default shape (optionally another duration [s])."""
    try:
        kind = TrajectoryKind(kind)
    except ValueError:
        names = ", ".join(k.value for k in TrajectoryKind)
        raise ConfigError(f"unknown trajectory {kind!r} (have: {names})") from None
    cls = {
        TrajectoryKind.PAPER_HELIX: PaperHelix,
        TrajectoryKind.HOVER: Hover,
        TrajectoryKind.LINE: Line,
        TrajectoryKind.CIRCLE: Circle,
        TrajectoryKind.FIGURE_EIGHT: FigureEight,
    }[kind]
    return cls() if duration_s is None else cls(duration_s=duration_s)


def waypoints_from_rows(rows: Sequence[Sequence[float]]) -> MinimumJerk:
    """MinimumJerk from rows ``(t_s, north_m, east_m, down_m[, yaw_rad])``."""
    wps = []
    for i, row in enumerate(rows):
        if len(row) not in (4, 5):
            raise ConfigError(f"waypoint {i}: expected t, north, east, down[, yaw], got {row!r}")
        try:
            vals = [float(v) for v in row]
        except (TypeError, ValueError):
            raise ConfigError(f"waypoint {i}: not a number in {row!r}") from None
        wps.append(Waypoint(vals[0], (vals[1], vals[2], vals[3]),
                            vals[4] if len(vals) == 5 else 0.0))
    return MinimumJerk(tuple(wps))


def _quintic(t: float, T: float) -> tuple[float, float, float, float, float]:
    """Rest-to-rest quintic s(t) in [0, 1] over duration T and its four derivatives."""
    tau = min(max(t / T, 0.0), 1.0)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2 / T
    dds = 60 * tau * (1 - 3 * tau + 2 * tau**2) / T**2
    d3 = 60 * (1 - 6 * tau + 6 * tau**2) / T**3
    d4 = 60 * (-6 + 12 * tau) / T**4
    return s, ds, dds, d3, d4


def _ramped_phase(t: float, w: float, ramp_s: float) -> tuple[float, float, float, float, float]:
    """Phase th(t) whose rate ramps from 0 to ``w`` over ``ramp_s`` (quintic), and derivatives."""
    if ramp_s <= 0.0:
        return w * t, w, 0.0, 0.0, 0.0
    if t >= ramp_s:
        # Integral of the ramp is w * ramp_s / 2 (quintic rate profile is antisymmetric).
        return w * (t - ramp_s / 2), w, 0.0, 0.0, 0.0
    tau = t / ramp_s
    # rate = w * s(tau); phase = w * ramp_s * S(tau), S = integral of s.
    big_s = tau**4 * (2.5 - 3 * tau + tau**2)
    s, ds, dds, d3, _ = _quintic(t, ramp_s)
    return w * ramp_s * big_s, w * s, w * ds, w * dds, w * d3


def _scale(v: Vec3, k: float) -> Vec3:
    return (v[0] * k, v[1] * k, v[2] * k)
