"""Sensor models as pure functions: (params, state, truth, unit normals) -> (sample, state).

Truth comes in as plain floats (NED position/velocity, body-to-NED attitude, FRD rates and
specific force); the unit normals come from ``noise.GaussianBlocks`` so every run is a function
of its seed. Frames: NED world, FRD body.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from flightcore.estimator.geo import ned_to_lla, pressure_from_altitude
from flightcore.estimator.measurements import BaroSample, GpsFix, ImuSample, MagSample, MocapPose
from flightcore.estimator.nav import qmul, rotate_inverse, rotvec_to_quat
from flightcore.frames import Mat3, Quat, Vec3
from sitl.sensors.params import BaroParams, GpsParams, ImuParams, MagParams, MocapParams

TWO_PI = 2.0 * math.pi
ZERO3: Vec3 = (0.0, 0.0, 0.0)


# ---- IMU ----------------------------------------------------------------------------------
class ImuState(NamedTuple):
    gyro_bias_rad_s: Vec3
    accel_bias_m_s2: Vec3
    gyro_scale: Vec3                    # (1 + s) per axis
    accel_scale: Vec3
    rotor_phase_rad: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


IMU_NORMALS = 12                        # white gyro, white accel, gyro bias rw, accel bias rw


def imu_init(p: ImuParams, rng: np.random.Generator) -> ImuState:
    """Turn-on biases and scale errors drawn once per run; rotor phases uniform."""
    z = rng.standard_normal(12).tolist()
    ph = rng.uniform(0.0, TWO_PI, 4).tolist()
    g, a = p.gyro_turn_on_bias_rad_s, p.accel_turn_on_bias_m_s2
    sg, sa = p.gyro_scale_error, p.accel_scale_error
    return ImuState((g * z[0], g * z[1], g * z[2]), (a * z[3], a * z[4], a * z[5]),
                    (1 + sg * z[6], 1 + sg * z[7], 1 + sg * z[8]),
                    (1 + sa * z[9], 1 + sa * z[10], 1 + sa * z[11]), tuple(ph))


def imu_sample(p: ImuParams, st: ImuState, t_s: float, rate_frd_rad_s: Vec3,
               specific_force_frd_m_s2: Vec3, rotor_speed_rad_s: tuple[float, ...],
               hover_speed_rad_s: float, z: list[float]) -> tuple[ImuSample, ImuState]:
    """One IMU sample at ``t_s`` from the true rates and specific force; ``z``: 12 normals."""
    dt = 1.0 / p.rate_hz
    sg = p.gyro_noise_rad_s_rthz * math.sqrt(p.rate_hz)
    sa = p.accel_noise_m_s2_rthz * math.sqrt(p.rate_hz)
    bg, ba, kg, ka = st.gyro_bias_rad_s, st.accel_bias_m_s2, st.gyro_scale, st.accel_scale
    w, f = rate_frd_rad_s, specific_force_frd_m_s2
    gyro = [kg[i] * w[i] + bg[i] + sg * z[i] for i in range(3)]
    acc = [ka[i] * f[i] + ba[i] + sa * z[3 + i] for i in range(3)]
    phase = st.rotor_phase_rad
    if p.vibration_accel_m_s2 > 0.0 or p.vibration_gyro_rad_s > 0.0:
        phase = tuple((phase[j] + rotor_speed_rad_s[j] * dt) % TWO_PI for j in range(4))
        for j in range(4):
            r = (rotor_speed_rad_s[j] / hover_speed_rad_s) ** 2 * 0.25
            for i in range(3):                  # each axis sees the rotor at its own phase
                s = math.sin(phase[j] + i * 2.0944)
                acc[i] += p.vibration_accel_m_s2 * r * s
                gyro[i] += p.vibration_gyro_rad_s * r * s
    kbg = p.gyro_bias_rw_rad_s2_rthz * math.sqrt(dt)
    kba = p.accel_bias_rw_m_s3_rthz * math.sqrt(dt)
    new = ImuState((bg[0] + kbg * z[6], bg[1] + kbg * z[7], bg[2] + kbg * z[8]),
                   (ba[0] + kba * z[9], ba[1] + kba * z[10], ba[2] + kba * z[11]), kg, ka, phase)
    return ImuSample(t_s, (gyro[0], gyro[1], gyro[2]), (acc[0], acc[1], acc[2])), new


# ---- barometer ----------------------------------------------------------------------------
BARO_NORMALS = 2


def baro_sample(p: BaroParams, drift_pa: float, t_s: float, alt_amsl_m: float,
                z: list[float]) -> tuple[BaroSample, float]:
    """Pressure [Pa] at ``alt_amsl_m`` (ISA) + noise + drift; returns the new drift [Pa]."""
    pa = pressure_from_altitude(alt_amsl_m) + p.offset_pa + drift_pa + p.noise_pa * z[0]
    temp_c = 15.0 - 0.0065 * alt_amsl_m
    return (BaroSample(t_s, pa, temp_c),
            drift_pa + p.drift_rw_pa_rts * math.sqrt(1.0 / p.rate_hz) * z[1])


# ---- magnetometer -------------------------------------------------------------------------
MAG_NORMALS = 3


def earth_field_ned_gauss(p: MagParams) -> Vec3:
    """The earth field in NED [gauss] from declination, inclination (down positive), strength."""
    d, i = math.radians(p.declination_deg), math.radians(p.inclination_deg)
    h = p.strength_gauss * math.cos(i)
    return (h * math.cos(d), h * math.sin(d), p.strength_gauss * math.sin(i))


def mag_sample(p: MagParams, field_ned_gauss: Vec3, t_s: float, R_ned_frd: Mat3,
               z: list[float]) -> MagSample:
    """The earth field seen in the body frame plus white noise."""
    b = rotate_inverse(R_ned_frd, field_ned_gauss)
    n = p.noise_gauss
    return MagSample(t_s, (b[0] + n[0] * z[0], b[1] + n[1] * z[1], b[2] + n[2] * z[2]))


# ---- GPS ----------------------------------------------------------------------------------
class GpsState(NamedTuple):
    pos_err_ned_m: Vec3 = ZERO3
    vel_err_ned_m_s: Vec3 = ZERO3


GPS_NORMALS = 6


def gps_sample(p: GpsParams, st: GpsState, home_lla: Vec3, t_s: float, pos_ned_m: Vec3,
               vel_ned_m_s: Vec3, z: list[float]) -> tuple[GpsFix, GpsState]:
    """One fix taken at ``t_s`` (it is delivered ``latency_s`` later); no fix in an outage."""
    pe, ve = st.pos_err_ned_m, st.vel_err_ned_m_s
    kp = (p.pos_drive_m, p.pos_drive_m, p.pos_drive_m * p.vertical_pos)
    kv = (p.vel_drive_m_s, p.vel_drive_m_s, p.vel_drive_m_s * p.vertical_vel)
    pe = tuple(p.pos_markov * pe[i] + kp[i] * z[i] for i in range(3))
    ve = tuple(p.vel_markov * ve[i] + kv[i] * z[3 + i] for i in range(3))
    new = GpsState(pe, ve)
    if p.in_outage(t_s):
        lat, lon, alt = ned_to_lla(home_lla, pos_ned_m)
        return GpsFix(t_s, lat, lon, alt, ZERO3, 100.0, 100.0, 100.0, 0, 0), new
    lat, lon, alt = ned_to_lla(home_lla, (pos_ned_m[0] + pe[0], pos_ned_m[1] + pe[1],
                                          pos_ned_m[2] + pe[2]))
    vel = (vel_ned_m_s[0] + ve[0], vel_ned_m_s[1] + ve[1], vel_ned_m_s[2] + ve[2])
    return GpsFix(t_s, lat, lon, alt, vel, p.eph_m, p.epv_m, p.speed_accuracy_m_s, 3,
                  p.satellites), new


# ---- motion capture -----------------------------------------------------------------------
MOCAP_NORMALS = 6


def mocap_sample(p: MocapParams, t_s: float, pos_ned_m: Vec3, q_ned_frd: Quat,
                 z: list[float]) -> MocapPose:
    """Pose with white position noise and a small random rotation (NED frame) of the attitude."""
    sp, sa = p.pos_noise_m, p.att_noise_rad
    dq = rotvec_to_quat((sa * z[3], sa * z[4], sa * z[5]))
    return MocapPose(t_s, (pos_ned_m[0] + sp * z[0], pos_ned_m[1] + sp * z[1],
                           pos_ned_m[2] + sp * z[2]), qmul(dq, q_ned_frd))
