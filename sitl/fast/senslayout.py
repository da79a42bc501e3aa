"""Index layout of the sensor rig's float64 arrays (``sitl.fast.sensors``) and their packing.

``RP`` rig parameters, ``RS`` rig state (model states, timers, noise cursors, queue counts), the
noise blocks ``Z[stream, row, :]`` of each sensor's own seeded Generator (``Z_*`` streams, the
rows ``sitl.sensors.noise.GaussianBlocks`` would hand out, refilled between kernel calls), the
outage windows and the truth ring (``TR`` rows: t and the 12-float plant state) the estimation
log compares the filter's fusion horizon against.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.sensors import models
from sitl.sensors.params import SensorSuite

RP_IMU_EVERY, RP_HOVER, RP_IMU_DT, RP_SG, RP_SA, RP_VIB_A, RP_VIB_G, RP_KBG, RP_KBA = range(9)
RP_HAS = 9                              # 4 flags: baro, mag, gps, mocap
RP_PERIOD = 13                          # 4 periods [s], same order
RP_HOME = 17                            # 3: lat, lon [deg], alt [m]
RP_BARO_OFF, RP_BARO_NOISE, RP_BARO_K = 20, 21, 22
RP_FIELD, RP_MAG_N = 23, 26             # 3 each
RP_GPS_LAT, RP_GPS_PM, RP_GPS_KP, RP_GPS_VM, RP_GPS_KV = 29, 30, 31, 34, 35   # kp, kv: 3 each
RP_EPH, RP_EPV, RP_SACC, RP_SATS, RP_N_OUT = 38, 39, 40, 41, 42
RP_MOCAP_LAT, RP_MOCAP_SP, RP_MOCAP_SA = 43, 44, 45
RP_LOG_EVERY = 46
N_RP = 47

RS_BG, RS_BA, RS_KG, RS_KA, RS_PHASE = 0, 3, 6, 9, 12
RS_DRIFT, RS_PE, RS_VE, RS_NEXT = 16, 17, 20, 23        # next: 4 timers
RS_K, RS_ZI, RS_NPEND = 27, 28, 33                      # zi: 5 noise cursors
RS_ACC = 34                                             # 3: newest accelerometer sample
RS_TR_HEAD, RS_TR_N, RS_NLOG = 37, 38, 39
N_RS = 40

Z_IMU, Z_BARO, Z_MAG, Z_GPS, Z_MOCAP = 0, 1, 2, 3, 4
Z_WIDTH = (models.IMU_NORMALS, models.BARO_NORMALS, models.MAG_NORMALS, models.GPS_NORMALS,
           models.MOCAP_NORMALS)
N_Z = 12
N_ELOG = 15                             # len(sitl.sensing.EST_COLUMNS)


def pack_rig(suite: SensorSuite, imu_state: models.ImuState, hover_speed_rad_s: float,
             plant_hz: int, log_every: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(RP, RS, outage windows) of ``SensorRig(suite, ...)`` after ``imu_init``."""
    rp, rs = np.zeros(N_RP), np.zeros(N_RS)
    imu = suite.imu
    assert imu is not None
    dt = 1.0 / imu.rate_hz
    rp[RP_IMU_EVERY], rp[RP_HOVER], rp[RP_IMU_DT] = plant_hz // imu.rate_hz, hover_speed_rad_s, dt
    rp[RP_SG] = imu.gyro_noise_rad_s_rthz * math.sqrt(imu.rate_hz)
    rp[RP_SA] = imu.accel_noise_m_s2_rthz * math.sqrt(imu.rate_hz)
    rp[RP_VIB_A], rp[RP_VIB_G] = imu.vibration_accel_m_s2, imu.vibration_gyro_rad_s
    rp[RP_KBG] = imu.gyro_bias_rw_rad_s2_rthz * math.sqrt(dt)
    rp[RP_KBA] = imu.accel_bias_rw_m_s3_rthz * math.sqrt(dt)
    for i, s in enumerate((suite.baro, suite.mag, suite.gps, suite.mocap)):
        if s is not None:
            rp[RP_HAS + i], rp[RP_PERIOD + i] = 1.0, 1.0 / s.rate_hz
    rp[RP_HOME:RP_HOME + 3] = suite.home.lla()
    if suite.baro is not None:
        b = suite.baro
        rp[RP_BARO_OFF], rp[RP_BARO_NOISE] = b.offset_pa, b.noise_pa
        rp[RP_BARO_K] = b.drift_rw_pa_rts * math.sqrt(1.0 / b.rate_hz)
    if suite.mag is not None:
        rp[RP_FIELD:RP_FIELD + 3] = models.earth_field_ned_gauss(suite.mag)
        rp[RP_MAG_N:RP_MAG_N + 3] = suite.mag.noise_gauss
    out = np.zeros((1, 2))
    if suite.gps is not None:
        g = suite.gps
        rp[RP_GPS_LAT], rp[RP_GPS_PM], rp[RP_GPS_VM] = g.latency_s, g.pos_markov, g.vel_markov
        rp[RP_GPS_KP:RP_GPS_KP + 3] = (g.pos_drive_m, g.pos_drive_m, g.pos_drive_m * g.vertical_pos)
        rp[RP_GPS_KV:RP_GPS_KV + 3] = (g.vel_drive_m_s, g.vel_drive_m_s,
                                       g.vel_drive_m_s * g.vertical_vel)
        rp[RP_EPH], rp[RP_EPV], rp[RP_SACC] = g.eph_m, g.epv_m, g.speed_accuracy_m_s
        rp[RP_SATS], rp[RP_N_OUT] = g.satellites, len(g.outages_s)
        if g.outages_s:
            out = np.array(g.outages_s, dtype=float).reshape(-1, 2)
    if suite.mocap is not None:
        m = suite.mocap
        rp[RP_MOCAP_LAT], rp[RP_MOCAP_SP], rp[RP_MOCAP_SA] = (m.latency_s, m.pos_noise_m,
                                                              m.att_noise_rad)
    rp[RP_LOG_EVERY] = log_every
    st = imu_state
    rs[RS_BG:RS_BG + 3], rs[RS_BA:RS_BA + 3] = st.gyro_bias_rad_s, st.accel_bias_m_s2
    rs[RS_KG:RS_KG + 3], rs[RS_KA:RS_KA + 3] = st.gyro_scale, st.accel_scale
    rs[RS_PHASE:RS_PHASE + 4] = st.rotor_phase_rad
    return rp, rs, out


def noise_rows(chunk_steps: int) -> int:
    """Rows of noise per stream that cover one kernel call of ``chunk_steps`` plant ticks (no
    sensor is faster than the plant: one sample per tick at most)."""
    return chunk_steps + 2


def refill(z: np.ndarray, rs: np.ndarray, rngs: list[np.random.Generator]) -> None:
    """Move each stream's unused rows to the front and draw the rest from its Generator, so
    the kernel reads the same sequence of normals the reference draws, whatever the chunking."""
    rows = z.shape[1]
    for s, rng in enumerate(rngs):
        used = int(rs[RS_ZI + s])
        w = Z_WIDTH[s]
        if used == 0 and rs[RS_K] > 0:
            continue
        left = rows - used if rs[RS_K] > 0 else 0
        z[s, :left, :w] = z[s, used:used + left, :w]
        z[s, left:, :w] = rng.standard_normal((rows - left, w))
        rs[RS_ZI + s] = 0.0
