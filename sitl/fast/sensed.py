"""The fused lockstep loop on sensor models: ``sitl.runner.run``'s loop body with the sensor
rig and the estimator at the sense -> estimate seam (the cascade flies on the estimate).

``fly_sensed`` is ``sitl.fast.loop.fly`` with, at the top of every tick, ``sense_tick`` and,
where ``fly`` builds the estimate from the true state, ``sensed_estimate``. The sensor and
estimator arrays (``sitl.fast.senslayout``, ``flightcore.fast.estlayout``) carry one row per
vehicle. ``fly_sensed_batch`` runs it over all vehicles in parallel (numba ``prange``).
"""

from __future__ import annotations

from flightcore.fast import njit, pnjit, prange
from flightcore.fast.kernels import attitude_step, position_step
from flightcore.fast.layout import CP_POS_DT, M_CASCADE_SAT, M_CMD
from sitl.fast.layout import (
    PP_DT,
    SP_ATT_EVERY,
    SP_DISTURBED,
    SP_MAX_ERROR,
    SP_N_FAIL,
    SP_N_PROF,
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
from sitl.fast.loop import _record, _row19
from sitl.fast.plant import exogenous, plant_step, specific_force_frd
from sitl.fast.sensors import sense_tick, sensed_estimate


@njit
def fly_sensed(v, k0, k_stop, cp_all, mem_all, pp_all, sp_all, prof, fail, pulse, vs_all,
               acc_all, ref, noise, log, log_on, rp_all, rs_all, z_all, out_all, pend_all,
               ep_all, es_all, P_all, iq_all, mq_all, tr_all, elog_all):
    """Advance vehicle ``v`` to tick ``k_stop`` (exclusive) or its end (``loop.fly``)."""
    vs = vs_all[v]
    if vs[VS_DONE] != 0.0:
        return
    cp, mem, pp = cp_all[v].copy(), mem_all[v].copy(), pp_all[v].copy()
    sp, acc = sp_all[v].copy(), acc_all[v].copy()
    rp, rs, z, outages = rp_all[v].copy(), rs_all[v].copy(), z_all[v].copy(), out_all[v].copy()
    pend, ep, es, P = pend_all[v].copy(), ep_all[v].copy(), es_all[v].copy(), P_all[v].copy()
    iq, mq, tr, elog = iq_all[v].copy(), mq_all[v].copy(), tr_all[v].copy(), elog_all[v]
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
        sense_tick(rp, rs, z, outages, pend, ep, es, P, iq, mq, tr, elog, t, x, omega,
                   specific_force_frd(pp, x, omega, landed, w))
        if k % att_every == 0:
            est = sensed_estimate(rs, es, omega)
            if k % pos_every == 0:
                j = k // pos_every
                tgt = _row19(ref, ref_row + j)
                position_step(cp, mem, tgt, est, t, pos_dt)
                err = _record(v, j, t, x, omega, tgt, mem, sp, acc, pulse, log, log_on)
                if err > max_error:
                    status = ST_FLY_AWAY
                    break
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
    rs_all[v, :] = rs
    pend_all[v] = pend
    es_all[v, :] = es
    P_all[v] = P
    iq_all[v] = iq
    mq_all[v] = mq
    tr_all[v] = tr


@pnjit
def fly_sensed_batch(k0, k_stop, cp_all, mem_all, pp_all, sp_all, prof, fail, pulse, vs_all,
                     acc_all, ref, noise, log, log_on, rp_all, rs_all, z_all, out_all,
                     pend_all, ep_all, es_all, P_all, iq_all, mq_all, tr_all, elog_all):
    """``fly_sensed`` for every vehicle, in parallel over vehicles."""
    for v in prange(vs_all.shape[0]):
        fly_sensed(v, k0, k_stop, cp_all, mem_all, pp_all, sp_all, prof, fail, pulse, vs_all,
                   acc_all, ref, noise, log, log_on, rp_all, rs_all, z_all, out_all, pend_all,
                   ep_all, es_all, P_all, iq_all, mq_all, tr_all, elog_all)
