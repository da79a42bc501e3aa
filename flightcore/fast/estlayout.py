"""Index layout of the float64 arrays of the compiled estimator (``flightcore.fast.estimator``).

``EP`` estimator parameters (read only), ``ES`` estimator state, ``IQ`` rows of the IMU queue
behind the fusion horizon, ``MQ`` rows of queued measurements (also the sensor rig's latency
queue). A navigation state is 16 floats: position 3, velocity 3, quaternion 4, gyro bias 3,
accelerometer bias 3 (``flightcore.estimator.nav.NavState`` flattened).
"""

from __future__ import annotations

import numpy as np

from flightcore.estimator import EstimatorParams, NavState
from flightcore.estimator.ekf import initial_covariance

# --- EP: estimator parameters ----------------------------------------------------------------
EP_G, EP_FILTER_HZ, EP_DELAY = 0, 1, 2
EP_QV, EP_QA, EP_QBG, EP_QBA = 3, 4, 5, 6            # squared densities
EP_RH, EP_RV, EP_RVEL, EP_RBARO, EP_RHDG = 7, 8, 9, 10, 11   # measurement variances
EP_HAS_FIELD, EP_FIELD, EP_RMAG, EP_MAG_RESET = 12, 13, 16, 17
EP_RMOCAP_P, EP_RMOCAP_A, EP_DECL, EP_ORIGIN = 18, 19, 20, 21
EP_GATE_GPS_P, EP_GATE_GPS_V, EP_GATE_BARO, EP_GATE_HDG, EP_GATE_MAG, EP_GATE_MOCAP = (
    24, 25, 26, 27, 28, 29)
EP_NOAID, EP_TAU_V, EP_TAU_P, EP_P88 = 30, 31, 32, 33
EP_GPS_RESET, EP_MOCAP_RESET = 34, 35   # gate-rejection reset timeouts [s]
N_EP = 36

# --- ES: estimator state ---------------------------------------------------------------------
ES_CORE, ES_OUT = 0, 16                 # 16 each
ES_CORE_T, ES_LAST_IMU_T, ES_GYRO, ES_CORR = 32, 33, 34, 37      # gyro 3, corr 9
ES_FSUM, ES_DTSUM, ES_LAST_AID, ES_LAST_HGT = 46, 49, 50, 51     # fsum 3
ES_FUSED, ES_REJ, ES_LATE, ES_MAG_REJ, ES_YAW_RESETS = 52, 53, 54, 55, 56  # mag_rej NaN: None
ES_SEQ, ES_IQ_HEAD, ES_IQ_N, ES_MQ_N = 57, 58, 59, 60
ES_POS_RESETS = 61
N_ES = 62

# --- IQ: one queued IMU sample ---------------------------------------------------------------
IQ_T, IQ_GYRO, IQ_ACC, IQ_DT, IQ_OUT, IQ_CORR = 0, 1, 4, 7, 8, 24
N_IQ = 33

# --- MQ: one measurement ---------------------------------------------------------------------
MQ_TYPE, MQ_T, MQ_SEQ, MQ_WHEN, MQ_PAY = 0, 1, 2, 3, 4
N_MQ = 15
MT_GPS, MT_BARO, MT_MAG, MT_MOCAP = 0, 1, 2, 3
# GPS payload: lat, lon, alt, vel 3, eph, epv, speed accuracy, fix type, satellites
# BARO: pressure, temperature; MAG: field 3; MOCAP: position 3, quaternion 4


def pack_estimator(p: EstimatorParams, nav0: NavState, t0_s: float, eph_m: float, epv_m: float,
                   speed_accuracy_m_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(EP, ES, P) of ``Estimator(p, nav0, t0_s)``; the GPS variances use the fix's reported
    accuracies (constant per suite), squared here exactly as the reference squares them."""
    ep = np.zeros(N_EP)
    ep[EP_G], ep[EP_FILTER_HZ], ep[EP_DELAY] = p.gravity_m_s2, p.filter_hz, p.delay_s
    ep[EP_QV], ep[EP_QA] = p.accel_noise_m_s2_rthz ** 2, p.gyro_noise_rad_s_rthz ** 2
    ep[EP_QBG], ep[EP_QBA] = p.gyro_bias_rw_rad_s2_rthz ** 2, p.accel_bias_rw_m_s3_rthz ** 2
    ep[EP_RH] = max(p.gps_pos_noise_m, eph_m) ** 2
    ep[EP_RV] = max(p.gps_hgt_noise_m, epv_m) ** 2
    ep[EP_RVEL] = max(p.gps_vel_noise_m_s, speed_accuracy_m_s) ** 2
    ep[EP_RBARO], ep[EP_RHDG] = p.baro_noise_m ** 2, p.heading_noise_rad ** 2
    if p.mag_field_ned_gauss is not None:
        ep[EP_HAS_FIELD] = 1.0
        ep[EP_FIELD:EP_FIELD + 3] = p.mag_field_ned_gauss
    ep[EP_RMAG], ep[EP_MAG_RESET] = p.mag_noise_gauss ** 2, p.mag_reset_s
    ep[EP_RMOCAP_P], ep[EP_RMOCAP_A] = p.mocap_pos_noise_m ** 2, p.mocap_att_noise_rad ** 2
    ep[EP_DECL] = p.mag_declination_rad
    ep[EP_ORIGIN:EP_ORIGIN + 3] = p.origin_lla
    ep[EP_GATE_GPS_P:EP_GATE_MOCAP + 1] = (p.gps_pos_gate, p.gps_vel_gate, p.baro_gate,
                                           p.heading_gate, p.mag_gate, p.mocap_gate)
    ep[EP_NOAID], ep[EP_TAU_V], ep[EP_TAU_P] = p.noaid_timeout_s, p.tau_vel_s, p.tau_pos_s
    ep[EP_P88] = max(p.heading_noise_rad, 0.1) ** 2
    ep[EP_GPS_RESET], ep[EP_MOCAP_RESET] = p.gps_reset_timeout_s, p.mocap_reset_timeout_s
    es = np.zeros(N_ES)
    flat = (*nav0.pos_ned_m, *nav0.vel_ned_m_s, *nav0.q_ned_frd, *nav0.gyro_bias_frd_rad_s,
            *nav0.accel_bias_frd_m_s2)
    es[ES_CORE:ES_CORE + 16] = flat
    es[ES_OUT:ES_OUT + 16] = flat
    es[ES_CORE_T] = es[ES_LAST_IMU_T] = es[ES_LAST_AID] = es[ES_LAST_HGT] = t0_s
    es[ES_MAG_REJ] = np.nan
    return ep, es, initial_covariance(p)


def iq_capacity(p: EstimatorParams, imu_hz: float) -> int:
    """IMU samples the queue can hold behind the fusion horizon."""
    return int(p.delay_s * imu_hz) + 4
