"""The fused lockstep loop (``sitl.runner.run``'s loop body) for one vehicle and for a batch.

``fly(v, k0, k_stop, ...)`` advances vehicle ``v`` from its saved tick to ``k_stop`` (or its
end), with the turbulence noise of ticks ``k0 .. k0 + len`` in ``noise``; ``fly_batch`` runs
``fly`` over all vehicles in parallel (numba ``prange``). State goes in and out through the
arrays of ``sitl.fast.layout``, so a caller can run in chunks and resume.
"""

from __future__ import annotations

import math

from flightcore.fast import njit, pnjit, prange
from flightcore.fast.kernels import attitude_step, position_step, quat_to_euler
from flightcore.fast.layout import (
    CP_POS_DT,
    M_CASCADE_SAT,
    M_CMD,
    M_Q,
    M_Q_SET,
    M_THRUST,
    T_POS,
    T_YAW,
)
from sitl.fast.layout import (
    AC_MAX_SEL,
    AC_MAX_TILT,
    AC_N_ALL,
    AC_N_SEL,
    AC_SUMSQ_ALL,
    AC_SUMSQ_SEL,
    PP_DT,
    PU_END,
    PU_LAST_ABOVE,
    PU_N,
    PU_PEAK,
    PU_START,
    RECOVERY_BAND_M,
    SP_ATT_EVERY,
    SP_DISTURBED,
    SP_MAX_ERROR,
    SP_METRICS_FROM,
    SP_N_FAIL,
    SP_N_PROF,
    SP_N_PULSE,
    SP_N_STEPS,
    SP_NOISE_ROW,
    SP_POS_EVERY,
    SP_REF_ROW,
    SP_TURB,
    SP_WIND,
    SP_WIND_A,
    SP_WIND_S,
    ST_FLY_AWAY,
    ST_OK,
    VS_DONE,
    VS_GUST,
    VS_K,
    VS_K_END,
    VS_LANDED,
    VS_OMEGA,
    VS_SAT_TICKS,
    VS_STATUS,
    VS_W,
    VS_X,
)
from sitl.fast.plant import exogenous, plant_step, specific_force_frd


@njit
def _nanmax(cur, v):
    """numpy's max: NaN wins."""
    return v if (v > cur or v != v) else cur


@njit
def _row19(a, r):
    """Row ``r`` of a 2-D array as a tuple of 19 floats (no array view in the hot loop: views
    of arrays shared by all threads update one reference count and serialise the cores)."""
    return (a[r, 0], a[r, 1], a[r, 2], a[r, 3], a[r, 4], a[r, 5], a[r, 6], a[r, 7], a[r, 8],
            a[r, 9], a[r, 10], a[r, 11], a[r, 12], a[r, 13], a[r, 14], a[r, 15], a[r, 16],
            a[r, 17], a[r, 18])


@njit
def _record(v, j, t, x, omega, tgt, mem, sp, acc, pulse, log, log_on):
    """Metrics (and the log row) of one position tick; returns the 3-D error [m]."""
    ex, ey, ez = x[0] - tgt[T_POS], x[2] - tgt[T_POS + 1], x[4] - tgt[T_POS + 2]
    err = math.sqrt(ex * ex + ey * ey + ez * ez)
    cos_tilt = math.cos(x[6]) * math.cos(x[8])
    cos_tilt = -1.0 if cos_tilt < -1.0 else 1.0 if cos_tilt > 1.0 else cos_tilt
    tilt = math.degrees(math.acos(cos_tilt))
    acc[AC_SUMSQ_ALL] += err * err
    acc[AC_N_ALL] += 1.0
    acc[AC_MAX_TILT] = _nanmax(acc[AC_MAX_TILT], tilt) if acc[AC_N_ALL] > 1.0 else tilt
    if t >= sp[SP_METRICS_FROM]:
        acc[AC_MAX_SEL] = _nanmax(acc[AC_MAX_SEL], err) if acc[AC_N_SEL] > 0.0 else err
        acc[AC_SUMSQ_SEL] += err * err
        acc[AC_N_SEL] += 1.0
    for i in range(int(sp[SP_N_PULSE])):
        if pulse[v, i, PU_START] <= t < pulse[v, i, PU_END]:
            n = pulse[v, i, PU_N]
            pulse[v, i, PU_PEAK] = _nanmax(pulse[v, i, PU_PEAK], err) if n > 0.0 else err
            pulse[v, i, PU_N] = n + 1.0
            if err >= RECOVERY_BAND_M:
                pulse[v, i, PU_LAST_ABOVE] = t
    if log_on:
        if mem[M_Q_SET] != 0.0:
            r, p, y = quat_to_euler(mem[M_Q], mem[M_Q + 1], mem[M_Q + 2], mem[M_Q + 3])
        else:
            r = p = y = math.nan
        row = (t, x[0], x[2], x[4], x[1], x[3], x[5], x[6], x[8], x[10], x[7], x[9], x[11],
               tgt[T_POS], tgt[T_POS + 1], tgt[T_POS + 2], tgt[T_YAW], r, p, y, mem[M_THRUST],
               omega[0], omega[1], omega[2], omega[3], mem[M_CASCADE_SAT])
        for c in range(26):
            log[v, j, c] = row[c]
    return err


@njit
def fly(v, k0, k_stop, cp_all, mem_all, pp_all, sp_all, prof, fail, pulse, vs_all, acc_all,
        ref, noise, log, log_on):
    """Advance vehicle ``v`` to tick ``k_stop`` (exclusive) or its end; see module docstring."""
    vs = vs_all[v]
    if vs[VS_DONE] != 0.0:
        return
    # Private copies: a view of an array shared by all threads would bump its one reference
    # count from every core.
    cp, mem, pp = cp_all[v].copy(), mem_all[v].copy(), pp_all[v].copy()
    sp, acc = sp_all[v].copy(), acc_all[v].copy()
    dt = pp[PP_DT]
    n_steps = int(sp[SP_N_STEPS])
    pos_every, att_every = int(sp[SP_POS_EVERY]), int(sp[SP_ATT_EVERY])
    ref_row = int(sp[SP_REF_ROW])
    disturbed = sp[SP_DISTURBED] != 0.0
    turb = sp[SP_TURB] != 0.0
    noise_row = int(sp[SP_NOISE_ROW])
    n_prof, n_fail = int(sp[SP_N_PROF]), int(sp[SP_N_FAIL])
    wa, ws = sp[SP_WIND_A], sp[SP_WIND_S]
    max_error = sp[SP_MAX_ERROR]
    pos_dt = cp[CP_POS_DT]
    xs = vs[VS_X:VS_X + 12]
    x = (xs[0], xs[1], xs[2], xs[3], xs[4], xs[5], xs[6], xs[7], xs[8], xs[9], xs[10], xs[11])
    omega = (vs[VS_OMEGA], vs[VS_OMEGA + 1], vs[VS_OMEGA + 2], vs[VS_OMEGA + 3])
    ww = vs[VS_W:VS_W + 13]
    w = (ww[0], ww[1], ww[2], ww[3], ww[4], ww[5], ww[6], ww[7], ww[8], ww[9], ww[10], ww[11],
         ww[12])
    g0, g1, g2 = vs[VS_GUST], vs[VS_GUST + 1], vs[VS_GUST + 2]
    landed = vs[VS_LANDED] != 0.0
    sat_ticks = vs[VS_SAT_TICKS]
    status = ST_OK
    k = int(vs[VS_K])
    end = min(k_stop, n_steps)
    k_last = k - 1
    while k < end:
        k_last = k
        t = k * dt
        if k % att_every == 0:
            if k % pos_every == 0:
                sf = specific_force_frd(pp, x, omega, landed, w)
                est = (x[0], x[2], x[4], x[1], x[3], x[5], x[6], x[8], x[10], x[7], x[9], x[11],
                       sf[0], sf[1], sf[2], omega[0], omega[1], omega[2], omega[3])
                j = k // pos_every
                tgt = _row19(ref, ref_row + j)
                position_step(cp, mem, tgt, est, t, pos_dt)
                err = _record(v, j, t, x, omega, tgt, mem, sp, acc, pulse, log, log_on)
                if err > max_error:
                    status = ST_FLY_AWAY
                    break
            else:
                est = (x[0], x[2], x[4], x[1], x[3], x[5], x[6], x[8], x[10], x[7], x[9], x[11],
                       0.0, 0.0, 0.0, omega[0], omega[1], omega[2], omega[3])
            attitude_step(cp, mem, est, t)
            sat_ticks += mem[M_CASCADE_SAT]
        if disturbed:
            m0, m1, m2 = sp[SP_WIND], sp[SP_WIND + 1], sp[SP_WIND + 2]
            if turb:
                kk = k - k0
                g0 = wa * g0 + ws * noise[noise_row, kk, 0]
                g1 = wa * g1 + ws * noise[noise_row, kk, 1]
                g2 = wa * g2 + ws * noise[noise_row, kk, 2]
                m0, m1, m2 = m0 + g0, m1 + g1, m2 + g2
            w = exogenous(t, prof, fail, v, n_prof, n_fail, m0, m1, m2)
        cmd = (mem[M_CMD], mem[M_CMD + 1], mem[M_CMD + 2], mem[M_CMD + 3])
        x, omega, landed, st = plant_step(pp, x, omega, landed, cmd, w, dt)
        if st != ST_OK:
            status = st
            break
        k += 1
    for i in range(12):
        vs[VS_X + i] = x[i]
    for i in range(4):
        vs[VS_OMEGA + i] = omega[i]
    for i in range(13):
        vs[VS_W + i] = w[i]
    vs[VS_GUST], vs[VS_GUST + 1], vs[VS_GUST + 2] = g0, g1, g2
    vs[VS_LANDED] = 1.0 if landed else 0.0
    vs[VS_SAT_TICKS] = sat_ticks
    vs[VS_STATUS] = status
    vs[VS_K] = k
    if k_last >= 0:
        vs[VS_K_END] = k_last
    if status != ST_OK or k >= n_steps:
        vs[VS_DONE] = 1.0
    mem_all[v, :] = mem
    acc_all[v, :] = acc


@pnjit
def fly_batch(k0, k_stop, cp_all, mem_all, pp_all, sp_all, prof, fail, pulse, vs_all, acc_all,
              ref, noise, log, log_on):
    """``fly`` for every vehicle, in parallel over vehicles."""
    for v in prange(vs_all.shape[0]):
        fly(v, k0, k_stop, cp_all, mem_all, pp_all, sp_all, prof, fail, pulse, vs_all,
            acc_all, ref, noise, log, log_on)
