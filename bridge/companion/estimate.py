"""The autopilot's estimate as we receive it, merged, and predicted forward over the latency.

Parts arrive in separate messages with their own vehicle time stamps [s since the autopilot's
boot]: position/velocity (ODOMETRY or LOCAL_POSITION_NED), attitude/rates (ODOMETRY or
ATTITUDE_QUATERNION) and the accelerometer (HIGHRES_IMU). ``intake`` keeps the newest of each
(pure: state in, state out); ``predict`` carries every part to one vehicle time.

    decode(msg, t_rx_s) -> (Part, ...)          intake(state, part) -> state
    predict(state, t_vehicle_s, acc_ned_m_s2, rotor_speed) -> Estimate
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

from flightcore.frames import Quat, Vec3, quat_to_euler
from flightcore.stages import Estimate

GRAVITY_M_S2 = 9.80665
MAX_PREDICT_S = 0.25              # never extrapolate further than this [s]
ACC_DERIVE_DT_S = (0.002, 0.25)   # velocity differences this far apart give an acceleration [s]
IMU_TRUST_M_S2 = 1.0              # the IMU is used while it agrees with the velocities this well
IMU_AVERAGING = 0.1               # weight of one sample in the disagreement average
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
MAV_FRAME_LOCAL_FRD = 20


class PosPart(NamedTuple):
    """Position [m] and velocity [m/s] in local NED at vehicle time ``t_s`` [s]."""

    t_s: float
    t_rx_s: float                 # our monotonic receipt time [s]
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3


class AttPart(NamedTuple):
    """Attitude (FRD to NED) and body rates [rad/s] at vehicle time ``t_s`` [s]."""

    t_s: float
    t_rx_s: float
    q_ned_frd: Quat
    rate_frd_rad_s: Vec3


class ImuPart(NamedTuple):
    """Accelerometer (specific force, FRD) [m/s^2] at vehicle time ``t_s`` [s]."""

    t_s: float
    t_rx_s: float
    specific_force_frd_m_s2: Vec3


class IntakeState(NamedTuple):
    """Newest part of each kind, and the acceleration derived from successive velocities."""

    pos: PosPart | None = None
    att: AttPart | None = None
    imu: ImuPart | None = None
    acc_ned_m_s2: Vec3 | None = None      # from velocity differences (no IMU needed)
    imu_disagreement_m_s2: float = math.inf   # average |IMU acceleration - velocity derivative|
    count: int = 0

    @property
    def ready(self) -> bool:
        return self.pos is not None and self.att is not None

    def newest_rx_s(self) -> float:
        """Receipt time [s] of the older of position and attitude (the estimate's freshness)."""
        if self.pos is None or self.att is None:
            return -math.inf
        return min(self.pos.t_rx_s, self.att.t_rx_s)

    def t_s(self) -> float:
        """Vehicle time [s] of the older of position and attitude."""
        if self.pos is None or self.att is None:
            return -math.inf
        return min(self.pos.t_s, self.att.t_s)


Part = PosPart | AttPart | ImuPart


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _unit_quat(q: tuple[float, ...]) -> Quat | None:
    n = math.sqrt(sum(c * c for c in q))
    if not math.isfinite(n) or abs(n - 1.0) > 0.1:
        return None
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def propagate_attitude(q: Quat, rate_frd_rad_s: Vec3, dt_s: float) -> Quat:
    """``q`` turned by the constant body rate [rad/s] for ``dt_s`` [s] (exact exponential)."""
    wx, wy, wz = rate_frd_rad_s
    angle = math.sqrt(wx * wx + wy * wy + wz * wz) * dt_s
    if angle == 0.0:
        return q
    k = math.sin(0.5 * angle) / (angle / dt_s)
    bw, bx, by, bz = math.cos(0.5 * angle), wx * k, wy * k, wz * k
    aw, ax, ay, az = q
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def rotate(q: Quat, v: Vec3) -> Vec3:
    """``v`` rotated by unit quaternion ``q`` (FRD vector to NED when q is FRD-to-NED)."""
    w, x, y, z = q
    tx = 2.0 * (y * v[2] - z * v[1])
    ty = 2.0 * (z * v[0] - x * v[2])
    tz = 2.0 * (x * v[1] - y * v[0])
    return (v[0] + w * tx + (y * tz - z * ty), v[1] + w * ty + (z * tx - x * tz),
            v[2] + w * tz + (x * ty - y * tx))


def rotate_inv(q: Quat, v: Vec3) -> Vec3:
    """``v`` rotated by the inverse of unit quaternion ``q`` (NED vector to FRD)."""
    return rotate((q[0], -q[1], -q[2], -q[3]), v)


def decode_local_position(msg: Any, t_rx_s: float) -> PosPart | None:
    """LOCAL_POSITION_NED (time_boot_ms) -> PosPart; None when not finite."""
    vals = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
    if not _finite(*vals):
        return None
    return PosPart(msg.time_boot_ms / 1000.0, t_rx_s, vals[:3], vals[3:])


def decode_attitude_quaternion(msg: Any, t_rx_s: float) -> AttPart | None:
    """ATTITUDE_QUATERNION (time_boot_ms) -> AttPart; None when not a finite unit quaternion."""
    q = _unit_quat((msg.q1, msg.q2, msg.q3, msg.q4))
    rates = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
    if q is None or not _finite(*rates):
        return None
    return AttPart(msg.time_boot_ms / 1000.0, t_rx_s, q, rates)


def decode_odometry(msg: Any, t_rx_s: float) -> tuple[PosPart, AttPart] | None:
    """ODOMETRY (time_usec; pose in LOCAL_NED/FRD, velocity in BODY_FRD or LOCAL_NED)."""
    if msg.frame_id not in (MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_FRD):
        return None
    q = _unit_quat(tuple(msg.q))
    pos = (msg.x, msg.y, msg.z)
    vel = (msg.vx, msg.vy, msg.vz)
    rates = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
    if q is None or not _finite(*pos, *vel, *rates):
        return None
    if msg.child_frame_id == MAV_FRAME_BODY_FRD:
        vel = rotate(q, vel)
    elif msg.child_frame_id not in (MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_FRD):
        return None
    t = msg.time_usec / 1e6
    return PosPart(t, t_rx_s, pos, vel), AttPart(t, t_rx_s, q, rates)


def decode_highres_imu(msg: Any, t_rx_s: float) -> ImuPart | None:
    """HIGHRES_IMU (time_usec; xacc/yacc/zacc FRD) -> ImuPart; None when not finite."""
    acc = (msg.xacc, msg.yacc, msg.zacc)
    if not _finite(*acc) or not (msg.fields_updated & 0x7 or msg.fields_updated == 0):
        return None
    return ImuPart(msg.time_usec / 1e6, t_rx_s, acc)


PartsOf = Callable[[Any, float], tuple["Part", ...]]


def _one(decoder: Callable[[Any, float], Part | None]) -> PartsOf:
    def parts(msg: Any, t_rx_s: float) -> tuple[Part, ...]:
        part = decoder(msg, t_rx_s)
        return () if part is None else (part,)
    return parts


def _odometry_parts(msg: Any, t_rx_s: float) -> tuple[Part, ...]:
    return decode_odometry(msg, t_rx_s) or ()


DECODERS: dict[str, PartsOf] = {
    "ODOMETRY": _odometry_parts,
    "LOCAL_POSITION_NED": _one(decode_local_position),
    "ATTITUDE_QUATERNION": _one(decode_attitude_quaternion),
    "HIGHRES_IMU": _one(decode_highres_imu),
}


def decode(msg: Any, t_rx_s: float) -> tuple[Part, ...]:
    """The estimate parts in a pymavlink message (none for other messages or bad values)."""
    decoder = DECODERS.get(msg.get_type())
    return () if decoder is None else decoder(msg, t_rx_s)


def intake(state: IntakeState, part: Part) -> IntakeState:
    """Keep ``part`` if it is newer than what we hold (older or repeated stamps are dropped)."""
    if isinstance(part, PosPart):
        old = state.pos
        if old is not None and part.t_s <= old.t_s:
            return state
        acc = state.acc_ned_m_s2
        if old is not None and ACC_DERIVE_DT_S[0] <= part.t_s - old.t_s <= ACC_DERIVE_DT_S[1]:
            dt = part.t_s - old.t_s
            acc = tuple((b - a) / dt for a, b in zip(old.vel_ned_m_s, part.vel_ned_m_s,
                                                      strict=True))
        return state._replace(pos=part, acc_ned_m_s2=acc, count=state.count + 1)
    if isinstance(part, AttPart):
        if state.att is not None and part.t_s <= state.att.t_s:
            return state
        return state._replace(att=part, count=state.count + 1)
    if state.imu is not None and part.t_s <= state.imu.t_s:
        return state
    dis = state.imu_disagreement_m_s2
    if state.att is not None and state.acc_ned_m_s2 is not None:
        f = rotate(state.att.q_ned_frd, part.specific_force_frd_m_s2)
        a = state.acc_ned_m_s2
        d = math.dist((f[0], f[1], f[2] + GRAVITY_M_S2), a)
        dis = d if not math.isfinite(dis) else dis + IMU_AVERAGING * (d - dis)
    return state._replace(imu=part, imu_disagreement_m_s2=dis, count=state.count + 1)


def imu_fresh(state: IntakeState, max_age_s: float = 0.05) -> bool:
    """True when an accelerometer sample is within ``max_age_s`` [s] of the attitude's time
    and the IMU has agreed with the velocity derivative (an IMU stream that reports gravity
    only, or in another frame, is not used)."""
    return state.imu is not None and state.att is not None and \
        abs(state.imu.t_s - state.att.t_s) <= max_age_s and \
        state.imu_disagreement_m_s2 < IMU_TRUST_M_S2


def measured_acc_ned(state: IntakeState) -> Vec3 | None:
    """Kinematic acceleration [m/s^2, NED]: R f + g from the IMU, else from velocities."""
    if imu_fresh(state):
        assert state.imu is not None and state.att is not None
        f = rotate(state.att.q_ned_frd, state.imu.specific_force_frd_m_s2)
        return (f[0], f[1], f[2] + GRAVITY_M_S2)
    return state.acc_ned_m_s2


def predict(state: IntakeState, t_vehicle_s: float, acc_ned_m_s2: Vec3,
            rotor_speed_rad_s: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
            ) -> Estimate:
    """The estimate carried to vehicle time ``t_vehicle_s`` [s].

    Position and velocity follow constant acceleration ``acc_ned_m_s2`` [m/s^2] from their own
    stamp, the attitude follows its body rates from its stamp (each horizon clamped to
    [0, MAX_PREDICT_S]). The specific force is the accelerometer's, else the one implied by
    the derived acceleration. Raises ValueError before position and attitude have arrived.
    """
    pos, att = state.pos, state.att
    if pos is None or att is None:
        raise ValueError("no estimate yet (need position and attitude)")
    hp = min(max(t_vehicle_s - pos.t_s, 0.0), MAX_PREDICT_S)
    p, v, a = pos.pos_ned_m, pos.vel_ned_m_s, acc_ned_m_s2
    p = (p[0] + (v[0] + 0.5 * a[0] * hp) * hp, p[1] + (v[1] + 0.5 * a[1] * hp) * hp,
         p[2] + (v[2] + 0.5 * a[2] * hp) * hp)
    v = (v[0] + a[0] * hp, v[1] + a[1] * hp, v[2] + a[2] * hp)
    ha = min(max(t_vehicle_s - att.t_s, 0.0), MAX_PREDICT_S)
    q = propagate_attitude(att.q_ned_frd, att.rate_frd_rad_s, ha)
    if imu_fresh(state):
        assert state.imu is not None
        sf = state.imu.specific_force_frd_m_s2
    else:
        acc = state.acc_ned_m_s2 or a
        sf = rotate_inv(q, (acc[0], acc[1], acc[2] - GRAVITY_M_S2))
    return Estimate(p, v, quat_to_euler(q), att.rate_frd_rad_s, sf, rotor_speed_rad_s)


class ClockMap:
    """Vehicle clock minus ours [s] from the estimate's own stamps and receipt times.

    Each sample gives t_vehicle - t_rx = offset - delay <= offset; the largest over the last
    ``window_s`` [s] is the offset less the smallest delay (add the link's one-way delay from
    TIMESYNC to get the offset itself). The window follows a drifting vehicle clock within
    ``window_s``; a drop of more than ``jump_s`` (a frozen SITL pauses its time) restarts it.
    """

    def __init__(self, window_s: float = 1.0, jump_s: float = 0.5) -> None:
        self.window_s = window_s
        self.jump_s = jump_s              # a drop this large: the vehicle clock paused
        self._samples: deque[tuple[float, float]] = deque()   # (t_rx, t_vehicle - t_rx)
        self._offset = -math.inf          # one float: readable from another thread

    def add(self, t_vehicle_s: float, t_rx_s: float) -> None:
        d = t_vehicle_s - t_rx_s
        q = self._samples
        if q and d < q[0][1] - self.jump_s:  # the vehicle clock stood still: start afresh
            q.clear()                         # (a merely late sample is overtaken by the next)
        while q and q[-1][1] <= d:          # a monotonic deque: the front is the maximum
            q.pop()
        q.append((t_rx_s, d))
        while q[0][0] < t_rx_s - self.window_s:
            q.popleft()
        self._offset = q[0][1]

    def offset_s(self) -> float:
        """The current estimate (-inf before the first sample)."""
        return self._offset


class TimesyncSample(NamedTuple):
    """One TIMESYNC round trip: our receipt time [s], round trip [s], vehicle minus ours [s]."""

    t_s: float
    rtt_s: float
    offset_s: float


class VehicleClock(NamedTuple):
    """Vehicle clock minus ours [s], the one-way link delay [s] and where the offset came from."""

    offset_s: float
    one_way_s: float
    source: str                    # "timesync" | "stamps"


class StampBias(NamedTuple):
    """One TIMESYNC round trip against the estimate stamps: TIMESYNC's offset minus the
    stamps' offset at that moment [s] (how the autopilot stamps, e.g. +2 ms when it stamps a
    state before its time), at our time ``t_s`` [s] with round trip ``rtt_s`` [s]."""

    t_s: float
    rtt_s: float
    bias_s: float


def stamp_bias(sample: TimesyncSample, stamps_offset_s: float) -> StampBias:
    """The bias of the stamps seen by one TIMESYNC round trip (``stamps_offset_s`` is the
    ``ClockMap`` offset when the round trip came back)."""
    return StampBias(sample.t_s, sample.rtt_s, sample.offset_s - stamps_offset_s)


def vehicle_clock(stamps_offset_s: float, biases: Sequence[StampBias], one_way_s: float,
                  now_s: float, window_s: float = 10.0, rtt_max_s: float = 0.05,
                  max_bias_s: float = 0.02) -> VehicleClock:
    """The vehicle clock as seen from ours at ``now_s`` [s].

    The estimate stamps (``ClockMap``: offset less the smallest stamp-to-receipt delay) follow
    a vehicle clock that pauses (a simulator frozen by its host); TIMESYNC (PX4's
    MavlinkTimesync, and the clock the tracking error is measured on) says how far the stamps
    themselves are off: a simulator that stamps the state it has just computed for the end of
    its step sends it before its stamp's time (2 ms ahead at 500 Hz: 10 mm of lag along a
    5 m/s path). So: the stamps' offset plus the bias measured by the quickest recent round
    trip (under ``rtt_max_s``, within ``window_s``, at most ``max_bias_s``), else plus the
    one-way delay ``one_way_s`` [s] alone.
    """
    good = [b for b in biases if b.rtt_s < rtt_max_s and now_s - b.t_s < window_s
            and abs(b.bias_s) <= max_bias_s]
    if good:
        best = min(good, key=lambda b: b.rtt_s)
        return VehicleClock(stamps_offset_s + best.bias_s, best.rtt_s / 2.0, "timesync")
    return VehicleClock(stamps_offset_s + one_way_s, one_way_s, "stamps")
