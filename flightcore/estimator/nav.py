"""Strapdown navigation over plain floats: the nominal state the error-state filter corrects.

Attitude errors are rotation vectors in the NED (world) frame: q_true = exp(dtheta) (x) q_est.
A rotation about NED down changes the ZYX yaw by exactly that angle and leaves roll and pitch.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from flightcore.frames import Mat3, Quat, Vec3

ZERO3: Vec3 = (0.0, 0.0, 0.0)


class NavState(NamedTuple):
    """The nominal navigation state (NED world, FRD body, q rotates FRD to NED)."""

    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    q_ned_frd: Quat
    gyro_bias_frd_rad_s: Vec3 = ZERO3
    accel_bias_frd_m_s2: Vec3 = ZERO3


def qmul(a: Quat, b: Quat) -> Quat:
    """Hamilton product a (x) b."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def qconj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def qnormalize(q: Quat) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def rotvec_to_quat(v: Vec3) -> Quat:
    """Unit quaternion of the rotation vector ``v`` [rad]."""
    a = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if a < 1e-9:
        return qnormalize((1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2]))
    s = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), v[0] * s, v[1] * s, v[2] * s)


def quat_to_rotvec(q: Quat) -> Vec3:
    """Rotation vector [rad] of a unit quaternion (shortest rotation)."""
    w, x, y, z = q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-9:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    k = 2.0 * math.atan2(s, w) / s
    return (x * k, y * k, z * k)


def quat_to_dcm(q: Quat) -> Mat3:
    """Row-major body(FRD)-to-NED rotation matrix of a unit quaternion."""
    w, x, y, z = q
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


def rotate(R: Mat3, v: Vec3) -> Vec3:
    return (R[0] * v[0] + R[1] * v[1] + R[2] * v[2],
            R[3] * v[0] + R[4] * v[1] + R[5] * v[2],
            R[6] * v[0] + R[7] * v[1] + R[8] * v[2])


def rotate_inverse(R: Mat3, v: Vec3) -> Vec3:
    return (R[0] * v[0] + R[3] * v[1] + R[6] * v[2],
            R[1] * v[0] + R[4] * v[1] + R[7] * v[2],
            R[2] * v[0] + R[5] * v[1] + R[8] * v[2])


def strapdown(nav: NavState, gyro_frd_rad_s: Vec3, accel_frd_m_s2: Vec3, dt: float,
              gravity_m_s2: float) -> NavState:
    """Advance the nominal state by one IMU sample of ``dt`` [s] (biases held).

    Attitude by the exact rotation of the bias-corrected rate; velocity with the specific force
    rotated at the mid-sample attitude plus gravity; position by the trapezoid rule.
    """
    bg, ba = nav.gyro_bias_frd_rad_s, nav.accel_bias_frd_m_s2
    dth = ((gyro_frd_rad_s[0] - bg[0]) * dt, (gyro_frd_rad_s[1] - bg[1]) * dt,
           (gyro_frd_rad_s[2] - bg[2]) * dt)
    q0 = nav.q_ned_frd
    q1 = qnormalize(qmul(q0, rotvec_to_quat(dth)))
    qm = qnormalize((q0[0] + q1[0], q0[1] + q1[1], q0[2] + q1[2], q0[3] + q1[3]))
    f = (accel_frd_m_s2[0] - ba[0], accel_frd_m_s2[1] - ba[1], accel_frd_m_s2[2] - ba[2])
    fn = rotate(quat_to_dcm(qm), f)
    v0 = nav.vel_ned_m_s
    v1 = (v0[0] + fn[0] * dt, v0[1] + fn[1] * dt, v0[2] + (fn[2] + gravity_m_s2) * dt)
    p0 = nav.pos_ned_m
    p1 = (p0[0] + 0.5 * (v0[0] + v1[0]) * dt, p0[1] + 0.5 * (v0[1] + v1[1]) * dt,
          p0[2] + 0.5 * (v0[2] + v1[2]) * dt)
    return NavState(p1, v1, q1, bg, ba)


def inject(nav: NavState, dx: tuple[float, ...]) -> NavState:
    """The nominal state with the 15-element error-state correction applied."""
    p, v, bg, ba = nav.pos_ned_m, nav.vel_ned_m_s, nav.gyro_bias_frd_rad_s, nav.accel_bias_frd_m_s2
    q = qnormalize(qmul(rotvec_to_quat((dx[6], dx[7], dx[8])), nav.q_ned_frd))
    return NavState((p[0] + dx[0], p[1] + dx[1], p[2] + dx[2]),
                    (v[0] + dx[3], v[1] + dx[4], v[2] + dx[5]), q,
                    (bg[0] + dx[9], bg[1] + dx[10], bg[2] + dx[11]),
                    (ba[0] + dx[12], ba[1] + dx[13], ba[2] + dx[14]))
