"""What to fly: a trajectory spec resolved to a shape, then anchored at the takeoff point.

Built-in shapes start where the vehicle hovers after takeoff (the shape's first point is placed
on the hover point). Waypoint files are relative to the takeoff point on the ground; a
minimum-jerk transit leg flies from the hover point to the first waypoint. All positions are
local NED [m] in the vehicle's LOCAL_POSITION_NED frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import NamedTuple

from flightcore.errors import ConfigError
from flightcore.frames import wrap_pi
from flightcore.trajectory import Hover, MinimumJerk, Trajectory, builtin
from tools.fly.shapes import Chain, Offset, Warped, is_at_rest, square, transit
from tools.fly.wpfile import is_waypoint_file, load_waypoints

Vec3 = tuple[float, float, float]
DEFAULT_RAMP_S = 3.0
TRANSIT_SPEED_M_S = 1.0


class YawMode(Enum):
    """Yaw setpoint policy."""

    HOLD = "hold"          # keep the heading the vehicle had when OFFBOARD started
    PATH = "path"          # the trajectory's own (absolute NED) yaw
    VELOCITY = "velocity"  # face the direction of travel (held when slower than 0.3 m/s)


class Anchor(Enum):
    """How a shape is placed in the local frame."""

    START = "start"        # shape's first point on the hover point
    GROUND = "ground"      # coordinates relative to the takeoff point on the ground


BUILTIN_NAMES = ("paper-helix", "circle", "figure-eight", "square", "hover", "line")
_ALIASES = {"helix": "paper-helix", "figure8": "figure-eight", "eight": "figure-eight"}


@dataclass(frozen=True, slots=True)
class TrajectorySpec:
    """User's choice: a built-in name or a waypoint file, timing and yaw options."""

    name: str
    duration_s: float | None = None
    speed_scale: float = 1.0
    yaw_mode: YawMode = YawMode.HOLD
    ramp_s: float = DEFAULT_RAMP_S


@dataclass(frozen=True, slots=True)
class Shape:
    """A resolved trajectory in its own frame (already time-scaled)."""

    label: str
    traj: Trajectory
    anchor: Anchor
    waypoint_times_s: tuple[float, ...] = ()   # natural mission points (waypoint files, square)


@dataclass(frozen=True, slots=True)
class Plan:
    """The anchored trajectory: absolute local NED over [0, duration_s]."""

    label: str
    traj: Trajectory
    transit_s: float
    waypoint_times_s: tuple[float, ...]
    yaw_mode: YawMode

    @property
    def duration_s(self) -> float:
        return self.traj.duration_s


class Setpoint(NamedTuple):
    """One SET_POSITION_TARGET_LOCAL_NED: local NED position [m], velocity [m/s], acceleration
    [m/s^2], yaw [rad] and yaw rate [rad/s]."""

    pos_ned_m: Vec3
    vel_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
    acc_ned_m_s2: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0


def resolve(spec: TrajectorySpec) -> Shape:
    """Resolve a spec to a shape; raises ConfigError for unknown names and bad files/values."""
    if spec.duration_s is not None and not (spec.duration_s > 0 and math.isfinite(spec.duration_s)):
        raise ConfigError(f"duration must be positive, got {spec.duration_s}")
    name = _ALIASES.get(spec.name, spec.name)
    times: tuple[float, ...] = ()
    if name in BUILTIN_NAMES:
        anchor = Anchor.START
        if name == "square":
            base: Trajectory = square(duration_s=spec.duration_s or 16.0)
        elif name == "hover":
            base = Hover(pos_ned_m=(0.0, 0.0, 0.0), duration_s=spec.duration_s or 10.0)
        else:
            base = builtin(name, duration_s=spec.duration_s)
        if isinstance(base, MinimumJerk):
            times = tuple(w.t_s for w in base.waypoints)
    elif is_waypoint_file(spec.name):
        anchor = Anchor.GROUND
        base = load_waypoints(spec.name)
        if spec.duration_s is not None:
            raise ConfigError("--duration applies to built-in trajectories; use --speed-scale "
                              "to fly a waypoint file faster or slower")
        times = tuple(w.t_s for w in base.waypoints)
    else:
        raise ConfigError(f"unknown trajectory {spec.name!r}: use one of "
                          f"{', '.join(BUILTIN_NAMES)} or a .csv/.json waypoint file")
    rest = is_at_rest(base, 0.0) and is_at_rest(base, base.duration_s)
    warped = Warped(base, spec.speed_scale, 0.0 if rest else spec.ramp_s)
    times = tuple(_unwarp(warped, t) for t in times)
    return Shape(name if anchor is Anchor.START else str(spec.name), warped, anchor, times)


def _unwarp(w: Warped, tau: float) -> float:
    """Wall time at which the warp reaches inner time ``tau`` (exact for ramp-free warps)."""
    return tau / w.scale if w.ramp_s == 0.0 else tau


def anchor(shape: Shape, hover_ned_m: Vec3, ground_ned_m: Vec3, yaw_mode: YawMode,
           transit_speed_m_s: float = TRANSIT_SPEED_M_S) -> Plan:
    """Place ``shape`` in the local frame given the hover point and the ground takeoff point."""
    p0 = shape.traj(0.0).pos_ned_m
    if shape.anchor is Anchor.START:
        offset = tuple(h - p for h, p in zip(hover_ned_m, p0, strict=True))
    else:
        offset = ground_ned_m
    main = Offset(shape.traj, offset)
    start = main(0.0).pos_ned_m
    if math.dist(start, hover_ned_m) < 0.05:
        return Plan(shape.label, main, 0.0, shape.waypoint_times_s, yaw_mode)
    leg = transit(hover_ned_m, start, transit_speed_m_s)
    t_leg = leg.duration_s
    return Plan(shape.label, Chain(leg, main), t_leg,
                tuple(t + t_leg for t in shape.waypoint_times_s), yaw_mode)


class SetpointSource:
    """Setpoints of ``plan`` at plan time t [s] with the yaw policy (stateful for VELOCITY)."""

    MIN_SPEED_FOR_YAW_M_S = 0.3

    def __init__(self, plan: Plan, yaw0_rad: float) -> None:
        self.plan = plan
        self.yaw0_rad = yaw0_rad
        self._yaw_last = yaw0_rad

    def __call__(self, t_s: float) -> Setpoint:
        f = self.plan.traj(min(max(t_s, 0.0), self.plan.duration_s))
        mode = self.plan.yaw_mode
        if mode is YawMode.PATH:
            yaw, rate = wrap_pi(f.yaw_rad), f.yaw_rate_rad_s
        elif mode is YawMode.VELOCITY:
            vn, ve = f.vel_ned_m_s[0], f.vel_ned_m_s[1]
            an, ae = f.acc_ned_m_s2[0], f.acc_ned_m_s2[1]
            sp2 = vn * vn + ve * ve
            if sp2 >= self.MIN_SPEED_FOR_YAW_M_S**2:
                self._yaw_last = math.atan2(ve, vn)
                rate = (vn * ae - ve * an) / sp2
            else:
                rate = 0.0
            yaw = self._yaw_last
        else:
            yaw, rate = self.yaw0_rad, 0.0
        return Setpoint(f.pos_ned_m, f.vel_ned_m_s, f.acc_ned_m_s2, yaw, rate)


def sample_points(plan: Plan, step_s: float = 2.0) -> tuple[tuple[float, Vec3], ...]:
    """Mission points (time [s], local NED [m]): the waypoints, or samples every ``step_s``."""
    if plan.waypoint_times_s:
        times = [plan.transit_s, *plan.waypoint_times_s]
    else:
        n = max(1, math.ceil((plan.duration_s - plan.transit_s) / step_s))
        times = [plan.transit_s + (plan.duration_s - plan.transit_s) * i / n
                 for i in range(n + 1)]
    pts: list[tuple[float, Vec3]] = []
    for t in times:
        p = plan.traj(t).pos_ned_m
        if not pts or math.dist(pts[-1][1], p) > 0.05 or t == times[-1]:
            pts.append((t, p))
    return tuple(pts)
