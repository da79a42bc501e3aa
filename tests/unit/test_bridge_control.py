"""bridge.control: PX4's position-controller behaviour on ground contact and its thrust floor
(MulticopterPositionControl::Run ``flying_but_ground_contact``, PositionControl's MPC_THR_MIN)."""

from __future__ import annotations

import math

import pytest

from bridge.control import Control, ground_contact_target, with_thrust_min
from flightcore.cascade import Cascade
from flightcore.config import load_controller
from flightcore.frames import euler_to_quat, quat_to_euler
from flightcore.params import load_vehicle
from flightcore.stages import AttitudeTarget, Estimate, PositionTarget, thrust_axis_attitude


def _axis(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """Body z in NED of the FRD->NED quaternion ``q``."""
    w, x, y, z = q
    return (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))


def _est(pos=(0.0, 0.0, 0.0), yaw=0.3) -> Estimate:
    return Estimate(pos, (0.0, 0.0, 0.0), (0.0, 0.0, yaw), (0.0, 0.0, 0.0))


def test_thrust_axis_attitude_has_that_axis_and_heading() -> None:
    zb = (0.1, -0.2, math.sqrt(1 - 0.05))
    q = thrust_axis_attitude(zb, 0.7)
    assert _axis(q) == pytest.approx(zb, abs=1e-12)
    assert thrust_axis_attitude((0.0, 0.0, 1.0), 0.7) == pytest.approx(euler_to_quat(0, 0, 0.7))


def test_thrust_floor_keeps_the_horizontal_thrust_and_the_heading() -> None:
    # A short thrust vector tilted 30 deg: its vertical part is raised to the floor, its
    # horizontal part kept, so the tilt shrinks.
    zb = (math.sin(math.radians(30)), 0.0, math.cos(math.radians(30)))
    att = AttitudeTarget(thrust_axis_attitude(zb, 1.2), (0.1, 0.0, 0.0), 1.0, 4.0)
    out = with_thrust_min(att, 3.0)
    z2 = _axis(out.q_ned_frd)
    assert out.thrust_n * z2[2] == pytest.approx(3.0)
    assert out.thrust_n * z2[0] == pytest.approx(0.5) and abs(out.thrust_n * z2[1]) < 1e-12
    assert math.degrees(math.acos(z2[2])) == pytest.approx(math.degrees(math.atan(0.5 / 3.0)))
    assert out.q_ned_frd == pytest.approx(thrust_axis_attitude(z2, 1.2), abs=1e-12)
    assert out.rate_frd_rad_s == att.rate_frd_rad_s and out.time_s == att.time_s


def test_thrust_floor_leaves_enough_thrust_and_rate_targets_alone() -> None:
    att = AttitudeTarget(euler_to_quat(0.1, 0.0, 0.0), (0.0, 0.0, 0.0), 5.0)
    assert with_thrust_min(att, 3.0) is att
    rates = AttitudeTarget(None, (1.0, 0.0, 0.0), 0.5)
    assert with_thrust_min(rates, 3.0) is rates


def test_ground_contact_target_is_level_at_the_heading_with_the_minimum_thrust() -> None:
    att = ground_contact_target(_est(yaw=-2.0), 7.0, 2.5)
    roll, pitch, yaw = quat_to_euler(att.q_ned_frd)
    assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-12) and yaw == pytest.approx(-2.0)
    assert att.rate_frd_rad_s == (0.0, 0.0, 0.0) and att.thrust_n == 2.5 and att.time_s == 7.0


@pytest.fixture(scope="module")
def airframe():
    return load_vehicle()


def test_ground_contact_in_flight_levels_and_resets_the_integral(airframe) -> None:
    cascade = Cascade(load_controller("default"), airframe)
    control = Control(airframe, cascade)
    # A horizontal position error near the setpoint winds the integrator up.
    target = PositionTarget((0.02, 0.0, 0.01), (0.0, 0.0, 0.0))
    for k in range(20):
        control.position(target, _est((0.0, 0.0, 0.0)), 0.01 * k, 0.01, True, flying=True,
                         thrust_min=0.12)
    assert cascade.memory.integral_ned_m_s[0] != 0.0
    tpm = cascade.memory.thrust_per_mass
    assert control.position(target, _est(), 0.2, 0.01, True, flying=True, ground_contact=True,
                            thrust_min=0.12)
    assert cascade.memory.integral_ned_m_s == (0.0, 0.0, 0.0)
    assert cascade.memory.thrust_per_mass == tpm              # only the integral is reset
    att = cascade.att_target
    assert quat_to_euler(att.q_ned_frd)[:2] == pytest.approx((0.0, 0.0), abs=1e-12)
    assert att.thrust_n == pytest.approx(0.12 * airframe.max_thrust_n)
    assert control.thrust_setpoint_n() == att.thrust_n


def test_ground_contact_before_takeoff_and_attitude_targets_are_not_overridden(airframe) -> None:
    cascade = Cascade(load_controller("default"), airframe)
    control = Control(airframe, cascade)
    climb = PositionTarget((0.0, 0.0, -2.5), (0.0, 0.0, -1.0))
    control.position(climb, _est(), 0.0, 0.01, True, flying=False, ground_contact=True,
                     thrust_min=0.12)
    assert cascade.att_target.thrust_n > 0.5 * airframe.max_thrust_n * 0.204   # climbing
    tilted = AttitudeTarget(euler_to_quat(0.2, 0.0, 0.0), (0.0, 0.0, 0.0), 1.0)
    control.position(tilted, _est(), 0.0, 0.01, True, flying=True, ground_contact=True,
                     thrust_min=0.12)
    assert cascade.att_target == tilted
    control.position(None, _est(), 0.0, 0.01, True)
    assert control.thrust_setpoint_n() == 0.0                 # idle: no thrust setpoint
