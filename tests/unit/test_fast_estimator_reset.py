"""The compiled estimator's gate-rejection resets (``flightcore.fast.estimator._reset_to``) equal
the reference's (``Estimator._reset_to``, EKF2 reset_timeout_max / no_aid_timeout_max): the same
samples in, the same navigation state, covariance, output predictor and reset count out."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from flightcore.estimator import Estimator, EstimatorParams, GpsFix, ImuSample, MocapPose, NavState
from flightcore.estimator.geo import ned_to_lla
from flightcore.fast import estlayout as el
from flightcore.fast.estimator import est_imu, est_measure

G = 9.81
ORIGIN = (47.397742, 8.545594, 488.0)


def _pair(p: EstimatorParams, wrong_ned_m: tuple[float, float, float], fix: GpsFix | None):
    """The reference and compiled filters, both confident and wrong by ``wrong_ned_m``."""
    nav0 = NavState(wrong_ned_m, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    ref = Estimator(p, nav0)
    ref.P[:6, :6] *= 1e-6
    g = (fix.eph_m, fix.epv_m, fix.speed_accuracy_m_s) if fix else (0.0, 0.0, 0.0)
    ep, es, P = el.pack_estimator(p, nav0, 0.0, *g)
    P[:6, :6] *= 1e-6
    iq = np.zeros((el.iq_capacity(p, 1000.0), el.N_IQ))
    mq = np.zeros((64, el.N_MQ))
    return ref, (ep, es, P, iq, mq)


def _row(kind: int, t: float, *payload: float) -> np.ndarray:
    m = np.zeros(el.N_MQ)
    m[el.MQ_TYPE], m[el.MQ_T] = kind, t
    m[el.MQ_PAY:el.MQ_PAY + len(payload)] = payload
    return m


def _run(ref: Estimator, fast, seconds: float, aid) -> None:
    ep, es, P, iq, mq = fast
    for k in range(1, int(seconds * 1000) + 1):
        t = k / 1000.0
        ref.imu(ImuSample(t, (0.0, 0.0, 0.0), (0.0, 0.0, -G)))
        est_imu(ep, es, P, iq, mq, t, (0.0, 0.0, 0.0), (0.0, 0.0, -G))
        pair = aid(k, t)
        if pair is not None:
            ref.measure(pair[0])
            est_measure(ep, es, P, mq, pair[1])


def _assert_same(ref: Estimator, fast) -> None:
    _, es, P, *_ = fast
    c, o = ref.core, ref.out
    flat = (*c.pos_ned_m, *c.vel_ned_m_s, *c.q_ned_frd, *c.gyro_bias_frd_rad_s,
            *c.accel_bias_frd_m_s2)
    out = (*o.pos_ned_m, *o.vel_ned_m_s, *o.q_ned_frd)
    np.testing.assert_allclose(es[el.ES_CORE:el.ES_CORE + 16], flat, rtol=0, atol=1e-12)
    np.testing.assert_allclose(es[el.ES_OUT:el.ES_OUT + 10], out, rtol=0, atol=1e-12)
    np.testing.assert_allclose(P, ref.P, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(es[el.ES_CORR:el.ES_CORR + 9], ref._corr, rtol=0, atol=1e-12)
    st = ref.status()
    assert es[el.ES_POS_RESETS] == st.pos_resets
    assert es[el.ES_LAST_AID] == pytest.approx(ref._last_aid_t, abs=1e-12)


def test_mocap_reset_matches_the_reference() -> None:
    p = EstimatorParams(gravity_m_s2=G, mocap_pos_noise_m=5e-4)
    ref, fast = _pair(p, (0.0, 0.0, 0.5), None)
    q = (1.0, 0.0, 0.0, 0.0)

    def aid(k: int, t: float):
        if k % 5:
            return None
        return MocapPose(t, (0.0, 0.0, 0.0), q), _row(el.MT_MOCAP, t, 0.0, 0.0, 0.0, *q)

    _run(ref, fast, 2.0, aid)
    assert ref.status().pos_resets == 1
    _assert_same(ref, fast)


def test_gps_reset_matches_the_reference_with_a_fusion_horizon() -> None:
    p = EstimatorParams(gravity_m_s2=G, origin_lla=ORIGIN, delay_s=0.1, gps_pos_noise_m=0.05,
                        gps_vel_noise_m_s=0.05)
    lat, lon, alt = ned_to_lla(ORIGIN, (0.0, 0.0, 0.0))
    fix = GpsFix(0.0, lat, lon, alt, (0.0, 0.0, 0.0), 0.05, 0.1, 0.05)

    def aid(k: int, t: float):
        if k % 100:
            return None
        f = fix._replace(t_s=t)
        return f, _row(el.MT_GPS, t, f.lat_deg, f.lon_deg, f.alt_m, 0.0, 0.0, 0.0, f.eph_m,
                       f.epv_m, f.speed_accuracy_m_s, 3.0, 10.0)

    ref, fast = _pair(p, (4.0, -3.0, 0.0), fix)
    _run(ref, fast, 10.0, aid)
    assert ref.status().pos_resets >= 1
    _assert_same(ref, fast)
