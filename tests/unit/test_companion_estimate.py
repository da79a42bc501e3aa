"""Estimate intake, forward prediction, PX4's normalised thrust and the companion's pilot."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mav

from bridge.companion import estimate as est
from bridge.companion import thrust
from bridge.companion.inner import lead_for
from bridge.companion.pilot import Pilot
from flightcore.config import load_controller
from flightcore.frames import euler_to_quat
from flightcore.params import load_vehicle
from flightcore.stages import PositionTarget

MODEL = load_vehicle()


def _state(pos=(0.0, 0.0, -2.0), vel=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0),
           rates=(0.0, 0.0, 0.0), t_s=10.0) -> est.IntakeState:
    s = est.intake(est.IntakeState(), est.PosPart(t_s, 0.0, pos, vel))
    return est.intake(s, est.AttPart(t_s, 0.0, q, rates))


def test_intake_keeps_the_newest_and_derives_acceleration() -> None:
    s = est.intake(est.IntakeState(), est.PosPart(1.00, 0.0, (0, 0, 0), (1.0, 0.0, 0.0)))
    s = est.intake(s, est.PosPart(1.01, 0.0, (0.01, 0, 0), (1.02, 0.0, -0.03)))
    assert s.acc_ned_m_s2 == pytest.approx((2.0, 0.0, -3.0))
    old = est.intake(s, est.PosPart(1.005, 0.0, (9, 9, 9), (9, 9, 9)))     # out of order
    assert old is s
    assert not s.ready and s.newest_rx_s() == -math.inf


def test_prediction_is_constant_acceleration_and_attitude_follows_rates() -> None:
    s = _state(vel=(2.0, 0.0, -1.0), rates=(0.0, 0.0, 1.0))
    e = est.predict(s, 10.1, (1.0, 0.0, 0.0))
    assert e.pos_ned_m == pytest.approx((0.2 + 0.5 * 0.01, 0.0, -2.1))
    assert e.vel_ned_m_s == pytest.approx((2.1, 0.0, -1.0))
    assert e.euler_rad[2] == pytest.approx(0.1, abs=1e-9)
    # never backwards, never beyond MAX_PREDICT_S
    assert est.predict(s, 9.0, (0, 0, 0)).pos_ned_m == pytest.approx((0.0, 0.0, -2.0))
    far = est.predict(s, 20.0, (0, 0, 0)).pos_ned_m[0]
    assert far == pytest.approx(2.0 * est.MAX_PREDICT_S)
    with pytest.raises(ValueError):
        est.predict(est.IntakeState(), 1.0, (0, 0, 0))


def test_specific_force_from_velocities_without_an_imu() -> None:
    s = _state()
    e = est.predict(s._replace(acc_ned_m_s2=(0.0, 0.0, 0.0)), 10.0, (0, 0, 0))
    assert e.specific_force_frd_m_s2 == pytest.approx((0.0, 0.0, -est.GRAVITY_M_S2))


def test_imu_gives_the_acceleration_when_fresh_and_consistent() -> None:
    s = _state()._replace(acc_ned_m_s2=(1.0, 0.0, 0.0))
    s = est.intake(s, est.ImuPart(10.0, 0.0, (1.0, 0.0, -est.GRAVITY_M_S2)))
    assert est.imu_fresh(s) and est.measured_acc_ned(s) == pytest.approx((1.0, 0.0, 0.0))


def test_an_imu_reporting_gravity_only_is_not_trusted() -> None:
    s = _state()._replace(acc_ned_m_s2=(4.0, 0.0, 0.0))          # accelerating north
    for i in range(5):
        s = est.intake(s, est.ImuPart(10.0 + 0.01 * i, 0.0, (0.0, 0.0, -est.GRAVITY_M_S2)))
    assert not est.imu_fresh(s)
    assert est.measured_acc_ned(s) == (4.0, 0.0, 0.0)             # the velocity derivative


def test_decoders_read_pymavlink_messages_and_refuse_bad_values() -> None:
    q = euler_to_quat(0.0, 0.0, math.pi / 2)       # facing east: body x = NED east
    odo = mav.MAVLink_odometry_message(2_500_000, 1, 12, 1.0, 2.0, -3.0, list(q), 1.0, 0.0,
                                       0.0, 0.0, 0.0, 0.2, [math.nan] + [0.0] * 20,
                                       [math.nan] + [0.0] * 20, 0, 6, 100)
    pos, att = est.decode_odometry(odo, 5.0)
    assert pos.t_s == 2.5 and pos.pos_ned_m == (1.0, 2.0, -3.0)
    assert pos.vel_ned_m_s == pytest.approx((0.0, 1.0, 0.0), abs=1e-6)   # body FRD -> NED
    assert att.rate_frd_rad_s == pytest.approx((0.0, 0.0, 0.2))
    assert est.decode(odo, 5.0) == (pos, att)
    lpn = mav.MAVLink_local_position_ned_message(1234, 1, 2, 3, 4, 5, math.nan)
    assert est.decode_local_position(lpn, 0.0) is None and est.decode(lpn, 0.0) == ()
    assert est.decode(mav.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3), 0.0) == ()
    aq = mav.MAVLink_attitude_quaternion_message(1000, 2.0, 0.0, 0.0, 0.0, 0, 0, 0)
    assert est.decode_attitude_quaternion(aq, 0.0) is None          # not a unit quaternion


def test_normalised_thrust_follows_px4_position_control() -> None:
    # PositionControl::_accelerationControl: thrust = |f| * MPC_THR_HOVER / g
    scale = thrust.from_param(0.5, MODEL)
    assert scale is not None and scale.source is thrust.HoverSource.PARAM
    weight = MODEL.mass_kg * MODEL.gravity_m_s2
    assert scale.normalise(weight) == pytest.approx(0.5)
    assert scale.normalise(3 * weight) == 1.0 and scale.normalise(-1.0) == 0.0
    assert thrust.from_param(math.nan, MODEL) is None and thrust.from_param(1.5, MODEL) is None
    model = thrust.from_model(MODEL)
    assert model.full_thrust_n == pytest.approx(MODEL.max_thrust_n)
    w = thrust.rotor_speeds_for(weight, MODEL)
    assert 4 * MODEL.thrust_coeff_n_s2 * w[0] ** 2 == pytest.approx(weight)


def _pilot(hover: float | None = None) -> Pilot:
    scale = thrust.from_model(MODEL) if hover is None else thrust.from_param(hover, MODEL)
    assert scale is not None
    return Pilot(load_controller("default"), MODEL, scale, 50.0)


def test_pilot_hovers_at_the_hover_thrust_level() -> None:
    p = _pilot(0.4)
    s = _state()._replace(acc_ned_m_s2=(0.0, 0.0, 0.0))
    out = p.step(PositionTarget((0.0, 0.0, -2.0), (0, 0, 0), (0, 0, 0), yaw_rad=0.0), s, 10.0)
    assert out.cmd.thrust == pytest.approx(0.4, rel=1e-3)
    assert out.cmd.q_ned_frd == pytest.approx((1.0, 0.0, 0.0, 0.0), abs=1e-6)
    assert out.cmd.type_mask == 0 and out.pos_error_m == pytest.approx(0.0)


def test_pilot_tilts_toward_a_north_acceleration_with_rate_feed_forward() -> None:
    p = _pilot()
    s = _state()._replace(acc_ned_m_s2=(0.0, 0.0, 0.0))
    tgt = PositionTarget((0.0, 0.0, -2.0), (0, 0, 0), (2.0, 0.0, 0.0), (1.0, 0.0, 0.0), 0.0)
    out = p.step(tgt, s, 10.0)
    _roll, pitch, _ = est.quat_to_euler(out.cmd.q_ned_frd)
    assert out.cmd.rate_frd_rad_s[1] < 0.0                  # jerk north: pitching down further
    # nose down, and sent ahead by the pitch rate for half a period plus 1 / P (held target)
    lead = lead_for(p.inner, 1.0 / 50.0)[1]
    assert lead == pytest.approx(0.01 + 50.0 / 1000.0)      # default cascade: P = kp/kd = 20
    assert pitch == pytest.approx(-math.atan2(2.0, MODEL.gravity_m_s2)
                                  + out.cmd.rate_frd_rad_s[1] * lead, abs=1e-4)
    assert p.acc_cmd_ned_m_s2[0] == pytest.approx(2.0, abs=1e-3)


def test_pilot_predicts_over_the_latency() -> None:
    p = _pilot()
    s = _state(vel=(5.0, 0.0, 0.0))._replace(acc_ned_m_s2=(0.0, 0.0, 0.0))
    out = p.step(PositionTarget((0.1, 0.0, -2.0), (5.0, 0, 0), (0, 0, 0), yaw_rad=0.0), s, 10.02)
    assert out.estimate.pos_ned_m[0] == pytest.approx(0.1)
    assert out.horizon_s == pytest.approx(0.02)
    assert out.pos_error_m == pytest.approx(0.0, abs=1e-9)


def test_clock_map_takes_the_least_delayed_sample_and_follows_a_paused_vehicle_clock() -> None:
    c = est.ClockMap(window_s=1.0)
    assert c.offset_s() == -math.inf
    for i, delay in enumerate((0.004, 0.001, 0.003)):          # vehicle = ours + 5 s
        t_rx = 10.0 + 0.1 * i
        c.add(t_rx - delay + 5.0, t_rx)
    assert c.offset_s() == pytest.approx(5.0 - 0.001)
    c.add(12.0 - 0.002 + 3.0, 12.0)                              # the vehicle paused 2 s
    assert c.offset_s() == pytest.approx(3.0 - 0.002)            # followed at once
    c.add(12.1 - 0.400 + 3.0, 12.1)                              # a late sample: no jump
    c.add(12.2 - 0.001 + 3.0, 12.2)
    assert c.offset_s() == pytest.approx(3.0 - 0.001)
