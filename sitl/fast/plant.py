"""The plant as compiled kernels: ``sitl.dynamics.f``, ``sitl.motors``, RK4 (``sitl.integrators``),
``sitl.plant.Plant.step`` (ground contact, failure checks), ``specific_force_frd`` and
``sitl.disturbances.exogenous``, each in the reference's operation order.

States are tuples of 12 floats, rotor speeds tuples of 4, the exogenous input a tuple of 13.
"""

from __future__ import annotations

import math

from flightcore.fast import njit
from flightcore.fast.estimator import qmul, quat_to_rotvec
from flightcore.fast.kernels import euler_to_quat, pymax, pymin, pysquare
from sitl.fast.layout import (
    FA_ROTOR,
    FA_T,
    PP_ARM,
    PP_B,
    PP_C,
    PP_COS_CRASH_TILT,
    PP_COS_MAX_TILT,
    PP_CRASH_SPEED,
    PP_D,
    PP_G,
    PP_GAMMA,
    PP_H_DOWN,
    PP_H_UP,
    PP_HI,
    PP_IR,
    PP_IXX,
    PP_IYY,
    PP_IZZ,
    PP_LO,
    PP_M,
    PP_TWO,
    PR_DUR,
    PR_MAG,
    PR_SHAPE,
    PR_SLOT,
    PR_START,
    SHAPE_PULSE,
    SHAPE_STEP,
    ST_GROUND_CRASH,
    ST_NAN,
    ST_OK,
    ST_OVER_TILT,
)


@njit
def deriv(pp, x, u, w, du):
    """``sitl.dynamics.make_derivative(params)(x, u, w, du)``: dx/dt as a 12-tuple."""
    b, d, ir, arm = pp[PP_B], pp[PP_D], pp[PP_IR], pp[PP_ARM]
    m, c, g = pp[PP_M], pp[PP_C], pp[PP_G]
    ixx, iyy, izz = pp[PP_IXX], pp[PP_IYY], pp[PP_IZZ]
    vx, vy, vz = x[1], x[3], x[5]
    roll, p, pitch, q, yaw, r = x[6], x[7], x[8], x[9], x[10], x[11]
    w1, w2, w3, w4 = u
    dw1, dw2, dw3, dw4 = du
    e1, e2, e3, e4 = w[9], w[10], w[11], w[12]
    s1, s2 = e1 * w1 * w1, e2 * w2 * w2
    s3, s4 = e3 * w3 * w3, e4 * w4 * w4
    thrust = b * (s1 + s2 + s3 + s4)
    tau_x = arm * b * (s4 - s2) + w[3]
    tau_y = arm * b * (s3 - s1) + w[4]
    tau_z = (d * (-s1 + s2 - s3 + s4) + ir * (e2 * dw2 + e4 * dw4 - e1 * dw1 - e3 * dw3)
             + w[5] - pp[PP_GAMMA] * r)
    big_omega = e2 * w2 + e4 * w4 - e1 * w1 - e3 * w3

    cf, sf = math.cos(roll), math.sin(roll)
    ct, st = math.cos(pitch), math.sin(pitch)
    cp, sp = math.cos(yaw), math.sin(yaw)
    ax = (-(cf * st * cp + sf * sp) * thrust - c * (vx - w[6]) + w[0]) / m
    ay = (-(cf * st * sp - sf * cp) * thrust - c * (vy - w[7]) + w[1]) / m
    az = g + (-(cf * ct) * thrust - c * (vz - w[8]) + w[2]) / m

    dp = (q * r * (iyy - izz) + ir * q * big_omega + tau_x) / ixx
    dq = (p * r * (izz - ixx) - ir * p * big_omega + tau_y) / iyy
    dr = (p * q * (ixx - iyy) + tau_z) / izz

    qs_rc = q * sf + r * cf
    return (vx, ax, vy, ay, vz, az, p + qs_rc * st / ct, dp, q * cf - r * sf, dq,
            qs_rc / ct, dr)


@njit
def _axpy(x, h, k):
    """x + h k for 12-tuples, element by element."""
    return (x[0] + h * k[0], x[1] + h * k[1], x[2] + h * k[2], x[3] + h * k[3],
            x[4] + h * k[4], x[5] + h * k[5], x[6] + h * k[6], x[7] + h * k[7],
            x[8] + h * k[8], x[9] + h * k[9], x[10] + h * k[10], x[11] + h * k[11])


@njit
def _rk4_sum(a, s, b1, b2, b3, b4, i):
    return a[i] + s * (b1[i] + 2.0 * (b2[i] + b3[i]) + b4[i])


@njit
def rk4_step(pp, x, u0, um, u1, du, w, dt):
    """``sitl.integrators.rk4_step`` on the quadrotor derivative."""
    h = 0.5 * dt
    k1 = deriv(pp, x, u0, w, du)
    k2 = deriv(pp, _axpy(x, h, k1), um, w, du)
    k3 = deriv(pp, _axpy(x, h, k2), um, w, du)
    k4 = deriv(pp, _axpy(x, dt, k3), u1, w, du)
    s = dt / 6.0
    return (_rk4_sum(x, s, k1, k2, k3, k4, 0), _rk4_sum(x, s, k1, k2, k3, k4, 1),
            _rk4_sum(x, s, k1, k2, k3, k4, 2), _rk4_sum(x, s, k1, k2, k3, k4, 3),
            _rk4_sum(x, s, k1, k2, k3, k4, 4), _rk4_sum(x, s, k1, k2, k3, k4, 5),
            _rk4_sum(x, s, k1, k2, k3, k4, 6), _rk4_sum(x, s, k1, k2, k3, k4, 7),
            _rk4_sum(x, s, k1, k2, k3, k4, 8), _rk4_sum(x, s, k1, k2, k3, k4, 9),
            _rk4_sum(x, s, k1, k2, k3, k4, 10), _rk4_sum(x, s, k1, k2, k3, k4, 11))


@njit
def _clamp_cmd(c, lo, hi):
    return lo if c < lo else hi if c > hi else c


@njit
def motor_half_and_full(pp, omega, cmd):
    """``sitl.motors.motor_half_and_full_step``: rotor speeds after dt/2 and after dt."""
    lo, hi = pp[PP_LO], pp[PP_HI]
    h_up, h_down = pp[PP_H_UP], pp[PP_H_DOWN]
    w1, w2, w3, w4 = omega
    c1, c2 = _clamp_cmd(cmd[0], lo, hi), _clamp_cmd(cmd[1], lo, hi)
    c3, c4 = _clamp_cmd(cmd[2], lo, hi), _clamp_cmd(cmd[3], lo, hi)
    a1 = h_up if c1 > w1 else h_down
    a2 = h_up if c2 > w2 else h_down
    a3 = h_up if c3 > w3 else h_down
    a4 = h_up if c4 > w4 else h_down
    e1, e2, e3, e4 = (w1 - c1) * a1, (w2 - c2) * a2, (w3 - c3) * a3, (w4 - c4) * a4
    return ((c1 + e1, c2 + e2, c3 + e3, c4 + e4),
            (c1 + e1 * a1, c2 + e2 * a2, c3 + e3 * a3, c4 + e4 * a4))


@njit
def plant_step(pp, x, omega, landed, cmd, w, dt):
    """``sitl.plant.Plant.step``: returns (x, omega, landed, status code).

    As the reference, a non-finite state leaves ``x`` (and ``landed``) as they were.
    """
    xn, w1, landed, status, _, _ = plant_step_contact(pp, x, omega, landed, cmd, w, dt)
    return xn, w1, landed, status


@njit
def _rotation_rate(roll, pitch, yaw0, yaw1, dt):
    """``sitl.plant._rotation_rate``: mean body rate [rad/s] of the rotation from ZYX
    (roll, pitch, yaw0) to (0, 0, yaw1) in ``dt`` [s]."""
    q0 = euler_to_quat(roll, pitch, yaw0)
    v = quat_to_rotvec(qmul((q0[0], -q0[1], -q0[2], -q0[3]), euler_to_quat(0.0, 0.0, yaw1)))
    return (v[0] / dt, v[1] / dt, v[2] / dt)


@njit
def plant_step_contact(pp, x, omega, landed, cmd, w, dt):
    """``plant_step`` plus what the ground did over the step (``Plant.contact_accel_ned``,
    ``Plant.contact_rate_frd``): returns (x, omega, landed, status, accel NED, rate FRD)."""
    zero = (0.0, 0.0, 0.0)
    w0 = omega
    wm, w1 = motor_half_and_full(pp, w0, cmd)
    du = ((w1[0] - w0[0]) / dt, (w1[1] - w0[1]) / dt, (w1[2] - w0[2]) / dt,
          (w1[3] - w0[3]) / dt)
    xn = rk4_step(pp, x, w0, wm, w1, du, w, dt)
    total = 0.0
    for i in range(12):
        total += xn[i]
    if not math.isfinite(total):
        return x, w1, landed, ST_NAN, zero, zero
    status = ST_OK
    cos_tilt = math.cos(xn[6]) * math.cos(xn[8])
    if cos_tilt < pp[PP_COS_MAX_TILT]:
        status = ST_OVER_TILT
    acc, rate = zero, zero
    if xn[4] >= 0.0:
        if not landed and (xn[5] > pp[PP_CRASH_SPEED] or cos_tilt < pp[PP_COS_CRASH_TILT]):
            status = ST_GROUND_CRASH
        az = deriv(pp, xn, w1, w, du)[5]
        if az >= 0.0:
            rate = _rotation_rate(x[6], x[8], x[10], xn[10], dt)
            xn = (xn[0], 0.0, xn[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, xn[10], 0.0)
            acc = (-x[1] / dt, -x[3] / dt, -x[5] / dt)
        else:
            acc = (0.0, 0.0, -pymax(xn[5], 0.0) / dt)
            xn = (xn[0], xn[1], xn[2], xn[3], 0.0, pymin(xn[5], 0.0), xn[6], xn[7], xn[8],
                  xn[9], xn[10], xn[11])
        landed = az >= 0.0
    else:
        landed = False
    return xn, w1, landed, status, acc, rate


@njit
def specific_force_frd(pp, x, omega, landed, w):
    """``sitl.plant.Plant.specific_force_frd``: ideal accelerometer [m/s^2], FRD."""
    if landed:
        return 0.0, 0.0, -pp[PP_G]
    b, m, c = pp[PP_B], pp[PP_M], pp[PP_C]
    o = omega
    two = pp[PP_TWO]
    thrust = b * (w[9] * pysquare(o[0], two) + w[10] * pysquare(o[1], two)
                  + w[11] * pysquare(o[2], two) + w[12] * pysquare(o[3], two))
    fx = (-c * (x[1] - w[6]) + w[0]) / m
    fy = (-c * (x[3] - w[7]) + w[1]) / m
    fz = (-c * (x[5] - w[8]) + w[2]) / m
    cf, sf = math.cos(x[6]), math.sin(x[6])
    ct, st = math.cos(x[8]), math.sin(x[8])
    cp, sp = math.cos(x[10]), math.sin(x[10])
    return (ct * cp * fx + ct * sp * fy - st * fz,
            (sf * st * cp - cf * sp) * fx + (sf * st * sp + cf * cp) * fy + sf * ct * fz,
            (cf * st * cp + sf * sp) * fx + (cf * st * sp - sf * cp) * fy + cf * ct * fz
            - thrust / m)


@njit
def _profile_value(shape, start, mag, dur, t):
    """``sitl.disturbances.Profile.value``."""
    dt = t - start
    if dt < 0.0:
        return 0.0
    if shape == SHAPE_STEP:
        return mag
    if shape == SHAPE_PULSE:
        return mag if dt < dur else 0.0
    return mag * pymin(1.0, dt / dur) if dur > 0 else mag


@njit
def exogenous(t, prof, fail, v, n_prof, n_fail, wind0, wind1, wind2):
    """``sitl.disturbances.exogenous`` for vehicle ``v``: the 13-tuple held over the next step
    (``prof``/``fail`` indexed in place, no views)."""
    f0 = f1 = f2 = f3 = f4 = f5 = 0.0
    for i in range(n_prof):
        slot = int(prof[v, i, PR_SLOT])
        val = _profile_value(prof[v, i, PR_SHAPE], prof[v, i, PR_START], prof[v, i, PR_MAG],
                             prof[v, i, PR_DUR], t)
        if slot == 0:
            f0 += val
        elif slot == 1:
            f1 += val
        elif slot == 2:
            f2 += val
        elif slot == 3:
            f3 += val
        elif slot == 4:
            f4 += val
        else:
            f5 += val
    e0 = e1 = e2 = e3 = 1.0
    for i in range(n_fail):
        if t >= fail[v, i, FA_T]:
            r = int(fail[v, i, FA_ROTOR])
            if r == 0:
                e0 = 0.0
            elif r == 1:
                e1 = 0.0
            elif r == 2:
                e2 = 0.0
            else:
                e3 = 0.0
    return (f0, f1, f2, f3, f4, f5, wind0, wind1, wind2, e0, e1, e2, e3)
