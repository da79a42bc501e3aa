"""Frame and attitude helpers over plain floats (NED world, FRD body, ZYX Euler, q = (w,x,y,z)).

Kept free of numpy: these run in the control loop on single vehicles, where tuples of floats
are several times faster than tiny arrays.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Mat3 = tuple[float, float, float, float, float, float, float, float, float]  # row-major


def euler_to_dcm(roll: float, pitch: float, yaw: float) -> Mat3:
    """Body(FRD)-to-NED rotation matrix R = Rz(yaw) Ry(pitch) Rx(roll), row-major [-]."""
    cf, sf = math.cos(roll), math.sin(roll)
    ct, st = math.cos(pitch), math.sin(pitch)
    cp, sp = math.cos(yaw), math.sin(yaw)
    return (
        ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp,
        ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp,
        -st, sf * ct, cf * ct,
    )


def dcm_to_euler(R: Mat3) -> Vec3:
    """ZYX Euler angles (roll, pitch, yaw) [rad] of a body-to-NED rotation matrix."""
    pitch = -math.asin(max(-1.0, min(1.0, R[6])))
    return math.atan2(R[7], R[8]), pitch, math.atan2(R[3], R[0])


def euler_to_quat(roll: float, pitch: float, yaw: float) -> Quat:
    """Hamilton quaternion (w, x, y, z) of ZYX Euler angles [rad], body-to-NED."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_to_euler(q: Quat) -> Vec3:
    """ZYX Euler angles (roll, pitch, yaw) [rad] of a (w, x, y, z) quaternion (normalised here)."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0 or not math.isfinite(n):
        raise ValueError("quaternion must be finite and non-zero")
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def wrap_pi(angle: float) -> float:
    """Wrap an angle to [-pi, pi) [rad]."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def euler_rates_to_body(roll: float, pitch: float, droll: float, dpitch: float,
                        dyaw: float) -> Vec3:
    """Body rates (p, q, r) FRD [rad/s] from ZYX Euler angle rates [rad/s]."""
    sf, cf = math.sin(roll), math.cos(roll)
    st, ct = math.sin(pitch), math.cos(pitch)
    return (droll - st * dyaw, cf * dpitch + sf * ct * dyaw, -sf * dpitch + cf * ct * dyaw)
