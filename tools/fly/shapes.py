"""Trajectory building blocks on top of ``flightcore.trajectory`` (NED, metres, seconds).

``square`` (minimum-jerk corners), ``Warped`` (speed scale with smooth start and stop: a time
warp that preserves the path), ``Chain`` (one trajectory after another) and ``with_yaw`` helpers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from flightcore.errors import ConfigError
from flightcore.trajectory import FlatRef, MinimumJerk, Trajectory, Waypoint

Vec3 = tuple[float, float, float]


def square(side_m: float = 4.0, duration_s: float = 16.0) -> MinimumJerk:
    """One lap of a horizontal square (north, then east, south, west), stopping at each corner.

    Starts and ends at the origin; each side is a rest-to-rest minimum-jerk segment of
    ``duration_s / 4`` [s] (peak speed 1.875 side / segment time).
    """
    if not (side_m > 0 and duration_s > 0 and math.isfinite(side_m + duration_s)):
        raise ConfigError("square: side and duration must be positive")
    seg = duration_s / 4.0
    corners = ((0.0, 0.0), (side_m, 0.0), (side_m, side_m), (0.0, side_m), (0.0, 0.0))
    return MinimumJerk(tuple(Waypoint(i * seg, (n, e, 0.0)) for i, (n, e) in enumerate(corners)))


def _smooth_step(u: float) -> tuple[float, float, float, float, float]:
    """Quintic s(u) = 10u^3 - 15u^4 + 6u^5 on [0, 1]: (S = integral, s, s', s'', s''')."""
    u = min(max(u, 0.0), 1.0)
    big_s = u**4 * (2.5 - 3.0 * u + u * u)
    s = u**3 * (10.0 - 15.0 * u + 6.0 * u * u)
    ds = 30.0 * u * u * (1.0 - u) ** 2
    dds = 60.0 * u * (1.0 - 3.0 * u + 2.0 * u * u)
    d3 = 60.0 * (1.0 - 6.0 * u + 6.0 * u * u)
    return big_s, s, ds, dds, d3


def _scaled(v: Vec3, k: float) -> Vec3:
    return (v[0] * k, v[1] * k, v[2] * k)


def _add(*vs: Vec3) -> Vec3:
    return (sum(v[0] for v in vs), sum(v[1] for v in vs), sum(v[2] for v in vs))


@dataclass(frozen=True, slots=True)
class Warped:
    """``inner`` flown along the same path on a time warp tau(t).

    d tau/dt ramps smoothly (quintic) from 0 to ``scale`` over ``ramp_s`` [s], holds, and ramps
    back to 0 at the end, so a trajectory that starts or ends moving (helix, circle) is flown from
    rest to rest. ``scale`` > 1 flies faster. Derivatives follow by the chain rule. The ramp is
    shortened if the inner trajectory is too short for it.
    """

    inner: Trajectory
    scale: float = 1.0
    ramp_s: float = 0.0
    duration_s: float = field(init=False)
    _ramp: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not (self.scale > 0 and math.isfinite(self.scale)):
            raise ConfigError(f"speed scale must be positive, got {self.scale}")
        if not (self.ramp_s >= 0 and math.isfinite(self.ramp_s)):
            raise ConfigError(f"ramp must be >= 0 s, got {self.ramp_s}")
        d = self.inner.duration_s
        ramp = min(self.ramp_s, d / self.scale)
        object.__setattr__(self, "_ramp", ramp)
        object.__setattr__(self, "duration_s", d / self.scale + ramp)

    def warp(self, t_s: float) -> tuple[float, float, float, float, float]:
        """tau [s of the inner trajectory] and its first four time derivatives at ``t_s``."""
        k, r, d = self.scale, self._ramp, self.inner.duration_s
        total = self.duration_s
        if t_s <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        if t_s >= total:
            return d, 0.0, 0.0, 0.0, 0.0
        if r > 0.0 and t_s < r:
            big_s, s, ds, dds, d3 = _smooth_step(t_s / r)
            return k * r * big_s, k * s, k * ds / r, k * dds / r**2, k * d3 / r**3
        if r > 0.0 and t_s > total - r:
            big_s, s, ds, dds, d3 = _smooth_step((total - t_s) / r)
            return d - k * r * big_s, k * s, -k * ds / r, k * dds / r**2, -k * d3 / r**3
        return k * r / 2.0 + k * (t_s - r), k, 0.0, 0.0, 0.0

    def __call__(self, t_s: float) -> FlatRef:
        tau, w1, w2, w3, w4 = self.warp(t_s)
        f = self.inner(tau)
        r1, r2, r3, r4 = f.vel_ned_m_s, f.acc_ned_m_s2, f.jerk_ned_m_s3, f.snap_ned_m_s4
        vel = _scaled(r1, w1)
        acc = _add(_scaled(r2, w1 * w1), _scaled(r1, w2))
        jerk = _add(_scaled(r3, w1**3), _scaled(r2, 3.0 * w1 * w2), _scaled(r1, w3))
        snap = _add(_scaled(r4, w1**4), _scaled(r3, 6.0 * w1 * w1 * w2),
                    _scaled(r2, 3.0 * w2 * w2 + 4.0 * w1 * w3), _scaled(r1, w4))
        return FlatRef(f.pos_ned_m, vel, acc, jerk, snap, f.yaw_rad, f.yaw_rate_rad_s * w1)


@dataclass(frozen=True, slots=True)
class Chain:
    """``first`` then ``second`` (its time starting at ``first.duration_s``)."""

    first: Trajectory
    second: Trajectory

    @property
    def duration_s(self) -> float:
        return self.first.duration_s + self.second.duration_s

    def __call__(self, t_s: float) -> FlatRef:
        d1 = self.first.duration_s
        return self.first(t_s) if t_s < d1 else self.second(t_s - d1)


@dataclass(frozen=True, slots=True)
class Offset:
    """``inner`` translated by ``offset_ned_m`` [m]."""

    inner: Trajectory
    offset_ned_m: Vec3

    @property
    def duration_s(self) -> float:
        return self.inner.duration_s

    def __call__(self, t_s: float) -> FlatRef:
        f = self.inner(t_s)
        return f._replace(pos_ned_m=_add(f.pos_ned_m, self.offset_ned_m))


def transit(start_ned_m: Vec3, end_ned_m: Vec3, speed_m_s: float, yaw_rad: float = 0.0,
            min_s: float = 2.0) -> MinimumJerk:
    """Rest-to-rest minimum-jerk leg from ``start`` to ``end`` at about ``speed_m_s`` average."""
    dist = math.dist(start_ned_m, end_ned_m)
    dur = max(min_s, dist / max(speed_m_s, 1e-3))
    return MinimumJerk((Waypoint(0.0, start_ned_m, yaw_rad), Waypoint(dur, end_ned_m, yaw_rad)))


def is_at_rest(traj: Trajectory, t_s: float, tol: float = 1e-6) -> bool:
    """True when velocity and acceleration of ``traj`` at ``t_s`` are (numerically) zero."""
    f = traj(t_s)
    return max(map(abs, (*f.vel_ned_m_s, *f.acc_ned_m_s2))) <= tol
