"""MAVLink messages fed by the sensor models and the estimator (PX4's mavlink streams of
sensor_combined / sensor_baro / sensor_mag / sensor_gps / estimator_status).

    HIGHRES_IMU, SCALED_IMU, SCALED_PRESSURE    from the latest samples
    GPS_RAW_INT                                 from the latest delivered fix
    ESTIMATOR_STATUS                            test ratios, accuracies and solution flags
    unhealthy(s)                                SYS_STATUS health bits the estimator clears

With ideal sensing (``Snapshot.sensors`` is None) the IMU messages carry the true body rates
and the gravity the attitude implies, the pressure the ISA gives at the true altitude.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as mav

from bridge.topics import Snapshot
from flightcore.estimator.ekf import Innovation
from flightcore.estimator.geo import altitude_from_pressure, pressure_from_altitude
from flightcore.frames import euler_to_dcm

G = 9.80665
NAN3 = (math.nan, math.nan, math.nan)
# HIGHRES_IMU fields_updated bits (MAVLink HIGHRES_IMU_UPDATED_FLAGS)
IMU_BITS = 0x003F          # xacc..zgyro
MAG_BITS = 0x01C0
BARO_BITS = 0x1A00         # abs_pressure, pressure_alt, temperature


def _imu_values(s: Snapshot) -> tuple[tuple[float, float, float], tuple[float, float, float],
                                      tuple[float, float, float], float, float, int]:
    """(accel [m/s^2], gyro [rad/s], mag [gauss], pressure [Pa], temperature [C], bits)."""
    sen = s.sensors
    alt = s.origin.alt_m - s.pos_ned_m[2]
    if sen is None:
        R = euler_to_dcm(*s.euler_rad)
        acc = (R[6] * -G, R[7] * -G, R[8] * -G)
        return acc, s.rate_frd_rad_s, NAN3, pressure_from_altitude(alt), 15.0 - 0.0065 * alt, \
            IMU_BITS | BARO_BITS
    bits = 0
    acc = gyro = mag = NAN3
    pa, temp = math.nan, math.nan
    if sen.imu is not None:
        acc, gyro, bits = sen.imu.accel_frd_m_s2, sen.imu.gyro_frd_rad_s, bits | IMU_BITS
    if sen.mag is not None:
        mag, bits = sen.mag.field_frd_gauss, bits | MAG_BITS
    if sen.baro is not None:
        pa, temp, bits = sen.baro.pressure_pa, sen.baro.temperature_c, bits | BARO_BITS
    return acc, gyro, mag, pa, temp, bits


def highres_imu(s: Snapshot) -> Any:
    acc, gyro, mag, pa, temp, bits = _imu_values(s)
    alt = altitude_from_pressure(pa) if math.isfinite(pa) else math.nan
    return mav.MAVLink_highres_imu_message(int(s.t_s * 1e6), *acc, *gyro, *mag, pa / 100.0,
                                           0.0, alt, temp, bits, 0)


def _i16(x: float) -> int:
    return 0 if not math.isfinite(x) else max(-32767, min(32767, round(x)))


def scaled_imu(s: Snapshot) -> Any:
    acc, gyro, mag, _, temp, _ = _imu_values(s)
    return mav.MAVLink_scaled_imu_message(
        int(s.t_s * 1e3), *(_i16(a / G * 1000.0) for a in acc), *(_i16(w * 1000.0) for w in gyro),
        *(_i16(m * 1000.0) for m in mag), _i16(temp * 100.0))


def scaled_pressure(s: Snapshot) -> Any:
    _, _, _, pa, temp, _ = _imu_values(s)
    return mav.MAVLink_scaled_pressure_message(int(s.t_s * 1e3), pa / 100.0 if math.isfinite(
        pa) else 0.0, 0.0, _i16(temp * 100.0), 0)


def gps_raw(s: Snapshot) -> Any:
    """GPS_RAW_INT of the latest delivered fix (NO_GPS when the suite has none)."""
    fix = s.sensors.gps if s.sensors is not None else None
    if fix is None:
        return mav.MAVLink_gps_raw_int_message(int(s.t_s * 1e6), mav.GPS_FIX_TYPE_NO_GPS, 0, 0,
                                               0, 65535, 65535, 65535, 65535, 0)
    v = fix.vel_ned_m_s
    ground = math.hypot(v[0], v[1])
    cog = round(math.degrees(math.atan2(v[1], v[0])) % 360.0 * 100) % 36000 \
        if ground > 0.2 else 65535
    fix_type = mav.GPS_FIX_TYPE_3D_FIX if fix.fix_type >= 3 else mav.GPS_FIX_TYPE_NO_FIX
    return mav.MAVLink_gps_raw_int_message(
        int(fix.t_s * 1e6), fix_type, round(fix.lat_deg * 1e7), round(fix.lon_deg * 1e7),
        round(fix.alt_m * 1000.0), min(65535, round(fix.eph_m * 100)),
        min(65535, round(fix.epv_m * 100)), min(65534, round(ground * 100)), cog,
        fix.satellites, round(fix.alt_m * 1000.0), round(fix.eph_m * 1000),
        round(fix.epv_m * 1000), round(fix.speed_accuracy_m_s * 1000), 0, 0)


def _ratio(*inn: Innovation, axes: slice = slice(None)) -> float:
    vals = [r for i in inn if i.test_ratio for r in i.test_ratio[axes]]
    return max(vals, default=0.0)


def estimator_status(s: Snapshot) -> Any:
    """ESTIMATOR_STATUS as PX4 fills it from estimator_status (test ratios, accuracies)."""
    F = mav
    if s.sensors is None:
        flags = (F.ESTIMATOR_ATTITUDE | F.ESTIMATOR_VELOCITY_HORIZ | F.ESTIMATOR_VELOCITY_VERT
                 | F.ESTIMATOR_POS_HORIZ_REL | F.ESTIMATOR_POS_HORIZ_ABS | F.ESTIMATOR_POS_VERT_ABS
                 | F.ESTIMATOR_PRED_POS_HORIZ_REL | F.ESTIMATOR_PRED_POS_HORIZ_ABS)
        return F.MAVLink_estimator_status_message(int(s.t_s * 1e6), flags, 0, 0, 0, 0, 0, 0,
                                                  0.0, 0.0)
    st = s.sensors.estimator
    flags = F.ESTIMATOR_ATTITUDE | F.ESTIMATOR_VELOCITY_HORIZ | F.ESTIMATOR_VELOCITY_VERT
    if st.pos_valid:
        flags |= (F.ESTIMATOR_POS_HORIZ_REL | F.ESTIMATOR_POS_HORIZ_ABS
                  | F.ESTIMATOR_PRED_POS_HORIZ_REL | F.ESTIMATOR_PRED_POS_HORIZ_ABS)
    if st.hgt_valid:
        flags |= F.ESTIMATOR_POS_VERT_ABS
    P = st.cov_diag
    vel = _ratio(st.gps_vel)
    pos_h = _ratio(st.gps_pos, st.mocap_pos, axes=slice(0, 2))
    pos_v = _ratio(st.baro_hgt, st.gps_pos, st.mocap_pos, axes=slice(2, 3))
    return F.MAVLink_estimator_status_message(int(st.t_s * 1e6), flags, vel, pos_h, pos_v,
                                              _ratio(st.mag), 0.0, 0.0,
                                              math.sqrt(P[0] + P[1]), math.sqrt(P[2]))


URT_DIAG = (0, 6, 11, 15, 18, 20)          # diagonal of a 6x6 upper-right triangle (21)


def odometry_covariance(s: Snapshot) -> tuple[list[float], list[float]]:
    """ODOMETRY pose and velocity covariances (diagonals) from the filter; NaN-led (unknown)
    with ideal sensing. The velocity variances are the NED ones, the rate variances the gyro
    bias's (rate = gyro - bias)."""
    if s.sensors is None:
        unknown = [math.nan] + [0.0] * 20
        return unknown, list(unknown)
    P = s.sensors.estimator.cov_diag
    pose, vel = [0.0] * 21, [0.0] * 21
    for i, k in enumerate(URT_DIAG):
        pose[k] = P[i] if i < 3 else P[6 + i - 3]
        vel[k] = P[3 + i] if i < 3 else P[9 + i - 3]
    return pose, vel


def unhealthy(s: Snapshot) -> int:
    """SYS_STATUS sensor bits to report unhealthy: GPS without a 3-D fix, XY position control
    while the estimator's horizontal position is invalid (PX4 health_and_arming_checks)."""
    if s.sensors is None:
        return 0
    bits = 0
    gps = s.sensors.gps
    if gps is not None and gps.fix_type < 3:
        bits |= mav.MAV_SYS_STATUS_SENSOR_GPS
    if not s.sensors.estimator.pos_valid:
        bits |= mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    return bits
