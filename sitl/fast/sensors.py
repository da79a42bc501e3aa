"""The sensor rig and the sense -> estimate seam as compiled kernels (``sitl.sensors.models``,
``sitl.sensors.rig.SensorRig``, ``sitl.sensing.Sensing``), in the reference's order.

    sense_tick(...)         Sensing.tick: sample what is due, deliver what arrived, feed the
                            estimator (measurements before the IMU), keep the truth and the log
    sensed_estimate(...)    Sensing.estimate as the cascade's EST tuple

Noise comes pre-drawn (``senslayout.refill``) from the same seeded Generators, row by row.
"""

from __future__ import annotations

import math

from flightcore.fast import njit
from flightcore.fast.estimator import (
    est_imu,
    est_measure,
    get16,
    pos_valid,
    qmul,
    rotate_inverse,
    rotvec_to_quat,
)
from flightcore.fast.estlayout import (
    ES_CORE,
    ES_CORE_T,
    ES_GYRO,
    ES_OUT,
    MQ_PAY,
    MQ_T,
    MQ_TYPE,
    MQ_WHEN,
    MT_BARO,
    MT_GPS,
    MT_MAG,
    MT_MOCAP,
    N_MQ,
)
from flightcore.fast.kernels import euler_to_quat, quat_to_euler
from sitl.fast.senslayout import (
    RP_BARO_K,
    RP_BARO_NOISE,
    RP_BARO_OFF,
    RP_EPH,
    RP_EPV,
    RP_FIELD,
    RP_GPS_KP,
    RP_GPS_KV,
    RP_GPS_LAT,
    RP_GPS_PM,
    RP_GPS_VM,
    RP_HAS,
    RP_HOME,
    RP_HOVER,
    RP_IMU_DT,
    RP_IMU_EVERY,
    RP_KBA,
    RP_KBG,
    RP_LOG_EVERY,
    RP_MAG_N,
    RP_MOCAP_LAT,
    RP_MOCAP_SA,
    RP_MOCAP_SP,
    RP_N_OUT,
    RP_PERIOD,
    RP_SA,
    RP_SACC,
    RP_SATS,
    RP_SG,
    RP_VIB_A,
    RP_VIB_G,
    RS_ACC,
    RS_BA,
    RS_BG,
    RS_DRIFT,
    RS_K,
    RS_KA,
    RS_KG,
    RS_NEXT,
    RS_NLOG,
    RS_NPEND,
    RS_PE,
    RS_PHASE,
    RS_TR_HEAD,
    RS_TR_N,
    RS_VE,
    RS_ZI,
    Z_BARO,
    Z_GPS,
    Z_IMU,
    Z_MAG,
    Z_MOCAP,
)

TWO_PI = 2.0 * math.pi
EARTH_RADIUS_M = 6_378_137.0
ISA_T0_K, ISA_P0_PA, ISA_LAPSE_K_M, ISA_EXPONENT = 288.15, 101_325.0, 0.0065, 5.255877


@njit
def _z(rs, z, s):
    """Index of the next noise row of stream ``s`` (GaussianBlocks.next)."""
    i = int(rs[RS_ZI + s])
    rs[RS_ZI + s] = i + 1
    return i


@njit
def _imu(rp, rs, z, w, f, omega):
    """``models.imu_sample``: (gyro, accel) and the new IMU state in ``rs``."""
    r = _z(rs, z, Z_IMU)
    sg, sa = rp[RP_SG], rp[RP_SA]
    g0 = rs[RS_KG] * w[0] + rs[RS_BG] + sg * z[Z_IMU, r, 0]
    g1 = rs[RS_KG + 1] * w[1] + rs[RS_BG + 1] + sg * z[Z_IMU, r, 1]
    g2 = rs[RS_KG + 2] * w[2] + rs[RS_BG + 2] + sg * z[Z_IMU, r, 2]
    a0 = rs[RS_KA] * f[0] + rs[RS_BA] + sa * z[Z_IMU, r, 3]
    a1 = rs[RS_KA + 1] * f[1] + rs[RS_BA + 1] + sa * z[Z_IMU, r, 4]
    a2 = rs[RS_KA + 2] * f[2] + rs[RS_BA + 2] + sa * z[Z_IMU, r, 5]
    va, vg = rp[RP_VIB_A], rp[RP_VIB_G]
    if va > 0.0 or vg > 0.0:
        dt = rp[RP_IMU_DT]
        for j in range(4):
            rs[RS_PHASE + j] = (rs[RS_PHASE + j] + omega[j] * dt) % TWO_PI
        for j in range(4):
            ratio = omega[j] / rp[RP_HOVER]
            amp = ratio ** 2 * 0.25
            ph = rs[RS_PHASE + j]
            s0, s1, s2 = math.sin(ph), math.sin(ph + 2.0944), math.sin(ph + 2 * 2.0944)
            a0, a1, a2 = a0 + va * amp * s0, a1 + va * amp * s1, a2 + va * amp * s2
            g0, g1, g2 = g0 + vg * amp * s0, g1 + vg * amp * s1, g2 + vg * amp * s2
    kbg, kba = rp[RP_KBG], rp[RP_KBA]
    for i in range(3):
        rs[RS_BG + i] = rs[RS_BG + i] + kbg * z[Z_IMU, r, 6 + i]
        rs[RS_BA + i] = rs[RS_BA + i] + kba * z[Z_IMU, r, 9 + i]
    return (g0, g1, g2), (a0, a1, a2)


@njit
def _due(rp, rs, i, t):
    """``_Timer.due`` of sensor ``i`` (baro, mag, gps, mocap)."""
    if rp[RP_HAS + i] == 0.0 or t + 1e-9 < rs[RS_NEXT + i]:
        return False
    rs[RS_NEXT + i] += rp[RP_PERIOD + i]
    return True


@njit
def _push(rs, pend, when, kind, t):
    """Append a row to the rig's latency queue; returns it for the payload."""
    n = int(rs[RS_NPEND])
    rs[RS_NPEND] = n + 1
    row = pend[n]
    row[MQ_TYPE], row[MQ_T], row[MQ_WHEN] = kind, t, when
    return row


@njit
def _ned_to_lla(rp, n, e, d):
    lat0, lon0, alt0 = rp[RP_HOME], rp[RP_HOME + 1], rp[RP_HOME + 2]
    return (lat0 + math.degrees(n / EARTH_RADIUS_M),
            lon0 + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(lat0)))),
            alt0 - d)


@njit
def _sample_aiding(rp, rs, z, outages, pend, t, x):
    """Baro, mag, GPS and mocap when due, queued with their delivery times."""
    if _due(rp, rs, 0, t):
        r = _z(rs, z, Z_BARO)
        alt = rp[RP_HOME + 2] - x[4]
        pa = (ISA_P0_PA * (1.0 - ISA_LAPSE_K_M * alt / ISA_T0_K) ** ISA_EXPONENT
              + rp[RP_BARO_OFF] + rs[RS_DRIFT] + rp[RP_BARO_NOISE] * z[Z_BARO, r, 0])
        row = _push(rs, pend, t, MT_BARO, t)
        row[MQ_PAY], row[MQ_PAY + 1] = pa, 15.0 - 0.0065 * alt
        rs[RS_DRIFT] = rs[RS_DRIFT] + rp[RP_BARO_K] * z[Z_BARO, r, 1]
    if _due(rp, rs, 1, t):
        r = _z(rs, z, Z_MAG)
        cf, sf = math.cos(x[6]), math.sin(x[6])
        ct, st = math.cos(x[8]), math.sin(x[8])
        cp, sp = math.cos(x[10]), math.sin(x[10])
        R = (ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp,
             ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp,
             -st, sf * ct, cf * ct)
        b = rotate_inverse(R, (rp[RP_FIELD], rp[RP_FIELD + 1], rp[RP_FIELD + 2]))
        row = _push(rs, pend, t, MT_MAG, t)
        for i in range(3):
            row[MQ_PAY + i] = b[i] + rp[RP_MAG_N + i] * z[Z_MAG, r, i]
    if _due(rp, rs, 2, t):
        r = _z(rs, z, Z_GPS)
        for i in range(3):
            rs[RS_PE + i] = rp[RP_GPS_PM] * rs[RS_PE + i] + rp[RP_GPS_KP + i] * z[Z_GPS, r, i]
            rs[RS_VE + i] = (rp[RP_GPS_VM] * rs[RS_VE + i]
                             + rp[RP_GPS_KV + i] * z[Z_GPS, r, 3 + i])
        outage = False
        for j in range(int(rp[RP_N_OUT])):
            if outages[j, 0] <= t < outages[j, 1]:
                outage = True
        row = _push(rs, pend, t + rp[RP_GPS_LAT], MT_GPS, t)
        if outage:
            lla = _ned_to_lla(rp, x[0], x[2], x[4])
            pay = (lla[0], lla[1], lla[2], 0.0, 0.0, 0.0, 100.0, 100.0, 100.0, 0.0, 0.0)
        else:
            lla = _ned_to_lla(rp, x[0] + rs[RS_PE], x[2] + rs[RS_PE + 1], x[4] + rs[RS_PE + 2])
            pay = (lla[0], lla[1], lla[2], x[1] + rs[RS_VE], x[3] + rs[RS_VE + 1],
                   x[5] + rs[RS_VE + 2], rp[RP_EPH], rp[RP_EPV], rp[RP_SACC], 3.0, rp[RP_SATS])
        for i in range(11):
            row[MQ_PAY + i] = pay[i]
    if _due(rp, rs, 3, t):
        r = _z(rs, z, Z_MOCAP)
        sp_, sa = rp[RP_MOCAP_SP], rp[RP_MOCAP_SA]
        dq = rotvec_to_quat(sa * z[Z_MOCAP, r, 3], sa * z[Z_MOCAP, r, 4], sa * z[Z_MOCAP, r, 5])
        q = qmul(dq, euler_to_quat(x[6], x[8], x[10]))
        row = _push(rs, pend, t + rp[RP_MOCAP_LAT], MT_MOCAP, t)
        pay = (x[0] + sp_ * z[Z_MOCAP, r, 0], x[2] + sp_ * z[Z_MOCAP, r, 1],
               x[4] + sp_ * z[Z_MOCAP, r, 2], q[0], q[1], q[2], q[3])
        for i in range(7):
            row[MQ_PAY + i] = pay[i]


@njit
def sense_tick(rp, rs, z, outages, pend, ep, es, P, iq, mq, tr, elog, t, x, omega, sf):
    """``Sensing.tick(t, x, omega, sf)``."""
    imu_due = int(rs[RS_K]) % int(rp[RP_IMU_EVERY]) == 0
    if imu_due:
        g, a = _imu(rp, rs, z, (x[7], x[9], x[11]), sf, omega)
        rs[RS_ACC], rs[RS_ACC + 1], rs[RS_ACC + 2] = a
    k_log = int(rs[RS_K])
    rs[RS_K] = k_log + 1
    _sample_aiding(rp, rs, z, outages, pend, t, x)
    n = int(rs[RS_NPEND])
    keep = 0
    for i in range(n):                       # delivery in queue order, the rest kept in order
        if t + 1e-9 >= pend[i, MQ_WHEN]:
            est_measure(ep, es, P, mq, pend[i])
        else:
            if keep != i:
                for j in range(N_MQ):
                    pend[keep, j] = pend[i, j]
            keep += 1
    rs[RS_NPEND] = keep
    if imu_due:
        est_imu(ep, es, P, iq, mq, t, g, a)
    cap = tr.shape[0]
    head, m = int(rs[RS_TR_HEAD]), int(rs[RS_TR_N])
    slot = (head + m) % cap
    tr[slot, 0] = t
    for i in range(12):
        tr[slot, 1 + i] = x[i]
    m += 1
    while m > 0 and tr[head, 0] < es[ES_CORE_T] - 1e-9:
        head = (head + 1) % cap
        m -= 1
    rs[RS_TR_HEAD], rs[RS_TR_N] = head, m
    if k_log % int(rp[RP_LOG_EVERY]) == 0:
        _log(rp, rs, ep, es, P, tr, elog, t, x)


@njit
def _dist3(a0, a1, a2, b0, b1, b2):
    d0, d1, d2 = a0 - b0, a1 - b1, a2 - b2
    return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@njit
def _nees6(P, e):
    """e^T P[:6, :6]^-1 e by Gaussian elimination with partial pivoting."""
    A = P[:6, :6].copy()
    b = e.copy()
    for c in range(6):
        p = c
        for r in range(c + 1, 6):
            if abs(A[r, c]) > abs(A[p, c]):
                p = r
        if p != c:
            for j in range(6):
                A[c, j], A[p, j] = A[p, j], A[c, j]
            b[c], b[p] = b[p], b[c]
        for r in range(c + 1, 6):
            f = A[r, c] / A[c, c]
            for j in range(c, 6):
                A[r, j] -= f * A[c, j]
            b[r] -= f * b[c]
    s = b.copy()
    for c in range(5, -1, -1):
        acc = b[c]
        for j in range(c + 1, 6):
            acc -= A[c, j] * s[j]
        s[c] = acc / A[c, c]
    out = 0.0
    for i in range(6):
        out += e[i] * s[i]
    return out


@njit
def _log(rp, rs, ep, es, P, tr, elog, t, x):
    """One row of ``Sensing._log`` (columns of ``sitl.sensing.EST_COLUMNS``)."""
    o = get16(es, ES_OUT)
    e = quat_to_euler(o[6], o[7], o[8], o[9])
    pe = _dist3(o[0], o[1], o[2], x[0], x[2], x[4])
    ve = _dist3(o[3], o[4], o[5], x[1], x[3], x[5])
    qt = euler_to_quat(x[6], x[8], x[10])
    dot = abs(qt[0] * o[6] + qt[1] * o[7] + qt[2] * o[8] + qt[3] * o[9])
    ae = math.degrees(2.0 * math.acos(min(1.0, dot)))
    nees = math.nan
    if rs[RS_TR_N] > 0:
        h = int(rs[RS_TR_HEAD])
        if abs(tr[h, 0] - es[ES_CORE_T]) < 1e-6:
            c = ES_CORE
            err = tr[h, 1:7].copy()
            err[0], err[1], err[2] = (tr[h, 1] - es[c], tr[h, 3] - es[c + 1],
                                      tr[h, 5] - es[c + 2])
            err[3], err[4], err[5] = (tr[h, 2] - es[c + 3], tr[h, 4] - es[c + 4],
                                      tr[h, 6] - es[c + 5])
            nees = _nees6(P, err)
    j = int(rs[RS_NLOG])
    if j < elog.shape[0]:
        row = (t, o[0], o[1], o[2], o[3], o[4], o[5], e[0], e[1], e[2], pe, ve, ae, nees,
               1.0 if pos_valid(ep, es) else 0.0)
        for c in range(15):
            elog[j, c] = row[c]
    rs[RS_NLOG] = j + 1


@njit
def sensed_estimate(rs, es, omega):
    """``Sensing.estimate(omega)`` as the EST tuple of ``flightcore.fast.layout``."""
    o = get16(es, ES_OUT)
    e = quat_to_euler(o[6], o[7], o[8], o[9])
    c = ES_CORE
    return (o[0], o[1], o[2], o[3], o[4], o[5], e[0], e[1], e[2],
            es[ES_GYRO] - es[c + 10], es[ES_GYRO + 1] - es[c + 11], es[ES_GYRO + 2] - es[c + 12],
            rs[RS_ACC] - o[13], rs[RS_ACC + 1] - o[14], rs[RS_ACC + 2] - o[15],
            omega[0], omega[1], omega[2], omega[3])
