"""The estimator on sensor-model data: convergence from a wrong initial state, delayed GPS fused
at its time of validity (EKF2's fusion horizon), GPS loss -> position invalid (EKF2_NOAID_TOUT),
test ratios as EKF2 computes them."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from flightcore.estimator import ekf
from flightcore.estimator.nav import NavState, inject, quat_to_dcm, rotvec_to_quat, strapdown
from flightcore.estimator.params import EstimatorParams
from flightcore.frames import euler_to_quat, quat_to_euler, wrap_pi
from flightcore.params import load_vehicle
from sitl.sensing import Sensing
from sitl.sensors import load_suite

VEHICLE = load_vehicle()
G = VEHICLE.gravity_m_s2


def cruise(t: float, speed: float = 0.0, yaw: float = 0.4) -> tuple[float, ...]:
    """Level flight north at ``speed`` [m/s], 10 m up, heading ``yaw``."""
    return (speed * t, speed, 2.0, 0.0, -10.0, 0.0, 0.0, 0.0, 0.0, 0.0, yaw, 0.0)


def fly(sensing: Sensing, seconds: float, speed: float = 0.0, t0: float = 0.0,
        probe=None) -> tuple[float, ...]:
    n = round(seconds * 1000)
    x = cruise(t0, speed)
    for k in range(n):
        t = t0 + k / 1000
        x = cruise(t, speed)
        sensing.tick(t, x, (500.0,) * 4, (0.0, 0.0, -G))
        if probe is not None and k % 100 == 0:
            probe(t, sensing)
    return x


def errors(sensing: Sensing, x: tuple[float, ...]) -> tuple[float, float, float]:
    nav = sensing.estimator.nav()
    pos = math.dist(nav.pos_ned_m, (x[0], x[2], x[4]))
    vel = math.dist(nav.vel_ned_m_s, (x[1], x[3], x[5]))
    yaw = abs(wrap_pi(quat_to_euler(nav.q_ned_frd)[2] - x[10]))
    return pos, vel, yaw


def test_strapdown_integrates_constant_acceleration_exactly():
    nav = NavState((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    for _ in range(1000):                        # 1 s of 1 m/s^2 north, level
        nav = strapdown(nav, (0.0, 0.0, 0.0), (1.0, 0.0, -G), 1e-3, G)
    assert nav.vel_ned_m_s == pytest.approx((2.0, 0.0, 0.0), abs=1e-9)
    assert nav.pos_ned_m == pytest.approx((1.5, 0.0, 0.0), abs=1e-9)


def test_test_ratio_is_ekf2s_and_gates_reject():
    # EKF2 setEstimatorAidStatusTestRatio: innovation^2 / (gate^2 * innovation variance).
    nav = NavState((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    P = np.eye(15) * 0.04
    res = ekf.fuse(nav, P, (0.3,), ekf.rows(ekf.POS, (0,)), (0.05,), 5.0)
    assert res.report.test_ratio[0] == pytest.approx(0.09 / (25.0 * 0.09))
    assert res.report.fused and res.nav.pos_ned_m[0] == pytest.approx(0.3 * 0.04 / 0.09)
    assert res.P[0, 0] == pytest.approx(0.04 - 0.04 ** 2 / 0.09)
    bad = ekf.fuse(nav, P, (2.0,), ekf.rows(ekf.POS, (0,)), (0.05,), 5.0)
    assert not bad.report.fused and bad.report.test_ratio[0] > 1.0 and bad.nav == nav


def test_yaw_jacobian_matches_finite_difference():
    q = euler_to_quat(0.3, -0.2, 1.0)
    nav = NavState((0.0,) * 3, (0.0,) * 3, q)
    yaw, h = ekf.yaw_row(nav)
    for i in range(3):
        d = [0.0, 0.0, 0.0]
        d[i] = 1e-6
        q2 = inject(nav, (0.0,) * 6 + tuple(d) + (0.0,) * 6).q_ned_frd
        R = quat_to_dcm(q2)
        assert (math.atan2(R[3], R[0]) - yaw) / 1e-6 == pytest.approx(h[6 + i], abs=1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("calibrated", [True, False])
def test_converges_from_a_wrong_initial_state(calibrated):
    # 2-4 m, 0.6 m/s and 0.5 rad of heading wrong. With the IMU's turn-on biases (20 mg, 0.5
    # deg/s) in a steady hover a horizontal accelerometer bias, a tilt and a rotation about the
    # earth field are one unobservable direction: the heading then settles within
    # |b| / g * tan(inclination) ~ 0.1 rad instead of the noise level.
    suite = load_suite("gps")
    if calibrated:
        suite = replace(suite, imu=replace(suite.imu, gyro_turn_on_bias_rad_s=0.0,
                                           accel_turn_on_bias_m_s2=0.0))
    wrong = NavState((2.0, 3.5, -9.0), (0.5, -0.3, 0.2),
                     euler_to_quat(0.05, -0.04, 0.4 + 0.5))
    s = Sensing(suite, VEHICLE, 1000, cruise(0.0), seed=1, nav0=wrong)
    assert errors(s, cruise(0.0))[0] > 2.0
    x = fly(s, 30.0)
    pos, vel, yaw = errors(s, x)
    assert pos < 0.15 and vel < 0.1
    assert yaw < math.radians(3.0 if calibrated else 10.0)
    assert s.status().pos_valid


def test_mocap_converges_to_millimetres():
    s = Sensing(load_suite("mocap"), VEHICLE, 1000, cruise(0.0), seed=2,
                nav0=NavState((0.3, 2.2, -10.1), (0.0,) * 3, euler_to_quat(0.0, 0.0, 0.6)))
    x = fly(s, 5.0, speed=2.0)
    pos, vel, yaw = errors(s, x)
    assert pos < 2e-3 and vel < 0.02 and yaw < math.radians(0.5)


def _delayed_run(delay_s: float | None) -> float:
    """Worst position error over 10-20 s at 5 m/s with 150 ms GPS latency."""
    suite = load_suite("gps")
    if delay_s is not None:
        suite = replace(suite, estimator=(*suite.estimator, ("delay_s", delay_s)))
    s = Sensing(suite, VEHICLE, 1000, cruise(0.0, 5.0), seed=3)
    worst = [0.0]

    def probe(t, sensing):
        if t >= 10.0:
            nav = sensing.estimator.nav()
            worst[0] = max(worst[0], math.dist(nav.pos_ned_m, (5.0 * t, 2.0, -10.0)))

    fly(s, 20.0, speed=5.0, probe=probe)
    return worst[0]


@pytest.mark.slow
def test_delayed_gps_is_fused_at_its_time_of_validity():
    # At 5 m/s a fix 150 ms old is 0.75 m behind: fused where it was measured (the fusion
    # horizon, EKF2's approach) the estimate stays within centimetres; fused as if it were
    # current (no horizon) the filter is pulled back along the track.
    assert load_suite("gps").gps.latency_s == 0.15
    with_horizon = _delayed_run(None)
    without = _delayed_run(0.0)
    assert with_horizon < 0.12
    assert without > 2.0 * with_horizon


@pytest.mark.slow
def test_gps_loss_invalidates_position_after_the_timeout_and_recovers():
    suite = load_suite("gps")
    suite = replace(suite, gps=replace(suite.gps, outages_s=((5.0, 15.0),)))
    s = Sensing(suite, VEHICLE, 1000, cruise(0.0), seed=4)
    seen: dict[float, bool] = {}
    fly(s, 25.0, probe=lambda t, sen: seen.__setitem__(round(t, 1), sen.status().pos_valid))
    assert all(seen[t] for t in seen if t < 9.5)
    assert not any(seen[t] for t in seen if 10.5 <= t < 15.0)   # EKF2_NOAID_TOUT = 5 s
    assert all(seen[t] for t in seen if t >= 16.0)
    st = s.status()
    assert st.gps_pos.fused and max(st.gps_pos.test_ratio) < 1.0
    assert len(st.cov_diag) == 15 and all(v > 0 for v in st.cov_diag)


def test_covariance_grows_without_aiding():
    p = EstimatorParams()
    nav = NavState((0.0,) * 3, (0.0,) * 3, rotvec_to_quat((0.0, 0.0, 0.0)))
    P = ekf.initial_covariance(p)
    for _ in range(100):
        P = ekf.predict_covariance(P, nav, (0.0, 0.0, -G), 0.01, p)
    assert P[0, 0] > p.init_pos_m ** 2 and np.all(np.linalg.eigvalsh(P) > 0)


def test_heading_resets_to_the_magnetometer_when_fusion_keeps_failing():
    # 2 rad of heading error with a 0.1 rad initial sigma: every mag sample fails its gate, so
    # after mag_reset_s the heading is reset to the magnetometer (as EKF2's yaw reset).
    suite = load_suite("gps")
    suite = replace(suite, imu=replace(suite.imu, gyro_turn_on_bias_rad_s=0.0,
                                       accel_turn_on_bias_m_s2=0.0))
    s = Sensing(suite, VEHICLE, 1000, cruise(0.0), seed=5,
                nav0=NavState((0.0, 2.0, -10.0), (0.0,) * 3, euler_to_quat(0.0, 0.0, 0.4 + 2.0)))
    x = fly(s, 5.0)
    st = s.status()
    assert st.yaw_resets >= 1 and st.mag.fused
    assert errors(s, x)[2] < math.radians(3.0)
