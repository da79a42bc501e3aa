"""Estimator tuning: noise densities and gates, a frozen dataclass (built from the sensor specs).

Defaults follow PX4 EKF2's parameter defaults where they exist (src/modules/ekf2/params_*.yaml):
innovation gates EKF2_GPS_P_GATE = EKF2_GPS_V_GATE = EKF2_BARO_GATE = EKF2_EVP_GATE = 5 SD,
EKF2_HDG_GATE = 2.6 SD, EKF2_MAG_GATE = 3 SD, dead-reckoning limit EKF2_NOAID_TOUT = 5 s,
output predictor time constants EKF2_TAU_VEL = EKF2_TAU_POS = 0.25 s.
"""

from __future__ import annotations

from dataclasses import dataclass

from flightcore.frames import Vec3


@dataclass(frozen=True, slots=True)
class EstimatorParams:
    """Process and measurement noise, gates and timing of the error-state filter.

    Densities are one-sided white-noise densities (discrete sigma = density * sqrt(rate)).
    """

    gyro_noise_rad_s_rthz: float = 3.4e-4
    accel_noise_m_s2_rthz: float = 4.0e-3
    gyro_bias_rw_rad_s2_rthz: float = 4.0e-5
    accel_bias_rw_m_s3_rthz: float = 6.0e-3
    gravity_m_s2: float = 9.81
    filter_hz: float = 100.0                 # covariance prediction rate
    delay_s: float = 0.0                     # fusion horizon behind the newest IMU sample
    # measurement noise (1 sigma)
    gps_pos_noise_m: float = 0.5             # horizontal; vertical uses gps_hgt_noise_m
    gps_hgt_noise_m: float = 0.75
    gps_vel_noise_m_s: float = 0.3
    baro_noise_m: float = 0.1
    heading_noise_rad: float = 0.05
    # 3-axis magnetometer fusion (EKF2 MAG_TYPE 3-axis) when the earth field is known; else the
    # tilt-compensated heading alone. EKF2_MAG_NOISE 0.05 gauss, EKF2_MAG_GATE 3 SD.
    mag_field_ned_gauss: Vec3 | None = None
    mag_noise_gauss: float = 0.05
    mag_reset_s: float = 1.0                 # heading reset after this long of rejected mag
    mocap_pos_noise_m: float = 1e-3
    mocap_att_noise_rad: float = 2e-3
    mag_declination_rad: float = 0.0
    origin_lla: Vec3 = (47.397742, 8.545594, 488.0)     # PX4 SITL default home
    # gates [SD] (EKF2 defaults)
    gps_pos_gate: float = 5.0
    gps_vel_gate: float = 5.0
    baro_gate: float = 5.0
    heading_gate: float = 2.6
    mag_gate: float = 3.0
    mocap_gate: float = 5.0
    noaid_timeout_s: float = 5.0
    # After this long without a fused position (each one rejected by its gate), reset the
    # position to the measurement: EKF2 gps_control.cpp (reset_timeout_max, 7 s) and
    # ev_pos_control.cpp updateEvPosFusion (no_aid_timeout_max, 1 s).
    gps_reset_timeout_s: float = 7.0
    mocap_reset_timeout_s: float = 1.0
    tau_vel_s: float = 0.25
    tau_pos_s: float = 0.25
    # initial 1-sigma uncertainty
    init_pos_m: float = 0.5
    init_vel_m_s: float = 0.5
    init_att_rad: float = 0.1
    init_gyro_bias_rad_s: float = 0.01
    init_accel_bias_m_s2: float = 0.2
