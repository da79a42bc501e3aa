"""Telemetry streams: message builders from a vehicle ``Snapshot`` and per-link rate tables.

Rates are PX4 SITL's defaults (mavlink_main.cpp): the GCS link runs the "normal" set, the API
link the "onboard" set. SET_MESSAGE_INTERVAL changes a rate per link; REQUEST_MESSAGE sends a
message once.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from enum import Enum
from typing import Any

from pymavlink.dialects.v20 import common as mav

from bridge import sensor_streams
from bridge.failsafe import BatteryWarning
from bridge.geo import to_geo
from bridge.modes import FlightMode
from bridge.telemetry import MORE_BUILDERS
from bridge.topics import Snapshot

# MAV_SYS_STATUS_SENSOR bits
GYRO, ACCEL, MAG, BARO, GPS = 0x1, 0x2, 0x4, 0x8, 0x20
RATE_CTRL, ATT_STAB, YAW_POS, Z_CTRL, XY_CTRL, MOTORS = 0x400, 0x800, 0x1000, 0x2000, 0x4000, \
    0x8000
AHRS, PREARM, GEOFENCE = 0x200000, 0x10000000, 0x100000
SENSORS = GYRO | ACCEL | MAG | BARO | GPS | RATE_CTRL | ATT_STAB | YAW_POS | Z_CTRL | XY_CTRL \
    | MOTORS | AHRS | PREARM

# MAV_PROTOCOL_CAPABILITY as PX4's Mavlink::send_autopilot_capabilities, but FTP and
# SET_ACTUATOR_TARGET (not served here), plus what this vehicle does and says it does:
# PARAM_ENCODE_BYTEWISE and SET_POSITION_TARGET_GLOBAL_INT
CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255      # 1.15.0 official

BATTERY = mav.MAV_SYS_STATUS_SENSOR_BATTERY
UINT16_MAX, INT16_MAX = 65535, 32767


TIME_EPS_S = 1e-6          # stream times closer than this to "now" are due


class LinkKind(Enum):
    GCS = "gcs"           # PX4 "normal" mode
    API = "api"           # PX4 "onboard" mode


# msgid -> rate [Hz] on (GCS "normal", API "onboard") links: PX4's
# Mavlink::configure_streams_to_default (mavlink_main.cpp) for the streams built here; 0 = only
# on request. HEARTBEAT (1 Hz) and MISSION_CURRENT (1 Hz, mavlink_mission) are always sent;
# GPS_RAW_INT "unlimited" on onboard is the GPS rate (10 Hz); ODOMETRY is onboard-only.
M = mav
DEFAULT_RATES: dict[int, tuple[float, float]] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: (1.0, 1.0),
    M.MAVLINK_MSG_ID_SYS_STATUS: (1.0, 5.0),
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: (1.0, 5.0),
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: (1.0, 30.0),
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: (5.0, 50.0),
    M.MAVLINK_MSG_ID_ATTITUDE: (15.0, 100.0),
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: (0.0, 50.0),
    M.MAVLINK_MSG_ID_HOME_POSITION: (0.5, 0.5),
    M.MAVLINK_MSG_ID_GPS_RAW_INT: (1.0, 10.0),
    M.MAVLINK_MSG_ID_BATTERY_STATUS: (0.5, 0.5),
    M.MAVLINK_MSG_ID_ALTITUDE: (1.0, 10.0),
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: (1.5, 10.0),
    M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: (1.0, 10.0),
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: (2.0, 10.0),
    M.MAVLINK_MSG_ID_MISSION_CURRENT: (1.0, 1.0),
    M.MAVLINK_MSG_ID_ODOMETRY: (0.0, 30.0),
    M.MAVLINK_MSG_ID_HIGHRES_IMU: (0.0, 50.0),
    M.MAVLINK_MSG_ID_SCALED_IMU: (0.0, 0.0),        # on request (PX4 streams it on USB only)
    M.MAVLINK_MSG_ID_SCALED_PRESSURE: (0.0, 0.0),
    M.MAVLINK_MSG_ID_VFR_HUD: (4.0, 10.0),
    M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: (1.0, 10.0),
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: (0.5, 1.0),
    M.MAVLINK_MSG_ID_VIBRATION: (0.1, 0.5),
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: (1.0, 10.0),
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: (0.1, 1.0),
    M.MAVLINK_MSG_ID_SYSTEM_TIME: (0.0, 1.0),
    M.MAVLINK_MSG_ID_WIND_COV: (0.5, 10.0),
}


def _system_status(s: Snapshot) -> int:
    """MAV_STATE as PX4's HEARTBEAT stream sets it: ACTIVE armed, CRITICAL armed in a failsafe,
    FLIGHT_TERMINATION after termination, STANDBY disarmed (UNINIT while initialising)."""
    if s.mode is FlightMode.TERMINATION:
        return mav.MAV_STATE_FLIGHT_TERMINATION
    if not s.armed:
        return mav.MAV_STATE_STANDBY if s.ready else mav.MAV_STATE_UNINIT
    return mav.MAV_STATE_CRITICAL if s.failsafe else mav.MAV_STATE_ACTIVE


def _heartbeat(s: Snapshot) -> Any:
    """HEARTBEAT as PX4's HEARTBEAT stream: base_mode from the control mode
    (mode_util::getVehicleControlMode), MAV_STATE from ``_system_status``."""
    return mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4,
        s.mode.base_mode(s.armed, s.attitude_controlled), s.mode.custom_mode,
        _system_status(s), 3)


def _sys_status(s: Snapshot) -> Any:
    b = s.battery
    volts_mv = sum(v for v in b.voltages_mv if v != 65535) if b is not None else UINT16_MAX
    current = b.current_ca if b is not None else -1
    remaining = b.battery_remaining_pct if b is not None else -1
    # Until the first controller design is done the vehicle reports itself uncalibrated (no
    # gyro/accel/mag/GPS health, no home), so clients waiting for health wait for it. A
    # critical battery fails the arming checks (PX4 BatteryChecks), a breach the geofence.
    present = SENSORS | BATTERY | (GEOFENCE if s.fence_enabled else 0)
    health = (present if s.ready else present & ~(PREARM | GYRO | ACCEL | MAG | GPS))
    if s.battery_warning >= BatteryWarning.CRITICAL:
        health &= ~PREARM
    if s.fence_breached:
        health &= ~GEOFENCE
    if s.motor_failed:                                # PX4 health_component motors_escs
        health &= ~MOTORS
    health &= ~sensor_streams.unhealthy(s)            # no GPS fix / position invalid
    return mav.MAVLink_sys_status_message(present, present, health, 250, volts_mv, current,
                                          remaining, 0, 0, 0, 0, 0, 0)


def _ext_sys_state(s: Snapshot) -> Any:
    return mav.MAVLink_extended_sys_state_message(0, int(s.landed))


def _boot_ms(s: Snapshot) -> int:
    return int(s.t_s * 1000.0 + 0.5) & 0xFFFFFFFF


def _local_position(s: Snapshot) -> Any:
    p, v = s.pos_ned_m, s.vel_ned_m_s
    return mav.MAVLink_local_position_ned_message(_boot_ms(s), *p, *v)


def _heading_cdeg(yaw: float) -> int:
    return round(math.degrees(yaw) % 360.0 * 100.0) % 36000


def _global_position(s: Snapshot) -> Any:
    g = to_geo(s.origin, s.pos_ned_m)
    home_alt = s.origin.alt_m - s.home_ned_m[2]
    v = s.vel_ned_m_s
    return mav.MAVLink_global_position_int_message(
        _boot_ms(s), round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), round(g.alt_m * 1000.0),
        round((g.alt_m - home_alt) * 1000.0), _clamp16(v[0] * 100), _clamp16(v[1] * 100),
        _clamp16(v[2] * 100), _heading_cdeg(s.euler_rad[2]))


def _clamp16(x: float) -> int:
    return max(-32768, min(32767, round(x)))


def _attitude(s: Snapshot) -> Any:
    return mav.MAVLink_attitude_message(_boot_ms(s), *s.euler_rad, *s.rate_frd_rad_s)


def _attitude_quaternion(s: Snapshot) -> Any:
    return mav.MAVLink_attitude_quaternion_message(_boot_ms(s), *s.q_ned_frd, *s.rate_frd_rad_s,
                                                   [0.0, 0.0, 0.0, 0.0])


def _home_position(s: Snapshot) -> Any:
    g = to_geo(s.origin, s.home_ned_m)
    return mav.MAVLink_home_position_message(
        round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), round(g.alt_m * 1000.0),
        *s.home_ned_m, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(s.t_s * 1e6))


def _gps_raw(s: Snapshot) -> Any:
    if s.sensors is not None:                          # the GPS model's latest fix
        return sensor_streams.gps_raw(s)
    g = to_geo(s.origin, s.pos_ned_m)
    v = s.vel_ned_m_s
    ground = math.hypot(v[0], v[1])
    cog = _heading_cdeg(math.atan2(v[1], v[0])) if ground > 0.2 else 65535
    return mav.MAVLink_gps_raw_int_message(
        int(s.t_s * 1e6), 3, round(g.lat_deg * 1e7), round(g.lon_deg * 1e7),
        round(g.alt_m * 1000.0), 90, 130, min(65534, round(ground * 100)), cog, 12,
        round(g.alt_m * 1000.0), 500, 800, 100, 0, 0)


def _battery(s: Snapshot) -> Any:
    """BATTERY_STATUS of the simulated pack (sitl.battery.report), charge state from PX4's
    battery warning (MAV_BATTERY_CHARGE_STATE = warning + 1)."""
    b = s.battery
    if b is None:
        return mav.MAVLink_battery_status_message(
            0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, INT16_MAX,
            [UINT16_MAX] * 10, -1, -1, -1, -1, 0, mav.MAV_BATTERY_CHARGE_STATE_UNDEFINED,
            [0, 0, 0, 0], 0, 0)
    return mav.MAVLink_battery_status_message(
        0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, INT16_MAX,
        list(b.voltages_mv), b.current_ca, b.current_consumed_mah, b.energy_consumed_hj,
        b.battery_remaining_pct, b.time_remaining_s,
        mav.MAV_BATTERY_CHARGE_STATE_OK + int(s.battery_warning), [0, 0, 0, 0], 0, 0)


def _altitude(s: Snapshot) -> Any:
    g = to_geo(s.origin, s.pos_ned_m)
    home_alt = s.origin.alt_m - s.home_ned_m[2]
    local = -s.pos_ned_m[2]
    return mav.MAVLink_altitude_message(int(s.t_s * 1e6), g.alt_m, g.alt_m, local,
                                        g.alt_m - home_alt, math.nan, max(0.0, local))


def _position_target(s: Snapshot) -> Any:
    t = s.target
    boot_ms = int(s.target_t_s * 1000.0 + 0.5) & 0xFFFFFFFF       # when the target applied
    if t is None:
        return mav.MAVLink_position_target_local_ned_message(boot_ms, 1, 0x0DFF, *(
            [0.0] * 11))
    mask = 0
    p = t.pos_ned_m or (0.0, 0.0, 0.0)
    v = t.vel_ned_m_s or (0.0, 0.0, 0.0)
    a = t.acc_ned_m_s2 or (0.0, 0.0, 0.0)
    if t.pos_ned_m is None:
        mask |= 7
    if t.vel_ned_m_s is None:
        mask |= 56
    if t.acc_ned_m_s2 is None:
        mask |= 448
    if t.yaw_rad is None:
        mask |= 1024
    if t.yaw_rate_rad_s is None:
        mask |= 2048
    return mav.MAVLink_position_target_local_ned_message(
        boot_ms, 1, mask, *p, *v, *a, t.yaw_rad or 0.0, t.yaw_rate_rad_s or 0.0)


def _attitude_target(s: Snapshot) -> Any:
    a = s.att_target
    q = a.q_ned_frd or (1.0, 0.0, 0.0, 0.0)
    mask = 128 if a.q_ned_frd is None else 0
    return mav.MAVLink_attitude_target_message(_boot_ms(s), mask, list(q), *a.rate_frd_rad_s,
                                               s.thrust_norm)


def _mission_current(s: Snapshot) -> Any:
    from bridge.mission import STATE_ACTIVE, STATE_COMPLETE, STATE_NO_MISSION, STATE_NOT_STARTED
    from bridge.modes import FlightMode
    if not s.mission_count:
        state = STATE_NO_MISSION
    elif s.mission_done:
        state = STATE_COMPLETE
    else:
        state = STATE_ACTIVE if s.mode is FlightMode.MISSION else STATE_NOT_STARTED
    return mav.MAVLink_mission_current_message(s.mission_seq, s.mission_count, state, 0)


def _autopilot_version(s: Snapshot) -> Any:
    uid = 0x464C43_0000_0000 | s.sysid
    return mav.MAVLink_autopilot_version_message(
        CAPABILITIES, FLIGHT_SW_VERSION, FLIGHT_SW_VERSION, 0, 0, [0] * 8, [0] * 8, [0] * 8,
        0x26AC, 0x0011, uid, [0] * 18)


def _odometry(s: Snapshot) -> Any:
    """Pose in LOCAL_NED, velocity in BODY_FRD (MAVLink convention for child_frame_id)."""
    from flightcore.frames import euler_to_dcm
    R = euler_to_dcm(*s.euler_rad)
    v = s.vel_ned_m_s
    vb = (R[0] * v[0] + R[3] * v[1] + R[6] * v[2], R[1] * v[0] + R[4] * v[1] + R[7] * v[2],
          R[2] * v[0] + R[5] * v[1] + R[8] * v[2])
    pose_cov, vel_cov = sensor_streams.odometry_covariance(s)
    return mav.MAVLink_odometry_message(int(s.t_s * 1e6 + 0.5), 1, 12, *s.pos_ned_m,
                                        list(s.q_ned_frd), *vb, *s.rate_frd_rad_s, pose_cov,
                                        vel_cov, 0, 6, 100)


BUILDERS: dict[int, Callable[[Snapshot], Any]] = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: _heartbeat,
    mav.MAVLINK_MSG_ID_SYS_STATUS: _sys_status,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _ext_sys_state,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _local_position,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _global_position,
    mav.MAVLINK_MSG_ID_ATTITUDE: _attitude,
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _attitude_quaternion,
    mav.MAVLINK_MSG_ID_HOME_POSITION: _home_position,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: _gps_raw,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: _battery,
    mav.MAVLINK_MSG_ID_ALTITUDE: _altitude,
    mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: _position_target,
    mav.MAVLINK_MSG_ID_ATTITUDE_TARGET: _attitude_target,
    mav.MAVLINK_MSG_ID_MISSION_CURRENT: _mission_current,
    mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: _autopilot_version,
    mav.MAVLINK_MSG_ID_ODOMETRY: _odometry,
    mav.MAVLINK_MSG_ID_HIGHRES_IMU: sensor_streams.highres_imu,
    mav.MAVLINK_MSG_ID_SCALED_IMU: sensor_streams.scaled_imu,
    mav.MAVLINK_MSG_ID_SCALED_PRESSURE: sensor_streams.scaled_pressure,
    mav.MAVLINK_MSG_ID_ESTIMATOR_STATUS: sensor_streams.estimator_status,
    **MORE_BUILDERS,
}


class StreamTable:
    """When each stream of one link is next due, in vehicle time [s]."""

    def __init__(self, kind: LinkKind) -> None:
        col = 0 if kind is LinkKind.GCS else 1
        self.default = {mid: rates[col] for mid, rates in DEFAULT_RATES.items()}
        self.period: dict[int, float] = {m: 1.0 / hz for m, hz in self.default.items() if hz > 0}
        self.next_t: dict[int, float] = dict.fromkeys(self.period, 0.0)
        self._next_min = 0.0 if self.next_t else math.inf    # min(next_t.values())

    def set_interval(self, msgid: int, interval_us: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, else the interval."""
        self._set_interval(msgid, interval_us)
        self._next_min = min(self.next_t.values(), default=math.inf)

    def _set_interval(self, msgid: int, interval_us: float) -> None:
        if interval_us < 0:
            self.period.pop(msgid, None)
            self.next_t.pop(msgid, None)
            return
        if interval_us == 0:
            hz = self.default.get(msgid, 0.0)
            if hz <= 0:
                self.period.pop(msgid, None)
                self.next_t.pop(msgid, None)
                return
            period = 1.0 / hz
        else:
            period = max(interval_us * 1e-6, 0.001)
        self.period[msgid] = period
        self.next_t.setdefault(msgid, 0.0)

    def due(self, t_s: float) -> list[int]:
        """Message ids due at ``t_s`` (advancing their next times without drift)."""
        t_s += TIME_EPS_S                 # 3.202 vs 3.2020000000000004 is due, not a spin
        if t_s < self._next_min:          # the I/O thread asks far more often than anything
            return []                     # is due (every vehicle of a host, every round)
        out = []
        for mid, nt in self.next_t.items():
            if t_s >= nt:
                out.append(mid)
                period = self.period[mid]
                nt += period
                if nt <= t_s:
                    nt = t_s + period
                self.next_t[mid] = nt
        self._next_min = min(self.next_t.values(), default=math.inf)
        return out

    def interval_msg(self, msgid: int) -> Any:
        """MESSAGE_INTERVAL for ``msgid``: its interval [us], 0 when not streamed."""
        period = self.period.get(msgid)
        us = round(period * 1e6) if period is not None else 0
        return mav.MAVLink_message_interval_message(msgid, us)

    def next_due(self) -> float:
        return self._next_min
