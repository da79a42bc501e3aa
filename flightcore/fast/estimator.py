"""The estimator (``flightcore.estimator``) as compiled kernels: strapdown, covariance prediction,
sequential fusion, the delayed fusion horizon and the output predictor, in the reference's order.

    est_measure(ep, es, P, mq, m)      Estimator.measure (``m`` an MQ row)
    est_imu(ep, es, P, iq, mq, t, gyro, acc)   Estimator.imu

State lives in the arrays of ``flightcore.fast.estlayout``; navigation states are 16-tuples.
The reference's 15x15 numpy products are spelled out as loops (same terms, summation order may
differ in the last bits: the trajectories agree to 1e-9, not bit for bit).
"""

from __future__ import annotations

import math

import numpy as np

from flightcore.fast import drop_stale_cache, here, njit
from flightcore.fast.estlayout import (
    EP_DECL,
    EP_DELAY,
    EP_FIELD,
    EP_FILTER_HZ,
    EP_G,
    EP_GATE_BARO,
    EP_GATE_GPS_P,
    EP_GATE_GPS_V,
    EP_GATE_HDG,
    EP_GATE_MAG,
    EP_GATE_MOCAP,
    EP_GPS_RESET,
    EP_HAS_FIELD,
    EP_MAG_RESET,
    EP_MOCAP_RESET,
    EP_NOAID,
    EP_ORIGIN,
    EP_P88,
    EP_QA,
    EP_QBA,
    EP_QBG,
    EP_QV,
    EP_RBARO,
    EP_RH,
    EP_RHDG,
    EP_RMAG,
    EP_RMOCAP_A,
    EP_RMOCAP_P,
    EP_RV,
    EP_RVEL,
    EP_TAU_P,
    EP_TAU_V,
    ES_CORE,
    ES_CORE_T,
    ES_CORR,
    ES_DTSUM,
    ES_FSUM,
    ES_FUSED,
    ES_GYRO,
    ES_IQ_HEAD,
    ES_IQ_N,
    ES_LAST_AID,
    ES_LAST_HGT,
    ES_LAST_IMU_T,
    ES_LATE,
    ES_MAG_REJ,
    ES_MQ_N,
    ES_OUT,
    ES_POS_RESETS,
    ES_REJ,
    ES_SEQ,
    ES_YAW_RESETS,
    IQ_ACC,
    IQ_CORR,
    IQ_DT,
    IQ_GYRO,
    IQ_OUT,
    IQ_T,
    MQ_PAY,
    MQ_SEQ,
    MQ_T,
    MQ_TYPE,
    MT_BARO,
    MT_GPS,
    MT_MAG,
    N_MQ,
)
from flightcore.fast.kernels import pymin, wrap_pi

drop_stale_cache("estimator", here("__init__", "estlayout", "kernels", "estimator"),
                 here("estimator"))

EARTH_RADIUS_M = 6_378_137.0
ISA_T0_K, ISA_P0_PA, ISA_LAPSE_K_M, ISA_EXPONENT = 288.15, 101_325.0, 0.0065, 5.255877


# ---- quaternion and rotation helpers (flightcore.estimator.nav) ----------------------------
@njit
def qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@njit
def qnormalize(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


@njit
def rotvec_to_quat(v0, v1, v2):
    a = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if a < 1e-9:
        return qnormalize((1.0, 0.5 * v0, 0.5 * v1, 0.5 * v2))
    s = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), v0 * s, v1 * s, v2 * s)


@njit
def quat_to_rotvec(q):
    if q[0] >= 0.0:
        w, x, y, z = q
    else:
        w, x, y, z = -q[0], -q[1], -q[2], -q[3]
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-9:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    k = 2.0 * math.atan2(s, w) / s
    return (x * k, y * k, z * k)


@njit
def quat_to_dcm(q):
    w, x, y, z = q
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


@njit
def rotate(R, v):
    return (R[0] * v[0] + R[1] * v[1] + R[2] * v[2],
            R[3] * v[0] + R[4] * v[1] + R[5] * v[2],
            R[6] * v[0] + R[7] * v[1] + R[8] * v[2])


@njit
def rotate_inverse(R, v):
    return (R[0] * v[0] + R[3] * v[1] + R[6] * v[2],
            R[1] * v[0] + R[4] * v[1] + R[7] * v[2],
            R[2] * v[0] + R[5] * v[1] + R[8] * v[2])


@njit
def _mat3(R):
    """A row-major 9-tuple as a 3x3 array."""
    return np.array(((R[0], R[1], R[2]), (R[3], R[4], R[5]), (R[6], R[7], R[8])))


@njit
def _quat(nav):
    return (nav[6], nav[7], nav[8], nav[9])


@njit
def get16(a, i):
    return (a[i], a[i + 1], a[i + 2], a[i + 3], a[i + 4], a[i + 5], a[i + 6], a[i + 7],
            a[i + 8], a[i + 9], a[i + 10], a[i + 11], a[i + 12], a[i + 13], a[i + 14], a[i + 15])


@njit
def put16(a, i, nav):
    for j in range(16):
        a[i + j] = nav[j]


@njit
def strapdown(nav, g0, g1, g2, a0, a1, a2, dt, gravity):
    """``nav.strapdown``: one IMU sample of ``dt`` [s], biases held."""
    bg0, bg1, bg2 = nav[10], nav[11], nav[12]
    ba0, ba1, ba2 = nav[13], nav[14], nav[15]
    q0 = _quat(nav)
    q1 = qnormalize(qmul(q0, rotvec_to_quat((g0 - bg0) * dt, (g1 - bg1) * dt, (g2 - bg2) * dt)))
    qm = qnormalize((q0[0] + q1[0], q0[1] + q1[1], q0[2] + q1[2], q0[3] + q1[3]))
    fn = rotate(quat_to_dcm(qm), (a0 - ba0, a1 - ba1, a2 - ba2))
    v0, v1, v2 = nav[3], nav[4], nav[5]
    w0, w1, w2 = v0 + fn[0] * dt, v1 + fn[1] * dt, v2 + (fn[2] + gravity) * dt
    return (nav[0] + 0.5 * (v0 + w0) * dt, nav[1] + 0.5 * (v1 + w1) * dt,
            nav[2] + 0.5 * (v2 + w2) * dt, w0, w1, w2, q1[0], q1[1], q1[2], q1[3],
            bg0, bg1, bg2, ba0, ba1, ba2)


@njit
def inject(nav, dx):
    """``nav.inject``: the nominal state with the 15-element correction applied."""
    q = qnormalize(qmul(rotvec_to_quat(dx[6], dx[7], dx[8]), _quat(nav)))
    return (nav[0] + dx[0], nav[1] + dx[1], nav[2] + dx[2], nav[3] + dx[3], nav[4] + dx[4],
            nav[5] + dx[5], q[0], q[1], q[2], q[3], nav[10] + dx[9], nav[11] + dx[10],
            nav[12] + dx[11], nav[13] + dx[12], nav[14] + dx[13], nav[15] + dx[14])


# ---- the filter (flightcore.estimator.ekf) ----------------------------------------------------
@njit
def predict_covariance(ep, P, nav, f0, f1, f2, dt):
    """P = Phi P Phi^T + Q, symmetrised, in place."""
    R = quat_to_dcm(_quat(nav))
    fn = np.dot(_mat3(R), np.array((f0, f1, f2)))
    Phi = np.eye(15)
    for i in range(3):
        Phi[i, 3 + i] = dt
        for j in range(3):
            Phi[3 + i, 12 + j] = -R[3 * i + j] * dt
            Phi[6 + i, 9 + j] = -R[3 * i + j] * dt
    Phi[3, 7], Phi[3, 8] = fn[2] * dt, -fn[1] * dt           # -[fn]x dt
    Phi[4, 6], Phi[4, 8] = -fn[2] * dt, fn[0] * dt
    Phi[5, 6], Phi[5, 7] = fn[1] * dt, -fn[0] * dt
    A = Phi @ P
    B = A @ Phi.T
    q = (0.0, 0.0, 0.0, ep[EP_QV] * dt, ep[EP_QV] * dt, ep[EP_QV] * dt, ep[EP_QA] * dt,
         ep[EP_QA] * dt, ep[EP_QA] * dt, ep[EP_QBG] * dt, ep[EP_QBG] * dt, ep[EP_QBG] * dt,
         ep[EP_QBA] * dt, ep[EP_QBA] * dt, ep[EP_QBA] * dt)
    for i in range(15):
        B[i, i] += q[i]
    for i in range(15):
        for j in range(15):
            P[i, j] = 0.5 * (B[i, j] + B[j, i])


@njit
def fuse(es, P, y, H, r, gate):
    """``ekf.fuse`` on the core state in ``es`` and ``P`` (in place); True when fused.

    Counts the result in ``es`` as ``Estimator._apply`` does.
    """
    n = y.shape[0]
    g2 = gate * gate
    reject = False
    for i in range(n):
        acc = 0.0
        for j in range(15):
            for k in range(15):
                acc += H[i, j] * P[j, k] * H[i, k]
        s = acc + r[i]
        ratio = y[i] * y[i] / (g2 * s)
        if not math.isfinite(ratio) or ratio > 1.0:
            reject = True
    if reject:
        es[ES_REJ] += 1.0
        return False
    dx = np.zeros(15)
    for i in range(n):
        h = H[i].copy()
        Ph = np.dot(P, h)                     # the reference's BLAS products, same rounding
        s = np.dot(h, Ph) + r[i]
        k = Ph / s
        innov = y[i] - np.dot(h, dx)
        for a in range(15):
            dx[a] += k[a] * innov
            for b in range(15):
                P[a, b] -= k[a] * Ph[b]
    for a in range(15):
        for b in range(a + 1, 15):
            m = 0.5 * (P[a, b] + P[b, a])
            P[a, b] = m
            P[b, a] = m
    put16(es, ES_CORE, inject(get16(es, ES_CORE), dx))
    es[ES_FUSED] += 1.0
    return True


@njit
def _selection(n, first):
    H = np.zeros((n, 15))
    for i in range(n):
        H[i, first + i] = 1.0
    return H


@njit
def _fuse3(es, P, first, y0, y1, y2, r0, r1, r2, gate):
    return fuse(es, P, np.array((y0, y1, y2)), _selection(3, first), np.array((r0, r1, r2)),
                gate)


# ---- measurements (flightcore.estimator.filter.Estimator._fuse_*) --------------------------
@njit
def _reset_to(es, P, p0, p1, p2, r0, r1, r2, with_vel, v0, v1, v2, rvel):
    """``Estimator._reset_to``: position (and velocity when ``with_vel``) jump to the aiding,
    their covariance rows/columns cleared and the diagonal set to its variance; the output
    predictor and its correction sums jump by the same step (EKF2 resets)."""
    c, o = ES_CORE, ES_OUT
    d0, d1, d2 = p0 - es[c], p1 - es[c + 1], p2 - es[c + 2]
    e0 = e1 = e2 = 0.0
    if with_vel:
        e0, e1, e2 = v0 - es[c + 3], v1 - es[c + 4], v2 - es[c + 5]
    var = (r0, r1, r2, rvel, rvel, rvel)
    for k in range(6 if with_vel else 3):
        for j in range(15):
            P[k, j] = 0.0
            P[j, k] = 0.0
        P[k, k] = var[k]
    es[c], es[c + 1], es[c + 2] = p0, p1, p2
    es[c + 3], es[c + 4], es[c + 5] = es[c + 3] + e0, es[c + 4] + e1, es[c + 5] + e2
    es[o], es[o + 1], es[o + 2] = es[o] + d0, es[o + 1] + d1, es[o + 2] + d2
    es[o + 3], es[o + 4], es[o + 5] = es[o + 3] + e0, es[o + 4] + e1, es[o + 5] + e2
    k = ES_CORR
    es[k + 3], es[k + 4], es[k + 5] = es[k + 3] + e0, es[k + 4] + e1, es[k + 5] + e2
    es[k + 6], es[k + 7], es[k + 8] = es[k + 6] + d0, es[k + 7] + d1, es[k + 8] + d2
    es[ES_LAST_AID] = es[ES_CORE_T]
    es[ES_LAST_HGT] = es[ES_CORE_T]
    es[ES_POS_RESETS] += 1.0


@njit
def _fuse_gps(ep, es, P, m):
    if m[MQ_PAY + 9] < 3.0:
        return
    lat0, lon0, alt0 = ep[EP_ORIGIN], ep[EP_ORIGIN + 1], ep[EP_ORIGIN + 2]
    z0 = math.radians(m[MQ_PAY] - lat0) * EARTH_RADIUS_M
    z1 = math.radians(m[MQ_PAY + 1] - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    z2 = alt0 - m[MQ_PAY + 2]
    c = ES_CORE
    rh, rv = ep[EP_RH], ep[EP_RV]
    rvel = ep[EP_RVEL]
    if _fuse3(es, P, 0, z0 - es[c], z1 - es[c + 1], z2 - es[c + 2], rh, rh, rv,
              ep[EP_GATE_GPS_P]):
        es[ES_LAST_AID] = es[ES_CORE_T]
        es[ES_LAST_HGT] = es[ES_CORE_T]
    elif es[ES_CORE_T] - es[ES_LAST_AID] > ep[EP_GPS_RESET]:
        _reset_to(es, P, z0, z1, z2, rh, rh, rv, True, m[MQ_PAY + 3], m[MQ_PAY + 4],
                  m[MQ_PAY + 5], rvel)
        return
    _fuse3(es, P, 3, m[MQ_PAY + 3] - es[c + 3], m[MQ_PAY + 4] - es[c + 4],
           m[MQ_PAY + 5] - es[c + 5], rvel, rvel, rvel, ep[EP_GATE_GPS_V])


@njit
def _fuse_baro(ep, es, P, m):
    alt = ISA_T0_K / ISA_LAPSE_K_M * (1.0 - (m[MQ_PAY] / ISA_P0_PA) ** (1.0 / ISA_EXPONENT))
    down = ep[EP_ORIGIN + 2] - alt
    if fuse(es, P, np.array((down - es[ES_CORE + 2],)), _selection(1, 2),
            np.array((ep[EP_RBARO],)), ep[EP_GATE_BARO]):
        es[ES_LAST_HGT] = es[ES_CORE_T]


@njit
def _mag_heading(ep, es, m):
    """(measured yaw, estimated yaw, dyaw/dtheta row) as ``Estimator._mag_heading``."""
    R = quat_to_dcm(_quat(get16(es, ES_CORE)))
    mn = rotate(R, (m[MQ_PAY], m[MQ_PAY + 1], m[MQ_PAY + 2]))
    c = R[0] * R[0] + R[3] * R[3]
    h = np.zeros(15)
    h[6] = -R[0] * R[6] / c
    h[7] = -R[3] * R[6] / c
    h[8] = 1.0
    yaw = math.atan2(R[3], R[0])
    cy, sy = math.cos(yaw), math.sin(yaw)
    mx, my = cy * mn[0] + sy * mn[1], -sy * mn[0] + cy * mn[1]
    return ep[EP_DECL] - math.atan2(my, mx), yaw, h


@njit
def _watch_mag(ep, es, P, m, fused):
    """Heading reset to the magnetometer after ``mag_reset_s`` of rejections."""
    if fused:
        es[ES_MAG_REJ] = math.nan
        return
    since = es[ES_MAG_REJ]
    if since != since:
        es[ES_MAG_REJ] = es[ES_CORE_T]
        return
    if es[ES_CORE_T] - since < ep[EP_MAG_RESET]:
        return
    meas, yaw, _ = _mag_heading(ep, es, m)
    angle = wrap_pi(meas - yaw)
    turn = rotvec_to_quat(0.0, 0.0, angle)
    for off in (ES_CORE, ES_OUT):
        q = qnormalize(qmul(turn, (es[off + 6], es[off + 7], es[off + 8], es[off + 9])))
        for j in range(4):
            es[off + 6 + j] = q[j]
    for j in range(15):
        P[8, j] = 0.0
        P[j, 8] = 0.0
    P[8, 8] = ep[EP_P88]
    es[ES_CORR + 2] = es[ES_CORR + 2] + angle
    es[ES_YAW_RESETS] += 1.0
    es[ES_MAG_REJ] = math.nan


@njit
def _fuse_mag(ep, es, P, m):
    if ep[EP_HAS_FIELD] == 0.0:
        meas, yaw, h = _mag_heading(ep, es, m)
        H = np.zeros((1, 15))
        H[0, :] = h
        fused = fuse(es, P, np.array((wrap_pi(meas - yaw),)), H, np.array((ep[EP_RHDG],)),
                     ep[EP_GATE_HDG])
    else:
        me = (ep[EP_FIELD], ep[EP_FIELD + 1], ep[EP_FIELD + 2])
        R = quat_to_dcm(_quat(get16(es, ES_CORE)))
        pred = rotate_inverse(R, me)
        S = np.array(((0.0, -me[2], me[1]), (me[2], 0.0, -me[0]), (-me[1], me[0], 0.0)))
        RS = np.dot(_mat3(R).T.copy(), S)
        H = np.zeros((3, 15))
        for i in range(3):
            for j in range(3):
                H[i, 6 + j] = RS[i, j]
        r = ep[EP_RMAG]
        fused = fuse(es, P, np.array((m[MQ_PAY] - pred[0], m[MQ_PAY + 1] - pred[1],
                                      m[MQ_PAY + 2] - pred[2])), H, np.array((r, r, r)),
                     ep[EP_GATE_MAG])
    _watch_mag(ep, es, P, m, fused)


@njit
def _fuse_mocap(ep, es, P, m):
    c = ES_CORE
    rp = ep[EP_RMOCAP_P]
    if _fuse3(es, P, 0, m[MQ_PAY] - es[c], m[MQ_PAY + 1] - es[c + 1], m[MQ_PAY + 2] - es[c + 2],
              rp, rp, rp, ep[EP_GATE_MOCAP]):
        es[ES_LAST_AID] = es[ES_CORE_T]
        es[ES_LAST_HGT] = es[ES_CORE_T]
    elif es[ES_CORE_T] - es[ES_LAST_AID] > ep[EP_MOCAP_RESET]:
        _reset_to(es, P, m[MQ_PAY], m[MQ_PAY + 1], m[MQ_PAY + 2], rp, rp, rp, False, 0.0, 0.0,
                  0.0, 0.0)
    qc = (es[c + 6], -es[c + 7], -es[c + 8], -es[c + 9])
    e = quat_to_rotvec(qmul((m[MQ_PAY + 3], m[MQ_PAY + 4], m[MQ_PAY + 5], m[MQ_PAY + 6]), qc))
    ra = ep[EP_RMOCAP_A]
    _fuse3(es, P, 6, e[0], e[1], e[2], ra, ra, ra, ep[EP_GATE_MOCAP])


@njit
def _fuse_any(ep, es, P, m):
    kind = m[MQ_TYPE]
    if kind == MT_GPS:
        _fuse_gps(ep, es, P, m)
    elif kind == MT_BARO:
        _fuse_baro(ep, es, P, m)
    elif kind == MT_MAG:
        _fuse_mag(ep, es, P, m)
    else:
        _fuse_mocap(ep, es, P, m)


# ---- the shell (flightcore.estimator.filter.Estimator) ---------------------------------------
@njit
def est_measure(ep, es, P, mq, m):
    """``Estimator.measure``: fuse at once when older than the core, else queue by (t, seq)."""
    if m[MQ_T] <= es[ES_CORE_T]:
        if m[MQ_T] < es[ES_CORE_T] - 1e-6:
            es[ES_LATE] += 1.0
        _fuse_any(ep, es, P, m)
        return
    n = int(es[ES_MQ_N])
    if n >= mq.shape[0]:                      # full: cannot happen with the packed capacity
        return
    for j in range(N_MQ):
        mq[n, j] = m[j]
    mq[n, MQ_SEQ] = es[ES_SEQ]
    es[ES_SEQ] += 1.0
    es[ES_MQ_N] = n + 1


@njit
def _pop_due(es, mq, t_lim):
    """Index of the queued measurement with the smallest (t, seq) if its t <= t_lim, else -1."""
    n = int(es[ES_MQ_N])
    best = -1
    for i in range(n):
        if best < 0 or mq[i, MQ_T] < mq[best, MQ_T] or (
                mq[i, MQ_T] == mq[best, MQ_T] and mq[i, MQ_SEQ] < mq[best, MQ_SEQ]):
            best = i
    if best < 0 or not mq[best, MQ_T] <= t_lim:
        return -1
    return best


@njit
def _core_step(ep, es, P, mq, iq, t, g, a, dt, slot):
    """``Estimator._core_step``; ``slot``: the sample's IQ row (its stored output and
    corrections), -1 without a fusion horizon."""
    gravity = ep[EP_G]
    core = strapdown(get16(es, ES_CORE), g[0], g[1], g[2], a[0], a[1], a[2], dt, gravity)
    put16(es, ES_CORE, core)
    es[ES_CORE_T] = t
    es[ES_FSUM] += (a[0] - core[13]) * dt
    es[ES_FSUM + 1] += (a[1] - core[14]) * dt
    es[ES_FSUM + 2] += (a[2] - core[15]) * dt
    es[ES_DTSUM] += dt
    T = es[ES_DTSUM]
    update = es[ES_DTSUM] * ep[EP_FILTER_HZ] >= 1.0 - 1e-6
    if update:
        predict_covariance(ep, P, core, es[ES_FSUM] / T, es[ES_FSUM + 1] / T,
                           es[ES_FSUM + 2] / T, T)
        es[ES_FSUM] = es[ES_FSUM + 1] = es[ES_FSUM + 2] = 0.0
        es[ES_DTSUM] = 0.0
    while True:
        i = _pop_due(es, mq, es[ES_CORE_T] + 1e-9)
        if i < 0:
            break
        row = np.empty(N_MQ)
        n = int(es[ES_MQ_N])
        for j in range(N_MQ):
            row[j] = mq[i, j]
            mq[i, j] = mq[n - 1, j]           # order in the queue does not matter: (t, seq)
        es[ES_MQ_N] = n - 1
        _fuse_any(ep, es, P, row)
    if ep[EP_DELAY] <= 0.0:
        put16(es, ES_OUT, get16(es, ES_CORE))
    elif update:
        _correct_output(ep, es, get16(iq[slot], IQ_OUT), iq[slot, IQ_CORR:IQ_CORR + 9], T)


@njit
def _correct_output(ep, es, o, c0, dt):
    """``Estimator._correct_output`` (EKF2 calculateOutputStates)."""
    c = es[ES_CORR:ES_CORR + 9].copy()
    core = get16(es, ES_CORE)
    qo = (o[6], -o[7], -o[8], -o[9])
    ea = quat_to_rotvec(qmul(_quat(core), qo))
    delay = ep[EP_DELAY]
    ka = pymin(1.0, 0.5 * dt / delay)
    kv = pymin(1.0, dt / ep[EP_TAU_V])
    kp = pymin(1.0, dt / ep[EP_TAU_P])
    d = np.zeros(9)
    for i in range(3):
        d[i] = ka * (ea[i] - (c[i] - c0[i]))
        d[3 + i] = kv * (core[3 + i] - o[3 + i] - (c[3 + i] - c0[3 + i]))
        d[6 + i] = kp * (core[i] - o[i] - (c[6 + i] - c0[6 + i]))
    out = get16(es, ES_OUT)
    q = qnormalize(qmul(rotvec_to_quat(d[0], d[1], d[2]), _quat(out)))
    es[ES_OUT + 6], es[ES_OUT + 7], es[ES_OUT + 8], es[ES_OUT + 9] = q
    for i in range(3):
        es[ES_OUT + 3 + i] = out[3 + i] + d[3 + i]
        es[ES_OUT + i] = out[i] + d[6 + i]
    for i in range(9):
        es[ES_CORR + i] = c[i] + d[i]


@njit
def est_imu(ep, es, P, iq, mq, t, g, a):
    """``Estimator.imu`` with the sample (t, gyro ``g``, accel ``a``)."""
    dt = t - es[ES_LAST_IMU_T]
    if not dt > 0.0:
        return
    es[ES_LAST_IMU_T] = t
    es[ES_GYRO], es[ES_GYRO + 1], es[ES_GYRO + 2] = g
    if ep[EP_DELAY] <= 0.0:
        _core_step(ep, es, P, mq, iq, t, g, a, dt, -1)
        return
    o = get16(es, ES_OUT)
    o = (o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7], o[8], o[9], es[ES_CORE + 10],
         es[ES_CORE + 11], es[ES_CORE + 12], es[ES_CORE + 13], es[ES_CORE + 14],
         es[ES_CORE + 15])
    o = strapdown(o, g[0], g[1], g[2], a[0], a[1], a[2], dt, ep[EP_G])
    put16(es, ES_OUT, o)
    cap = iq.shape[0]
    head, n = int(es[ES_IQ_HEAD]), int(es[ES_IQ_N])
    slot = (head + n) % cap
    iq[slot, IQ_T] = t
    for i in range(3):
        iq[slot, IQ_GYRO + i] = g[i]
        iq[slot, IQ_ACC + i] = a[i]
    iq[slot, IQ_DT] = dt
    put16(iq[slot], IQ_OUT, o)
    for i in range(9):
        iq[slot, IQ_CORR + i] = es[ES_CORR + i]
    n += 1
    horizon = t - ep[EP_DELAY] + 1e-9
    while n > 0 and iq[head, IQ_T] <= horizon:
        e = head                              # not overwritten before the next sample
        head = (head + 1) % cap
        n -= 1
        es[ES_IQ_HEAD], es[ES_IQ_N] = head, n
        _core_step(ep, es, P, mq, iq, iq[e, IQ_T],
                   (iq[e, IQ_GYRO], iq[e, IQ_GYRO + 1], iq[e, IQ_GYRO + 2]),
                   (iq[e, IQ_ACC], iq[e, IQ_ACC + 1], iq[e, IQ_ACC + 2]), iq[e, IQ_DT], e)
    es[ES_IQ_HEAD], es[ES_IQ_N] = head, n


@njit
def pos_valid(ep, es):
    return es[ES_CORE_T] - es[ES_LAST_AID] <= ep[EP_NOAID]
