"""Straight-line setpoint generators for the auto modes (takeoff, land, RTL, mission, goto).

A ``Segment`` moves the position setpoint from ``start`` to ``end`` on a trapezoidal speed
profile (acceleration ``acc_m_s2`` up to ``speed_m_s``), with velocity and acceleration
feed-forward, so the cascade tracks it without the overshoot of a position step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightcore.frames import Vec3
from flightcore.stages import PositionTarget


@dataclass(frozen=True, slots=True)
class Segment:
    """A trapezoidal-speed straight line from ``start`` to ``end`` (NED [m]) beginning at t0."""

    start: Vec3
    end: Vec3
    speed_m_s: float
    acc_m_s2: float
    t0_s: float
    yaw_rad: float | None = None

    @property
    def length_m(self) -> float:
        return math.dist(self.start, self.end)

    def _profile(self) -> tuple[float, float, float]:
        """(peak speed [m/s], accel time [s], cruise time [s])."""
        d, v, a = self.length_m, self.speed_m_s, self.acc_m_s2
        if d <= 0.0:
            return 0.0, 0.0, 0.0
        if v * v / a > d:                         # triangle: never reaches cruise speed
            v = math.sqrt(d * a)
        ta = v / a
        tc = (d - v * ta) / v
        return v, ta, tc

    @property
    def duration_s(self) -> float:
        v, ta, tc = self._profile()
        return 2.0 * ta + tc if v > 0.0 else 0.0

    def done(self, t_s: float) -> bool:
        return t_s - self.t0_s >= self.duration_s

    def sample(self, t_s: float) -> PositionTarget:
        """Setpoint at ``t_s`` (held at ``end`` after the segment)."""
        d = self.length_m
        v, ta, tc = self._profile()
        tau = t_s - self.t0_s
        if d <= 0.0 or tau >= 2.0 * ta + tc:
            return PositionTarget(self.end, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                  yaw_rad=self.yaw_rad)
        a = self.acc_m_s2
        if tau <= 0.0:
            s, sd, sdd = 0.0, 0.0, 0.0
        elif tau < ta:
            s, sd, sdd = 0.5 * a * tau * tau, a * tau, a
        elif tau < ta + tc:
            s, sd, sdd = 0.5 * v * ta + v * (tau - ta), v, 0.0
        else:
            r = 2.0 * ta + tc - tau
            s, sd, sdd = d - 0.5 * a * r * r, a * r, -a
        u = tuple((e - b) / d for b, e in zip(self.start, self.end, strict=True))
        pos = (self.start[0] + u[0] * s, self.start[1] + u[1] * s, self.start[2] + u[2] * s)
        return PositionTarget(pos, (u[0] * sd, u[1] * sd, u[2] * sd),
                              (u[0] * sdd, u[1] * sdd, u[2] * sdd), yaw_rad=self.yaw_rad)


def line(start: Vec3, end: Vec3, t0_s: float, *, speed_xy: float, speed_up: float,
         speed_down: float, acc_m_s2: float, yaw_rad: float | None = None) -> Segment:
    """A segment whose speed respects the horizontal, climb and descent limits [m/s]."""
    dn = end[2] - start[2]
    dh = math.hypot(end[0] - start[0], end[1] - start[1])
    d = math.hypot(dh, dn)
    if d <= 0.0:
        return Segment(start, end, speed_xy, acc_m_s2, t0_s, yaw_rad)
    limits = [speed_xy * d / dh] if dh > 1e-9 else []
    if dn < -1e-9:
        limits.append(speed_up * d / -dn)
    elif dn > 1e-9:
        limits.append(speed_down * d / dn)
    return Segment(start, end, min(limits), acc_m_s2, t0_s, yaw_rad)
