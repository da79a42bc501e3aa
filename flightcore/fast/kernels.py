"""The cascade as compiled kernels: ``flightcore.stages`` + ``flightcore.mixer``, line for line.

    position_step(cp, mem, tgt, est, t, dt)   Cascade.position_step (writes the target in mem)
    attitude_step(cp, mem, est, t) -> cmd     Cascade.attitude_step + mixer (cmd in mem too)

``cp``/``mem``/``tgt`` are float64 arrays laid out as ``flightcore.fast.layout``; ``est`` is a
tuple of 19 floats. Every expression keeps the reference's operation order (no fastmath), and
Python's ``min``/``max``/``sorted`` are spelled out with their exact comparison semantics.
Where the reference would raise on a non-finite quaternion, the kernels propagate NaN.
"""

from __future__ import annotations

import math

from flightcore.fast import drop_stale_cache, here, njit
from flightcore.fast.layout import (
    CP_ARM,
    CP_B,
    CP_D,
    CP_ERR_MAX,
    CP_G,
    CP_HI2,
    CP_INT_BAND,
    CP_INT_MAX,
    CP_IXX,
    CP_IYY,
    CP_IZZ,
    CP_K,
    CP_KD_PITCH,
    CP_KD_ROLL,
    CP_KD_YAW,
    CP_KP_PITCH,
    CP_KP_ROLL,
    CP_KP_YAW,
    CP_LIN_DRAG,
    CP_LO2,
    CP_MASS,
    CP_MAX_THRUST,
    CP_PAPER,
    CP_PD_TORQUE,
    CP_RATE_MAX,
    CP_TAN_TILT,
    CP_TAU_MASS,
    CP_TILT_MAX,
    CP_TWO,
    M_CASCADE_SAT,
    M_CMD,
    M_INT,
    M_MIX_SAT,
    M_Q,
    M_Q_SET,
    M_RATE,
    M_SAT,
    M_THRUST,
    M_TIME,
    M_TPM,
    M_TPM_SET,
    T_ACC,
    T_HAS_ACC,
    T_HAS_POS,
    T_HAS_VEL,
    T_HAS_YAW,
    T_HAS_YAW_RATE,
    T_JERK,
    T_POS,
    T_VEL,
    T_YAW,
    T_YAW_RATE,
)

KERNEL_SOURCES = here("__init__", "layout", "kernels")
drop_stale_cache("kernels", KERNEL_SOURCES, here("kernels"))


@njit
def pymin(a: float, b: float) -> float:
    """Python's ``min(a, b)``: ``b`` only if ``b < a``."""
    return b if b < a else a


@njit
def pymax(a: float, b: float) -> float:
    """Python's ``max(a, b)``: ``b`` only if ``b > a``."""
    return b if b > a else a


@njit
def _two_square(x: float) -> tuple[float, float]:
    """x*x and its exact rounding error (Dekker's splitting, valid for |x| < 2**995)."""
    z = x * x
    c = 134217729.0 * x                  # 2**27 + 1
    hi = c - (c - x)
    lo = x - hi
    return z, ((hi * hi - z) + 2.0 * hi * lo) + lo * lo


@njit
def _two_prod(x: float, y: float) -> tuple[float, float]:
    z = x * y
    cx, cy = 134217729.0 * x, 134217729.0 * y
    xh, yh = cx - (cx - x), cy - (cy - y)
    xl, yl = x - xh, y - yh
    return z, (((xh * yh - z) + xh * yl) + xl * yh) + xl * yl


@njit
def pyhypot(x: float, y: float) -> float:
    """CPython's ``math.hypot(x, y)`` (``vector_norm`` of Modules/mathmodule.c, 3.10+), which
    is correctly rounded and can differ from libm's ``hypot`` in the last bit."""
    ax, ay = abs(x), abs(y)
    if ax != ax or ay != ay:
        return math.inf if (math.isinf(ax) or math.isinf(ay)) else math.nan
    big = ax if ax > ay else ay
    if math.isinf(big):
        return big
    if big == 0.0:
        return big
    _, max_e = math.frexp(big)
    if max_e < -1023:
        dbl_min = 2.2250738585072014e-308
        return dbl_min * pyhypot(ax / dbl_min, ay / dbl_min)
    scale = math.ldexp(1.0, -max_e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (ax, ay):
        v *= scale
        hi, lo = _two_square(v)
        s = csum + hi
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _two_prod(-h, h)
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    v = csum - 1.0 + (frac1 + frac2)
    h += v / (2.0 * h)
    return h / scale


@njit
def pysquare(x: float, two: float) -> float:
    """CPython's ``x ** 2`` (libm ``pow(x, 2.0)``); ``two`` must be the run-time value 2.0
    (from a parameter array) so the compiler cannot turn the call into ``x * x``, which rounds
    differently for ~0.1 % of inputs."""
    return math.pow(x, two)


@njit
def euler_to_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


@njit
def quat_to_euler(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(pymax(-1.0, pymin(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


@njit
def wrap_pi(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@njit
def _yaw_setpoint(tgt, est, dt: float) -> tuple[float, float]:
    yaw_rate = tgt[T_YAW_RATE] if tgt[T_HAS_YAW_RATE] != 0.0 else 0.0
    if tgt[T_HAS_YAW] != 0.0:
        return tgt[T_YAW], yaw_rate
    return est[8] + yaw_rate * dt, yaw_rate


@njit
def _errors(tgt, est):
    """Position error, velocity error, acceleration feed-forward (``stages._errors``)."""
    has_pos = tgt[T_HAS_POS] != 0.0
    has_vel = tgt[T_HAS_VEL] != 0.0
    if has_pos:
        e0, e1, e2 = est[0] - tgt[T_POS], est[1] - tgt[T_POS + 1], est[2] - tgt[T_POS + 2]
    else:
        e0 = e1 = e2 = 0.0
    if has_vel:
        vr0, vr1, vr2 = tgt[T_VEL], tgt[T_VEL + 1], tgt[T_VEL + 2]
    else:
        vr0 = vr1 = vr2 = 0.0
    if not has_pos and not has_vel:
        ev0 = ev1 = ev2 = 0.0
    else:
        ev0, ev1, ev2 = est[3] - vr0, est[4] - vr1, est[5] - vr2
    if tgt[T_HAS_ACC] != 0.0:
        a0, a1, a2 = tgt[T_ACC], tgt[T_ACC + 1], tgt[T_ACC + 2]
    else:
        a0 = a1 = a2 = 0.0
    return e0, e1, e2, ev0, ev1, ev2, a0, a1, a2


@njit
def _set_att(mem, q0: float, q1: float, q2: float, q3: float, p: float, q: float, r: float,
             thrust: float, t: float) -> None:
    mem[M_Q], mem[M_Q + 1], mem[M_Q + 2], mem[M_Q + 3] = q0, q1, q2, q3
    mem[M_Q_SET] = 1.0
    mem[M_RATE], mem[M_RATE + 1], mem[M_RATE + 2] = p, q, r
    mem[M_THRUST] = thrust
    mem[M_TIME] = t


@njit
def _paper_position(cp, mem, tgt, est, t: float) -> None:
    """``stages._paper_position``: LQR per axis, hover inversion, no feed-forward."""
    e0, e1, e2, ev0, ev1, ev2, _, _, _ = _errors(tgt, est)
    g, m = cp[CP_G], cp[CP_MASS]
    k = CP_K
    pitch_w = -(cp[k] * e0 + cp[k + 1] * ev0)
    roll_w = -(cp[k + 3] * e1 + cp[k + 4] * ev1)
    u_z = -(cp[k + 6] * e2 + cp[k + 7] * ev2)
    yaw_d, _ = _yaw_setpoint(tgt, est, 0.0)
    a_n, a_e = -g * pitch_w, g * roll_w
    cy, sy = math.cos(est[8]), math.sin(est[8])
    pitch = -(a_n * cy + a_e * sy) / g
    roll = (-a_n * sy + a_e * cy) / g
    lim = cp[CP_TILT_MAX]
    pitch, roll = pymax(-lim, pymin(lim, pitch)), pymax(-lim, pymin(lim, roll))
    thrust = pymax(0.0, m * (g - u_z))
    q0, q1, q2, q3 = euler_to_quat(roll, pitch, yaw_d)
    _set_att(mem, q0, q1, q2, q3, 0.0, 0.0, 0.0, thrust, t)


@njit
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit
def _dcm_to_quat(r00, r01, r02, r10, r11, r12, r20, r21, r22):
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        return 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    if r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        return (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    if r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        return (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
    return (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s


@njit
def _default_position(cp, mem, tgt, est, dt: float, t: float, mem_sat: bool) -> None:
    """``stages._default_position``: LQI, feed-forward, thrust/mass estimate, exact inversion."""
    g = cp[CP_G]
    mass = cp[CP_MASS]
    e0, e1, e2, ev0, ev1, ev2, aff0, aff1, aff2 = _errors(tgt, est)

    tpm = mem[M_TPM] if mem[M_TPM_SET] != 0.0 else 1.0 / mass
    tau = cp[CP_TAU_MASS]
    if tau > 0.0:
        w0, w1, w2, w3 = est[15], est[16], est[17], est[18]
        two = cp[CP_TWO]
        thrust_model = cp[CP_B] * (pysquare(w0, two) + pysquare(w1, two) + pysquare(w2, two)
                                   + pysquare(w3, two))
        if thrust_model > 0.3 * mass * g and not mem_sat:
            roll, pitch, yaw = est[6], est[7], est[8]
            cf, sf, ct, st = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
            cy, sy = math.cos(yaw), math.sin(yaw)
            drag_z = -cp[CP_LIN_DRAG] / mass * (
                (cf * st * cy + sf * sy) * est[3] + (cf * st * sy - sf * cy) * est[4]
                + cf * ct * est[5])
            sample = -(est[14] - drag_z) / thrust_model
            if 0.75 * tpm < sample < 1.25 * tpm:
                tpm += (sample - tpm) * pymin(1.0, dt / tau)

    i0, i1, i2 = mem[M_INT], mem[M_INT + 1], mem[M_INT + 2]
    emax = cp[CP_ERR_MAX]
    enorm = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    if emax > 0.0 and enorm > emax:
        e0, e1, e2 = e0 * emax / enorm, e1 * emax / enorm, e2 * emax / enorm
    if enorm < cp[CP_INT_BAND] and not mem_sat and tgt[T_HAS_POS] != 0.0:
        i0, i1, i2 = i0 + e0 * dt, i1 + e1 * dt, i2 + e2 * dt
    drag = cp[CP_LIN_DRAG] / mass
    if drag > 0.0 and tgt[T_HAS_VEL] != 0.0:
        aff0 = aff0 + drag * tgt[T_VEL]
        aff1 = aff1 + drag * tgt[T_VEL + 1]
        aff2 = aff2 + drag * tgt[T_VEL + 2]
    imax = cp[CP_INT_MAX]
    integ = (i0, i1, i2)
    errs = (e0, e1, e2)
    verrs = (ev0, ev1, ev2)
    affs = (aff0, aff1, aff2)
    acc0 = acc1 = acc2 = 0.0
    for axis in range(3):
        k0, k1, k2 = cp[CP_K + 3 * axis], cp[CP_K + 3 * axis + 1], cp[CP_K + 3 * axis + 2]
        ki_term = k0 * integ[axis]
        if k0 > 0 and abs(ki_term) > imax:
            ki_term = math.copysign(imax, ki_term)
            mem[M_INT + axis] = ki_term / k0
        else:
            mem[M_INT + axis] = integ[axis]
        a = affs[axis] - ki_term - k1 * errs[axis] - k2 * verrs[axis]
        if axis == 0:
            acc0 = a
        elif axis == 1:
            acc1 = a
        else:
            acc2 = a

    fx, fy, fz = acc0, acc1, acc2 - g
    fz = pymin(fz, -0.1 * g)
    horiz = pyhypot(fx, fy)
    max_h = -fz * cp[CP_TAN_TILT]
    saturated = horiz > max_h
    if saturated:
        fx, fy = fx * max_h / horiz, fy * max_h / horiz
    norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    thrust = norm / tpm
    if thrust > 0.95 * cp[CP_MAX_THRUST]:
        saturated = True
    zb0, zb1, zb2 = -fx / norm, -fy / norm, -fz / norm

    yaw_d, yaw_rate = _yaw_setpoint(tgt, est, dt)
    xc0, xc1, xc2 = math.cos(yaw_d), math.sin(yaw_d), 0.0
    c0, c1, c2 = _cross(zb0, zb1, zb2, xc0, xc1, xc2)
    two = cp[CP_TWO]
    n = math.sqrt(pysquare(c0, two) + pysquare(c1, two) + pysquare(c2, two))
    yb0, yb1, yb2 = c0 / n, c1 / n, c2 / n
    xb0, xb1, xb2 = _cross(yb0, yb1, yb2, zb0, zb1, zb2)
    q0, q1, q2, q3 = _dcm_to_quat(xb0, yb0, zb0, xb1, yb1, zb1, xb2, yb2, zb2)

    j0, j1, j2 = tgt[T_JERK], tgt[T_JERK + 1], tgt[T_JERK + 2]
    zj = zb0 * j0 + zb1 * j1 + zb2 * j2
    d0, d1, d2 = -(j0 - zj * zb0) / norm, -(j1 - zj * zb1) / norm, -(j2 - zj * zb2) / norm
    q_ff = xb0 * d0 + xb1 * d1 + xb2 * d2
    p_ff = -(yb0 * d0 + yb1 * d1 + yb2 * d2)
    roll_d, pitch_d, _ = quat_to_euler(q0, q1, q2, q3)
    cr = math.cos(roll_d)
    r_ff = (yaw_rate * math.cos(pitch_d) - q_ff * math.sin(roll_d)) / cr \
        if abs(cr) > 1e-3 else 0.0

    _set_att(mem, q0, q1, q2, q3, p_ff, q_ff, r_ff, thrust, t)
    mem[M_TPM] = tpm
    mem[M_TPM_SET] = 1.0
    mem[M_SAT] = 1.0 if saturated else 0.0


@njit
def position_step(cp, mem, tgt, est, t: float, dt: float) -> None:
    """``Cascade.position_step``: one position-loop step; the attitude target goes into mem."""
    mem_sat = mem[M_MIX_SAT] != 0.0 or mem[M_SAT] != 0.0
    mem[M_MIX_SAT] = 0.0
    if cp[CP_PAPER] != 0.0:
        mem[M_SAT] = 1.0 if mem_sat else 0.0
        _paper_position(cp, mem, tgt, est, t)
    else:
        _default_position(cp, mem, tgt, est, dt, t, mem_sat)


@njit
def _propagate(q0, q1, q2, q3, w0, w1, w2, dt):
    if dt <= 0.0 or (w0 == 0.0 and w1 == 0.0 and w2 == 0.0):
        return q0, q1, q2, q3
    h = 0.5 * dt
    b1, b2, b3 = w0 * h, w1 * h, w2 * h
    r0 = q0 * 1.0 - q1 * b1 - q2 * b2 - q3 * b3
    r1 = q0 * b1 + q1 * 1.0 + q2 * b3 - q3 * b2
    r2 = q0 * b2 - q1 * b3 + q2 * 1.0 + q3 * b1
    r3 = q0 * b3 + q1 * b2 - q2 * b1 + q3 * 1.0
    n = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3)
    return r0 / n, r1 / n, r2 / n, r3 / n


@njit
def attitude_wrench(cp, mem, est, t: float) -> tuple[float, float, float, float]:
    """``stages.attitude_stage``: collective thrust [N] and FRD torques [N m]."""
    ix, iy, iz = cp[CP_IXX], cp[CP_IYY], cp[CP_IZZ]
    p, q, r = est[9], est[10], est[11]
    has_q = mem[M_Q_SET] != 0.0
    thrust_sp = mem[M_THRUST]
    wd0, wd1, wd2 = mem[M_RATE], mem[M_RATE + 1], mem[M_RATE + 2]
    if cp[CP_PAPER] != 0.0:
        roll, pitch, yaw = est[6], est[7], est[8]
        if not has_q:
            er = ep = ey = 0.0
        else:
            rd, pd, yd = quat_to_euler(mem[M_Q], mem[M_Q + 1], mem[M_Q + 2], mem[M_Q + 3])
            er, ep, ey = wrap_pi(rd - roll), wrap_pi(pd - pitch), wrap_pi(yd - yaw)
        ux = cp[CP_KP_ROLL] * er + cp[CP_KD_ROLL] * (wd0 - p)
        uy = cp[CP_KP_PITCH] * ep + cp[CP_KD_PITCH] * (wd1 - q)
        uz = cp[CP_KP_YAW] * ey + cp[CP_KD_YAW] * (wd2 - r)
        if cp[CP_PD_TORQUE] != 0.0:
            return thrust_sp, ux, uy, uz
        return thrust_sp, ix * ux, iy * uy, iz * uz

    kd_r, kd_p, kd_y = cp[CP_KD_ROLL], cp[CP_KD_PITCH], cp[CP_KD_YAW]
    gx, gy, gz = (iz - iy) * q * r, (ix - iz) * r * p, (iy - ix) * p * q
    if not has_q:
        return (thrust_sp, ix * -kd_r * (p - wd0) + gx, iy * -kd_p * (q - wd1) + gy,
                iz * -kd_y * (r - wd2) + gz)
    dw, dx, dy, dz = _propagate(mem[M_Q], mem[M_Q + 1], mem[M_Q + 2], mem[M_Q + 3],
                                wd0, wd1, wd2, t - mem[M_TIME])
    cw, cx, cy, cz = euler_to_quat(est[6], est[7], est[8])
    ew = dw * cw + dx * cx + dy * cy + dz * cz
    ex = dw * cx - dx * cw - dy * cz + dz * cy
    ey = dw * cy + dx * cz - dy * cw - dz * cx
    ez = dw * cz - dx * cy + dy * cx - dz * cw
    if ew < 0.0:
        ew, ex, ey, ez = -ew, -ex, -ey, -ez
    tx = 2.0 * (ey * wd2 - ez * wd1)
    ty = 2.0 * (ez * wd0 - ex * wd2)
    tz = 2.0 * (ex * wd1 - ey * wd0)
    wbx = wd0 - ew * tx + (ey * tz - ez * ty)
    wby = wd1 - ew * ty + (ez * tx - ex * tz)
    wbz = wd2 - ew * tz + (ex * ty - ey * tx)
    sp0 = wbx - cp[CP_KP_ROLL] / kd_r * 2.0 * ex
    sp1 = wby - cp[CP_KP_PITCH] / kd_p * 2.0 * ey
    sp2 = wbz - cp[CP_KP_YAW] / kd_y * 2.0 * ez
    lim = cp[CP_RATE_MAX]
    if lim > 0.0:
        n = math.sqrt(sp0 * sp0 + sp1 * sp1 + sp2 * sp2)
        if n > lim:
            sp0, sp1, sp2 = sp0 * lim / n, sp1 * lim / n, sp2 * lim / n
    thrust = thrust_sp * pymax(0.0, 1.0 - 2.0 * (ex * ex + ey * ey))
    return (thrust, ix * kd_r * (sp0 - p) + gx, iy * kd_p * (sp1 - q) + gy,
            iz * kd_y * (sp2 - r) + gz)


@njit
def _min4(a, b, c, d):
    return pymin(pymin(pymin(a, b), c), d)


@njit
def _max4(a, b, c, d):
    return pymax(pymax(pymax(a, b), c), d)


@njit
def _sorted2(a, b):
    return (b, a) if b < a else (a, b)


@njit
def mix(cp, thrust_n: float, tx: float, ty: float, tz: float):
    """``flightcore.mixer.mix``: rotor speed commands [rad/s] and whether it saturated."""
    b, d, arm = cp[CP_B], cp[CP_D], cp[CP_ARM]
    lo, hi = cp[CP_LO2], cp[CP_HI2]
    a4 = thrust_n / b / 4.0
    X = tx / (arm * b)
    Y = ty / (arm * b)
    Z = tz / d
    z4 = 0.25 * Z
    s1, s2, s3, s4 = a4 - 0.5 * Y - z4, a4 - 0.5 * X + z4, a4 + 0.5 * Y - z4, a4 + 0.5 * X + z4
    if lo <= s1 <= hi and lo <= s2 <= hi and lo <= s3 <= hi and lo <= s4 <= hi:
        return math.sqrt(s1), math.sqrt(s2), math.sqrt(s3), math.sqrt(s4), False
    # _CX = (0, -0.5, 0, 0.5), _CY = (-0.5, 0, 0.5, 0), _CZ = (-0.25, 0.25, -0.25, 0.25)
    d0 = 0.0 * X + -0.5 * Y
    d1 = -0.5 * X + 0.0 * Y
    d2 = 0.0 * X + 0.5 * Y
    d3 = 0.5 * X + 0.0 * Y
    dmin, dmax = _min4(d0, d1, d2, d3), _max4(d0, d1, d2, d3)
    k = 1.0
    if dmax - dmin > hi - lo:
        k = (hi - lo) / (dmax - dmin)
    if dmin < 0.0 and a4 + k * dmin < lo:
        k = pymin(k, pymax(0.0, (a4 - lo) / -dmin))
    a4 = pymin(a4, hi - k * dmax)
    d0, d1, d2, d3 = k * d0, k * d1, k * d2, k * d3
    z_lo, z_hi = -math.inf, math.inf
    for i in range(4):
        di = d0 if i == 0 else d1 if i == 1 else d2 if i == 2 else d3
        cz = -0.25 if i % 2 == 0 else 0.25
        base = a4 + di
        b0, b1 = _sorted2((lo - base) / cz, (hi - base) / cz)
        z_lo, z_hi = pymax(z_lo, b0), pymin(z_hi, b1)
    Z = pymin(pymax(Z, z_lo), z_hi) if z_lo <= 0.0 <= z_hi else 0.0
    d0, d1, d2, d3 = d0 + -0.25 * Z, d1 + 0.25 * Z, d2 + -0.25 * Z, d3 + 0.25 * Z
    s1 = pymin(pymax(a4 + d0, lo), hi)
    s2 = pymin(pymax(a4 + d1, lo), hi)
    s3 = pymin(pymax(a4 + d2, lo), hi)
    s4 = pymin(pymax(a4 + d3, lo), hi)
    return (math.sqrt(pymax(s1, 0.0)), math.sqrt(pymax(s2, 0.0)), math.sqrt(pymax(s3, 0.0)),
            math.sqrt(pymax(s4, 0.0)), True)


@njit
def attitude_step(cp, mem, est, t: float) -> None:
    """``Cascade.attitude_step``: attitude stage + mixer; commands and flags go into mem."""
    thrust, tx, ty, tz = attitude_wrench(cp, mem, est, t)
    c0, c1, c2, c3, sat = mix(cp, thrust, tx, ty, tz)
    mem[M_CMD], mem[M_CMD + 1], mem[M_CMD + 2], mem[M_CMD + 3] = c0, c1, c2, c3
    mem[M_CASCADE_SAT] = 1.0 if sat else 0.0
    if sat:
        mem[M_MIX_SAT] = 1.0
