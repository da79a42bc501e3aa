"""Offboard setpoints with PX4 semantics: type_mask decoding, frames, extrapolation, loss.

SET_POSITION_TARGET_LOCAL_NED type_mask bits (set = ignore): 0-2 position x/y/z, 3-5 velocity,
6-8 acceleration, 9 force (refused with an acceleration), 10 yaw, 11 yaw rate. Frames:
MAV_FRAME_LOCAL_NED (1) and MAV_FRAME_BODY_NED (8: no position, velocity/acceleration rotated
from the body by the current attitude), as PX4's mavlink receiver. Between setpoints the last
one is extrapolated with its velocity and acceleration (PX4 holds it), so a 50 Hz stream tracks
like the offline loop.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from dataclasses import dataclass, replace
from enum import Enum
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mav

from bridge.topics import OffboardStatus
from flightcore.frames import Quat, Vec3, euler_to_dcm
from flightcore.stages import AttitudeTarget, Estimate, PositionTarget

FRAME_LOCAL_NED = mav.MAV_FRAME_LOCAL_NED
FRAME_BODY_NED = mav.MAV_FRAME_BODY_NED
SUPPORTED_FRAMES = (FRAME_LOCAL_NED, FRAME_BODY_NED)

POS_IGNORE = (mav.POSITION_TARGET_TYPEMASK_X_IGNORE, mav.POSITION_TARGET_TYPEMASK_Y_IGNORE,
              mav.POSITION_TARGET_TYPEMASK_Z_IGNORE)
VEL_IGNORE = (mav.POSITION_TARGET_TYPEMASK_VX_IGNORE, mav.POSITION_TARGET_TYPEMASK_VY_IGNORE,
              mav.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
ACC_IGNORE = (mav.POSITION_TARGET_TYPEMASK_AX_IGNORE, mav.POSITION_TARGET_TYPEMASK_AY_IGNORE,
              mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
FORCE_SET = mav.POSITION_TARGET_TYPEMASK_FORCE_SET
YAW_IGNORE = mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE
YAW_RATE_IGNORE = mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE

# SET_ATTITUDE_TARGET type_mask (set = ignore)
ATT_ROLL_RATE_IGNORE = mav.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
ATT_PITCH_RATE_IGNORE = mav.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
ATT_YAW_RATE_IGNORE = mav.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
ATT_THRUST_IGNORE = mav.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
ATT_ATTITUDE_IGNORE = mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
ATT_THRUST_BODY_SET = 32           # ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET (MAVLink 2021)
ATT_THRUST_BODY_OFFSET = 39        # thrust_body float[3] after the 39 base payload bytes
ATT_THRUST_BODY_END = ATT_THRUST_BODY_OFFSET + 12

MAX_POS_M = 1.0e4          # |position| accepted [m]
MAX_VEL_M_S = 50.0         # |velocity| accepted [m/s]
MAX_ACC_M_S2 = 50.0        # |acceleration| accepted [m/s^2]
MAX_RATE_RAD_S = 20.0      # |body or yaw rate| accepted [rad/s]
MAX_JERK = 200.0           # clamp on the estimated jerk [m/s^3]
MAX_JERK_DT_S = 0.25       # setpoints further apart give no jerk estimate [s]
MIN_JERK_DT_S = 0.004      # arrivals closer than this are bunched, not sampled [s]


class Reject(Enum):
    """Why a setpoint message was dropped (counted in the vehicle's stats)."""

    NON_FINITE = "non-finite field"
    OUT_OF_RANGE = "out of range"
    FRAME = "unsupported frame"
    FORCE = "force setpoint unsupported"
    EMPTY = "type_mask ignores everything"
    BAD_QUAT = "invalid quaternion"


class Axis(NamedTuple):
    """One axis of a position setpoint: None = ignored."""

    pos: float | None
    vel: float | None
    acc: float | None


@dataclass(frozen=True, slots=True)
class PositionSetpoint:
    """A decoded SET_POSITION_TARGET_LOCAL_NED in LOCAL_NED, stamped with its arrival time."""

    axes: tuple[Axis, Axis, Axis]
    yaw_rad: float | None
    yaw_rate_rad_s: float | None
    type_mask: int
    t_s: float                       # vehicle time of arrival [s]
    jerk: Vec3 = (0.0, 0.0, 0.0)     # estimated from successive accelerations [m/s^3]
    sender_ms: int = 0               # the message's time_boot_ms (sender clock; 0 = unset)

    def with_jerk_from(self, prev: PositionSetpoint | AttitudeSetpoint | None
                       ) -> PositionSetpoint:
        """This setpoint with the jerk estimated from ``prev`` (finite difference of the
        acceleration feed-forward; zero when either lacks it or they are far apart)."""
        if not isinstance(prev, PositionSetpoint):
            return self
        # Sample spacing: the sender's time_boot_ms when it fills it (immune to packets
        # bunched by the network or the sender's scheduler), else the arrival times.
        dt = (self.sender_ms - prev.sender_ms) * 1e-3
        if not (self.sender_ms and prev.sender_ms and 0.0 < dt <= MAX_JERK_DT_S):
            dt = self.t_s - prev.t_s
            if dt < MIN_JERK_DT_S:            # bunched arrivals: keep the previous estimate
                return replace(self, jerk=prev.jerk)
        if not 0.0 < dt <= MAX_JERK_DT_S:
            return self
        j = []
        for a, b in zip(self.axes, prev.axes, strict=True):
            if a.acc is None or b.acc is None:
                j.append(0.0)
            else:
                j.append(max(-MAX_JERK, min(MAX_JERK, (a.acc - b.acc) / dt)))
        return replace(self, jerk=(j[0], j[1], j[2]))

    def target(self, t_s: float, est: Estimate, held_yaw: float, horizon_s: float
               ) -> PositionTarget:
        """The PositionTarget at ``t_s``, extrapolated from arrival with velocity/acceleration.

        Axes without a position are flown on velocity (the position term is cancelled by using
        the estimate); axes with nothing at all hold zero velocity.
        """
        dt = min(max(t_s - self.t_s, 0.0), horizon_s)
        pos: list[float] = []
        vel: list[float] = []
        acc: list[float] = []
        for i, ax in enumerate(self.axes):
            a = ax.acc if ax.acc is not None else 0.0
            j = self.jerk[i]
            v0 = ax.vel
            moving = v0 is not None or ax.acc is not None
            if ax.pos is not None:
                v = v0 if v0 is not None else 0.0
                pos.append(ax.pos + (v + (0.5 * a + j * dt / 6.0) * dt) * dt if moving
                           else ax.pos)
                vel.append(v + (a + 0.5 * j * dt) * dt if moving else 0.0)
            elif v0 is not None:
                pos.append(est.pos_ned_m[i])
                vel.append(v0 + (a + 0.5 * j * dt) * dt)
            elif ax.acc is not None:
                pos.append(est.pos_ned_m[i])
                vel.append(est.vel_ned_m_s[i])
            else:
                pos.append(est.pos_ned_m[i])
                vel.append(0.0)
            acc.append(a + j * dt)
        if self.yaw_rad is not None:
            rate = self.yaw_rate_rad_s or 0.0
            yaw: float | None = self.yaw_rad + rate * dt
        elif self.yaw_rate_rad_s is not None:
            yaw = None
        else:
            yaw = held_yaw
        return PositionTarget(_v3(pos), _v3(vel), _v3(acc), self.jerk, yaw,
                              self.yaw_rate_rad_s)


@dataclass(frozen=True, slots=True)
class AttitudeSetpoint:
    """A decoded SET_ATTITUDE_TARGET (quaternion and/or body rates, normalised thrust)."""

    q_ned_frd: Quat | None
    rate_frd_rad_s: Vec3
    thrust: float                    # normalised collective thrust: 1 = full thrust
    t_s: float

    def target(self, t_s: float, max_thrust_n: float) -> AttitudeTarget:
        return AttitudeTarget(self.q_ned_frd, self.rate_frd_rad_s,
                              self.thrust * max_thrust_n, self.t_s)


def _v3(v: list[float]) -> Vec3:
    return (v[0], v[1], v[2])


def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def decode_position_target(msg: object, t_s: float, euler_rad: Vec3
                           ) -> PositionSetpoint | Reject:
    """Decode SET_POSITION_TARGET_LOCAL_NED as PX4's
    MavlinkReceiver::handle_message_set_position_target_local_ned, into LOCAL_NED.

    LOCAL_NED: each field not ignored is used. BODY_NED: positions are not used; velocity
    (acceleration) only when all three of its fields are, rotated from the body to NED by the
    current attitude ``euler_rad``. FORCE_SET is refused only with an acceleration used;
    nothing used (a yaw-only target included) is EMPTY. Non-finite or out-of-range used fields
    are refused (bad input).
    """
    m = msg
    mask = int(m.type_mask)                                    # type: ignore[attr-defined]
    frame = int(m.coordinate_frame)                            # type: ignore[attr-defined]
    if frame not in SUPPORTED_FRAMES:
        return Reject.FRAME
    vals = (m.x, m.y, m.z, m.vx, m.vy, m.vz, m.afx, m.afy, m.afz)   # type: ignore[attr-defined]
    groups = (POS_IGNORE, VEL_IGNORE, ACC_IGNORE)
    used: list[list[float | None]] = [[None] * 3 for _ in range(3)]
    body = frame == FRAME_BODY_NED
    for g, bits in enumerate(groups):
        if body and (g == 0 or mask & (bits[0] | bits[1] | bits[2])):
            continue                          # BODY_NED: no position; vectors all or nothing
        for i, bit in enumerate(bits):
            if mask & bit:
                continue
            v = float(vals[3 * g + i])
            if not math.isfinite(v):
                return Reject.NON_FINITE
            limit = (MAX_POS_M, MAX_VEL_M_S, MAX_ACC_M_S2)[g]
            if abs(v) > limit:
                return Reject.OUT_OF_RANGE
            used[g][i] = v
    if any(a is not None for a in used[2]) and mask & FORCE_SET:
        return Reject.FORCE
    if all(x is None for grp in used for x in grp):
        return Reject.EMPTY
    yaw = None if mask & YAW_IGNORE else float(m.yaw)          # type: ignore[attr-defined]
    rate = None if mask & YAW_RATE_IGNORE else float(m.yaw_rate)  # type: ignore[attr-defined]
    for x, lim in ((yaw, 4 * math.pi), (rate, MAX_RATE_RAD_S)):
        if x is None:
            continue
        if not math.isfinite(x):
            return Reject.NON_FINITE
        if abs(x) > lim:
            return Reject.OUT_OF_RANGE
    if body:
        R = euler_to_dcm(*euler_rad)
        for g in (1, 2):
            if used[g][0] is not None:
                bx, by, bz = (used[g][0] or 0.0), (used[g][1] or 0.0), (used[g][2] or 0.0)
                used[g] = [R[0] * bx + R[1] * by + R[2] * bz, R[3] * bx + R[4] * by + R[5] * bz,
                           R[6] * bx + R[7] * by + R[8] * bz]
    axes = tuple(Axis(used[0][i], used[1][i], used[2][i]) for i in range(3))
    return PositionSetpoint(axes, yaw, rate, mask, t_s,          # type: ignore[arg-type]
                            sender_ms=int(getattr(m, "time_boot_ms", 0)))


def thrust_body_of(msg: object) -> Vec3:
    """SET_ATTITUDE_TARGET.thrust_body (MAVLink 2 extension, newer than this pymavlink's
    dialect): read from the received frame's payload (zeros when the sender left it out)."""
    raw = getattr(msg, "_msgbuf", None)
    buf = bytes(raw) if raw is not None else b""
    if len(buf) < 10 or buf[0] != 0xFD:                        # MAVLink 1: no extensions
        return (0.0, 0.0, 0.0)
    payload = buf[10:10 + buf[1]].ljust(ATT_THRUST_BODY_END, b"\0")
    x, y, z = struct.unpack_from("<3f", payload, ATT_THRUST_BODY_OFFSET)
    return (x, y, z)


def decode_attitude_target(msg: object, t_s: float) -> AttitudeSetpoint | Reject:
    """Decode SET_ATTITUDE_TARGET as PX4's MavlinkReceiver::handle_message_set_attitude_target.

    The quaternion when not ignored (the yaw rate as its feed-forward), else body rates when
    roll and pitch rates are both given (a yaw-rate-only target is nothing: EMPTY). Thrust is
    normalised (1 = full collective thrust): -thrust_body[2] when THRUST_BODY_SET (bit 5, with
    an attitude), else ``thrust``, and 0 when the throttle is ignored (PX4 zero-fills it).
    """
    m = msg
    mask = int(m.type_mask)                                    # type: ignore[attr-defined]
    attitude = not mask & ATT_ATTITUDE_IGNORE
    body_rates = not mask & (ATT_ROLL_RATE_IGNORE | ATT_PITCH_RATE_IGNORE)
    if not attitude and not body_rates:
        return Reject.EMPTY
    q: Quat | None = None
    if attitude:
        qq = tuple(float(c) for c in m.q)                      # type: ignore[attr-defined]
        if not _finite(*qq):
            return Reject.NON_FINITE
        n = math.sqrt(sum(c * c for c in qq))
        if not 0.9 < n < 1.1:
            return Reject.BAD_QUAT
        q = (qq[0] / n, qq[1] / n, qq[2] / n, qq[3] / n)
    rates = []
    for bit, name in ((ATT_ROLL_RATE_IGNORE, "body_roll_rate"),
                      (ATT_PITCH_RATE_IGNORE, "body_pitch_rate"),
                      (ATT_YAW_RATE_IGNORE, "body_yaw_rate")):
        if mask & bit or (attitude and bit != ATT_YAW_RATE_IGNORE):
            rates.append(0.0)
            continue
        r = float(getattr(m, name))
        if not math.isfinite(r):
            return Reject.NON_FINITE
        if abs(r) > MAX_RATE_RAD_S:
            return Reject.OUT_OF_RANGE
        rates.append(r)
    if attitude and mask & ATT_THRUST_BODY_SET:
        thrust = -thrust_body_of(m)[2]
    elif not mask & ATT_THRUST_IGNORE:
        thrust = float(m.thrust)                               # type: ignore[attr-defined]
    else:
        thrust = 0.0
    if not math.isfinite(thrust):
        return Reject.NON_FINITE
    if not 0.0 <= thrust <= 1.0:
        return Reject.OUT_OF_RANGE
    return AttitudeSetpoint(q, (rates[0], rates[1], rates[2]), thrust, t_s)


class AxisKind(Enum):
    """How one axis of a position setpoint is flown."""

    POSITION = "position"          # position given (with optional velocity/acceleration)
    VELOCITY = "velocity"          # velocity given, no position
    ACCELERATION = "acceleration"  # acceleration only
    NONE = "none"                  # nothing given: hold where it is


def axis_kind(ax: Axis) -> AxisKind:
    if ax.pos is not None:
        return AxisKind.POSITION
    if ax.vel is not None:
        return AxisKind.VELOCITY
    if ax.acc is not None:
        return AxisKind.ACCELERATION
    return AxisKind.NONE


class VelocityShaper:
    """Reference for axes without a position: a jerk-limited velocity and its integral.

    A velocity step becomes an S-curve: its acceleration limited (MPC_ACC_HOR) and changed at a
    limited jerk (MPC_JERK_MAX), and the integrated position becomes the position reference,
    so velocity setpoints are flown with the full position/velocity loop instead of a bare
    velocity loop that saturates the tilt on a step. Without the jerk limit the reference's
    acceleration stepped, the attitude had to jump with it, and a body-frame (BODY_NED)
    stream, whose velocity is rotated by the pitch, fed the pitch back into the setpoint: +-50
    deg in lockstep, a flip under load.
    Axes with nothing commanded hold the position where they were released.
    """

    def __init__(self) -> None:
        self.kinds: tuple[AxisKind, ...] = ()
        self.p = [0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0]
        self.a = [0.0, 0.0, 0.0]

    def reset(self) -> None:
        self.kinds = ()

    def _accelerate(self, i: int, want: float, dt: float, acc_max: float, jerk_max: float
                    ) -> float:
        """Axis ``i``'s reference acceleration [m/s^2] for the next ``dt`` towards velocity
        ``want``: at most ``acc_max``, changed by at most ``jerk_max`` [m/s^3] a second, and
        never more than a ramp down in steps of ``jerk_max dt`` can still bring to zero on
        ``want`` (after this step at ``a``, such a ramp covers a^2/(2j) - a dt/2)."""
        err = want - self.v[i]
        step = jerk_max * dt
        if abs(err) <= step * dt:                   # within one jerk step: land on it
            a = err / dt
        else:
            a_stop = jerk_max * (math.sqrt(0.25 * dt * dt + 2.0 * abs(err) / jerk_max)
                                 - 0.5 * dt)
            a_stop = math.copysign(min(acc_max, a_stop), err)
            a = self.a[i] + max(-step, min(step, a_stop - self.a[i]))
        self.a[i] = a
        return a

    def shape(self, sp: PositionSetpoint, target: PositionTarget, est: Estimate, dt: float,
              acc_max: float, jerk_max: float) -> PositionTarget:
        kinds = tuple(axis_kind(ax) for ax in sp.axes)
        for i, kind in enumerate(kinds):
            if not self.kinds or self.kinds[i] is not kind:
                self.p[i] = est.pos_ned_m[i]
                self.v[i] = est.vel_ned_m_s[i] if kind is AxisKind.VELOCITY else 0.0
                self.a[i] = 0.0
        self.kinds = kinds
        if all(k in (AxisKind.POSITION, AxisKind.ACCELERATION) for k in kinds):
            return target
        pos = list(target.pos_ned_m or est.pos_ned_m)
        vel = list(target.vel_ned_m_s or (0.0, 0.0, 0.0))
        acc = list(target.acc_ned_m_s2 or (0.0, 0.0, 0.0))
        for i, kind in enumerate(kinds):
            if kind is AxisKind.VELOCITY:
                a = self._accelerate(i, vel[i], dt, acc_max, jerk_max)
                self.p[i] += (self.v[i] + 0.5 * a * dt) * dt
                self.v[i] += a * dt
                pos[i], vel[i] = self.p[i], self.v[i]
                acc[i] += a
            elif kind is AxisKind.NONE:
                pos[i], vel[i] = self.p[i], 0.0
            if kind in (AxisKind.VELOCITY, AxisKind.NONE):
                # keep the reference within reach (bounded approach after an obstruction)
                err = pos[i] - est.pos_ned_m[i]
                if abs(err) > 2.0:
                    self.p[i] = pos[i] = est.pos_ned_m[i] + math.copysign(2.0, err)
        return target._replace(pos_ned_m=_v3(pos), vel_ned_m_s=_v3(vel), acc_ned_m_s2=_v3(acc))


class LocalFields(NamedTuple):
    """SET_POSITION_TARGET_LOCAL_NED fields (what ``decode_position_target`` reads)."""

    coordinate_frame: int
    type_mask: int
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    afx: float
    afy: float
    afz: float
    yaw: float
    yaw_rate: float


FRAME_GLOBAL_INT = mav.MAV_FRAME_GLOBAL_INT
FRAME_GLOBAL_RELATIVE_ALT_INT = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def global_to_local(msg: object, origin: object, home_alt_m: float) -> LocalFields | Reject:
    """SET_POSITION_TARGET_GLOBAL_INT to LOCAL_NED fields (frames GLOBAL_INT and
    GLOBAL_RELATIVE_ALT_INT; latitude and longitude must both be used or both ignored)."""
    from bridge.geo import Geo, to_ned
    m = msg
    frame = int(m.coordinate_frame)                            # type: ignore[attr-defined]
    if frame not in (FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT):
        return Reject.FRAME
    mask = int(m.type_mask)                                    # type: ignore[attr-defined]
    lat_used, lon_used, alt_used = (not mask & 1), (not mask & 2), (not mask & 4)
    if lat_used != lon_used:
        return Reject.EMPTY
    assert isinstance(origin, Geo)
    x = y = z = 0.0
    alt = float(m.alt)                                         # type: ignore[attr-defined]
    if alt_used:
        if not math.isfinite(alt):
            return Reject.NON_FINITE
        if frame == FRAME_GLOBAL_RELATIVE_ALT_INT:
            alt += home_alt_m
    else:
        alt = origin.alt_m
    if lat_used:
        lat = int(m.lat_int) * 1e-7                            # type: ignore[attr-defined]
        lon = int(m.lon_int) * 1e-7                            # type: ignore[attr-defined]
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return Reject.OUT_OF_RANGE
        x, y, z = to_ned(origin, lat, lon, alt)
    else:
        z = origin.alt_m - alt
    return LocalFields(FRAME_LOCAL_NED, mask, x, y, z, float(m.vx), float(m.vy),  # type: ignore
                       float(m.vz), float(m.afx), float(m.afy), float(m.afz),  # type: ignore
                       float(m.yaw), float(m.yaw_rate))                        # type: ignore


class OffboardInput:
    """The offboard setpoint stream (PX4 offboard_control_mode + trajectory_setpoint input).

    Holds the last valid setpoint and its arrival time, its liveness, and the velocity shaper;
    ``target`` turns it into the setpoint the controller flies. Decides nothing about modes.
    """

    def __init__(self, stats: Counter[str]) -> None:
        self.stats = stats
        self.sp: PositionSetpoint | AttitudeSetpoint | None = None
        self.sp_t = -math.inf
        self.shaper = VelocityShaper()       # reference for velocity-only setpoint axes
        self.fresh = False                   # a setpoint not yet used by a control step
        self.used = False                    # set by the step that first used one

    def accept(self, sp: PositionSetpoint | AttitudeSetpoint | Reject, kind: str) -> None:
        """Take a decoded setpoint (a Reject is counted and dropped)."""
        if isinstance(sp, Reject):
            self.stats[f"bad_{kind}_{sp.name.lower()}"] += 1
            self.stats["bad_input"] += 1
            return
        if isinstance(sp, PositionSetpoint):
            sp = sp.with_jerk_from(self.sp)
        self.sp = sp
        self.sp_t = sp.t_s
        self.fresh = True
        self.stats[f"rx_{kind}"] += 1

    def attitude_controlled(self) -> bool:
        """The attitude is controlled (all but a body-rate-only setpoint; PX4
        vehicle_control_mode.flag_control_attitude_enabled in OFFBOARD)."""
        sp = self.sp
        return not (isinstance(sp, AttitudeSetpoint) and sp.q_ned_frd is None)

    def live(self, now_s: float, timeout_s: float) -> bool:
        return self.sp is not None and now_s - self.sp_t <= timeout_s

    def status(self, now_s: float, timeout_s: float) -> OffboardStatus:
        return OffboardStatus(self.live(now_s, timeout_s), self.sp_t)

    def target(self, est: Estimate, t: float, *, held_yaw: float, timeout_s: float, dt: float,
               acc_max: float, jerk_max: float, on_ground: bool, max_thrust_n: float
               ) -> PositionTarget | AttitudeTarget | None:
        """The setpoint to fly now (None = idle: nothing yet, or a setpoint on the ground)."""
        sp = self.sp
        if sp is None:
            return None
        if isinstance(sp, AttitudeSetpoint):
            return sp.target(t, max_thrust_n)
        target = sp.target(t, est, held_yaw, timeout_s)
        target = self.shaper.shape(sp, target, est, dt, acc_max, jerk_max)
        if on_ground and target.pos_ned_m is not None \
                and target.pos_ned_m[2] > -0.3 and (target.vel_ned_m_s or (0, 0, 0))[2] >= -0.1:
            return None                      # setpoint on the ground: stay at idle
        return target
