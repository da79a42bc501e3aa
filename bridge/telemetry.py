"""More PX4 telemetry builders (sensors, HUD, navigation, outputs): ``Snapshot`` -> message.

Each follows the PX4 stream of the same name (src/modules/mavlink/streams/*.hpp) in what it
fills. The sensor messages (HIGHRES_IMU, SCALED_IMU, SCALED_PRESSURE, ESTIMATOR_STATUS) are
``bridge.sensor_streams``, fed by the simulator's sensor telemetry.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mav

from bridge.geo import to_geo
from bridge.topics import Snapshot

PWM_DISARMED_US = 900             # PX4 PWM_MAIN_DIS default
PWM_MIN_US, PWM_MAX_US = 1000, 2000

def _usec(s: Snapshot) -> int:
    return int(s.t_s * 1e6 + 0.5)


def _boot_ms(s: Snapshot) -> int:
    return int(s.t_s * 1000.0 + 0.5) & 0xFFFFFFFF


def vibration(s: Snapshot) -> Any:
    """VIBRATION: the sensor models have no vibration: levels and clipping counts 0."""
    return mav.MAVLink_vibration_message(_usec(s), 0.0, 0.0, 0.0, 0, 0, 0)


def vfr_hud(s: Snapshot) -> Any:
    """VFR_HUD: no airspeed sensor, so airspeed = ground speed (PX4 without airspeed sensor
    sends the ground-speed estimate)."""
    v = s.vel_ned_m_s
    ground = math.hypot(v[0], v[1])
    heading = round(math.degrees(s.euler_rad[2]) % 360.0) % 360
    alt = s.origin.alt_m - s.pos_ned_m[2]
    throttle = round(100.0 * s.thrust_norm) if s.armed else 0
    return mav.MAVLink_vfr_hud_message(ground, ground, heading, throttle, alt, -v[2])


def nav_controller_output(s: Snapshot) -> Any:
    """Desired roll/pitch of the attitude setpoint, bearing and distance to the position
    setpoint, altitude error (PX4: from vehicle_attitude_setpoint / position_controller)."""
    from flightcore.frames import quat_to_euler
    q = s.att_target.q_ned_frd
    roll, pitch, _ = quat_to_euler(q) if q is not None else (0.0, 0.0, 0.0)
    t = s.target
    dist = 0.0
    bearing = 0
    alt_err = 0.0
    if t is not None and t.pos_ned_m is not None:
        dn, de = t.pos_ned_m[0] - s.pos_ned_m[0], t.pos_ned_m[1] - s.pos_ned_m[1]
        dist = math.hypot(dn, de)
        bearing = round(math.degrees(math.atan2(de, dn))) % 360
        alt_err = s.pos_ned_m[2] - t.pos_ned_m[2]
    return mav.MAVLink_nav_controller_output_message(
        math.degrees(roll), math.degrees(pitch), bearing, bearing, min(65535, round(dist)),
        alt_err, 0.0, 0.0)


def system_time(s: Snapshot) -> Any:
    return mav.MAVLink_system_time_message(int(time.time() * 1e6), _boot_ms(s))


def _pwm(s: Snapshot) -> list[int]:
    if not s.armed:
        return [PWM_DISARMED_US] * 4
    top = max(s.rotor_max_rad_s, 1e-9)
    return [round(PWM_MIN_US + (PWM_MAX_US - PWM_MIN_US) * min(1.0, max(0.0, w / top)))
            for w in s.rotor_rad_s]


def servo_output_raw(s: Snapshot) -> Any:
    pwm = _pwm(s)
    return mav.MAVLink_servo_output_raw_message(_usec(s) & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0,
                                                0, 0, 0, 0, 0, 0, 0, 0)


def actuator_output_status(s: Snapshot) -> Any:
    pwm = _pwm(s)
    return mav.MAVLink_actuator_output_status_message(_usec(s), 0b1111,
                                                      [float(p) for p in pwm] + [0.0] * 28)


def gps_global_origin(s: Snapshot) -> Any:
    o = s.origin
    return mav.MAVLink_gps_global_origin_message(round(o.lat_deg * 1e7), round(o.lon_deg * 1e7),
                                                 round(o.alt_m * 1000.0), _usec(s))


def position_target_global_int(s: Snapshot) -> Any:
    t = s.target
    boot_ms = int(s.target_t_s * 1000.0 + 0.5) & 0xFFFFFFFF
    if t is None or t.pos_ned_m is None:
        return mav.MAVLink_position_target_global_int_message(
            boot_ms, mav.MAV_FRAME_GLOBAL_INT, 0x0DFF, 0, 0, 0.0, *([0.0] * 8))
    g = to_geo(s.origin, t.pos_ned_m)
    v = t.vel_ned_m_s or (0.0, 0.0, 0.0)
    a = t.acc_ned_m_s2 or (0.0, 0.0, 0.0)
    mask = (0 if t.vel_ned_m_s is not None else 56) | (0 if t.acc_ned_m_s2 is not None
                                                       else 448) \
        | (0 if t.yaw_rad is not None else 1024) | (0 if t.yaw_rate_rad_s is not None else 2048)
    return mav.MAVLink_position_target_global_int_message(
        boot_ms, mav.MAV_FRAME_GLOBAL_INT, mask, round(g.lat_deg * 1e7), round(g.lon_deg * 1e7),
        g.alt_m, *v, *a, t.yaw_rad or 0.0, t.yaw_rate_rad_s or 0.0)


def wind_cov(s: Snapshot) -> Any:
    """WIND_COV: the simulated air is still."""
    alt = s.origin.alt_m - s.pos_ned_m[2]
    return mav.MAVLink_wind_cov_message(_usec(s), 0.0, 0.0, 0.0, 0.0, 0.0, alt, 0.0, 0.0)


def flight_information(s: Snapshot) -> Any:
    return mav.MAVLink_flight_information_message(_boot_ms(s), 0, 0, 0)


def _i16(x: float) -> int:
    return max(-32768, min(32767, round(x)))


MORE_BUILDERS: dict[int, Callable[[Snapshot], Any]] = {
    mav.MAVLINK_MSG_ID_VIBRATION: vibration,
    mav.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    mav.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: nav_controller_output,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: servo_output_raw,
    mav.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: actuator_output_status,
    mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: gps_global_origin,
    mav.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: position_target_global_int,
    mav.MAVLINK_MSG_ID_WIND_COV: wind_cov,
    mav.MAVLINK_MSG_ID_FLIGHT_INFORMATION: flight_information,
}
