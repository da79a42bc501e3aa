"""A rotor lost in flight, in the vehicle core (lockstep, no sockets): the vehicle's own
detector, PX4's fd_motor_failure failsafe (COM_ACT_FAIL_ACT), the three-rotor controller and
the landing, for each rotor."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mav

from bridge.lockstep import Lockstep
from bridge.modes import FlightMode, LandedState
from bridge.rotor_failure import ThreeRotorControl, Touchdown, _touchdown
from bridge.streams import BUILDERS
from bridge.topics import VehicleSetup
from flightcore.config import load_controller
from flightcore.params import load_vehicle
from flightcore.rotorloss import YAW_DAMPING_NM_S_RAD
from sitl.disturbances import RotorFailure

NAN = math.nan
INJECT = (mav.MAV_CMD_INJECT_FAILURE, mav.FAILURE_UNIT_SYSTEM_MOTOR, mav.FAILURE_TYPE_OFF)


def airframe():
    return replace(load_vehicle(), yaw_damping_nm_s_rad=YAW_DAMPING_NM_S_RAD)


def vehicle(**setup) -> Lockstep:
    sim = Lockstep(VehicleSetup(load_controller("default"), airframe(), **setup))
    setp(sim, "SYS_FAILURE_EN", 1)
    return sim


def setp(sim: Lockstep, name: str, value: float) -> None:
    v = sim.vehicle
    v.params.set(v.params.index[name], value)


def hover(sim: Lockstep, alt: float = 3.0) -> None:
    setp(sim, "MIS_TAKEOFF_ALT", alt)
    assert sim.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert sim.command(mav.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == mav.MAV_RESULT_ACCEPTED
    assert sim.run_until(lambda v: v.mode is FlightMode.HOLD, 20.0)
    sim.run(2.0)


def texts(sim: Lockstep) -> list[str]:
    return [m.text for m in sim.messages("STATUSTEXT")]


def build(sim: Lockstep, msgid: int):
    return BUILDERS[msgid](sim.vehicle.snapshot)


class Flight:
    """What a flight after the fault showed, sampled every 20 ms of vehicle time."""

    def __init__(self, sim: Lockstep, seconds: float) -> None:
        v = sim.vehicle
        self.modes: list[FlightMode] = []
        self.states: set[int] = set()
        self.motors_unhealthy = False
        self.detected_at: float | None = None
        self.max_axis_tilt_deg = 0.0
        self.touchdown = None
        end = v.t + seconds
        while v.t < end:
            sim.run(0.02)
            if not self.modes or self.modes[-1] is not v.mode:
                self.modes.append(v.mode)
            self.states.add(build(sim, mav.MAVLINK_MSG_ID_HEARTBEAT).system_status)
            health = build(sim, mav.MAVLINK_MSG_ID_SYS_STATUS).onboard_control_sensors_health
            self.motors_unhealthy |= not health & mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            if self.detected_at is None:
                self.detected_at = v.rotor_fd.detected_at_s
            rec = v.control.recovery
            if rec is not None:
                self.max_axis_tilt_deg = max(self.max_axis_tilt_deg,
                                             math.degrees(rec.axis_tilt_rad(v.est)))
            if self.touchdown is None and v.plant.landed:
                self.touchdown = v.plant.x
            if not v.armed and v.landed is LandedState.ON_GROUND:
                break


@pytest.mark.slow
@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
def test_rotor_lost_in_hold_detected_recovered_landed(rotor):
    """Motor k off (MAV_CMD_INJECT_FAILURE, SYS_FAILURE_EN): detected from the IMU within
    0.2 s, announced (PX4 escCheck wording), fd_motor_failure -> Hold for COM_FAIL_ACT_T, then
    Land (COM_ACT_FAIL_ACT 2); MAV_STATE_CRITICAL, SYS_STATUS motors unhealthy; lands upright
    within 1 m, disarms; the attitude failure detector does not terminate."""
    sim = vehicle()
    hover(sim)
    v = sim.vehicle
    t0, p0 = v.t, v.est.pos_ned_m
    assert sim.command(*INJECT, rotor) == mav.MAV_RESULT_ACCEPTED
    f = Flight(sim, 40.0)
    assert f.detected_at is not None and 0.0 < f.detected_at - t0 <= 0.2
    said = texts(sim)
    assert f"Motor failure: Motor {rotor} thrust loss detected" in said
    assert "Three-rotor control: yaw given up, land now" in said
    assert "Failsafe activated: switching to Land in 5 seconds" in said
    assert f.modes[:2] == [FlightMode.HOLD, FlightMode.LAND]
    assert mav.MAV_STATE_CRITICAL in f.states
    assert mav.MAV_STATE_FLIGHT_TERMINATION not in f.states
    assert f.motors_unhealthy
    assert f.touchdown is not None
    assert math.hypot(f.touchdown[0] - p0[0], f.touchdown[2] - p0[1]) <= 1.0
    assert abs(f.touchdown[6]) < 0.2 and abs(f.touchdown[8]) < 0.2     # upright
    assert v.plant.status.value == "ok"
    assert not v.armed and "Disarmed by landing" in said
    assert f.max_axis_tilt_deg < 60.0


@pytest.mark.slow
def test_scenario_rotor_failure_after_liftoff():
    """A scenario's [[rotor_failure]] fires t_s after the first liftoff, then as above."""
    sim = vehicle(rotor_failures=(RotorFailure(3, 4.0),))
    hover(sim)
    v = sim.vehicle
    f = Flight(sim, 40.0)
    assert "Scenario: motor 3 off" in texts(sim)
    assert v.rotor_fd.failed == 0 and f.detected_at is not None          # reset on disarm
    assert f.detected_at - v.liftoff_t - 4.0 <= 0.2
    assert "Motor failure: Motor 3 thrust loss detected" in texts(sim)
    assert not v.armed and v.plant.status.value == "ok"


@pytest.mark.slow
def test_offboard_warn_only_lands_at_the_offboard_point():
    """COM_ACT_FAIL_ACT 0 (warn, PX4's default): OFFBOARD goes on, the three-rotor controller
    flies the offboard setpoints to the landing point, NAV_LAND lands there."""
    sim = vehicle()
    setp(sim, "COM_ACT_FAIL_ACT", 0)
    hover(sim)
    v = sim.vehicle
    for _ in range(20):
        sim.position_target(pos=(0.0, 0.0, -3.0))
        sim.run(0.05)
    assert sim.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mav.MAV_RESULT_ACCEPTED
    assert sim.command(*INJECT, 2) == mav.MAV_RESULT_ACCEPTED
    for _ in range(80):                                   # 4 s: hold the setpoint
        sim.position_target(pos=(0.0, 0.0, -3.0))
        sim.run(0.05)
    assert v.mode is FlightMode.OFFBOARD and v.control.recovery is not None
    assert "Failsafe warning:" in texts(sim)
    assert math.dist(v.est.pos_ned_m, (0.0, 0.0, -3.0)) < 0.5
    for _ in range(120):                                  # to the landing point (2, 1)
        sim.position_target(pos=(2.0, 1.0, -3.0))
        sim.run(0.05)
    assert sim.command(mav.MAV_CMD_NAV_LAND, *[NAN] * 7) == mav.MAV_RESULT_ACCEPTED
    assert sim.run_until(lambda v: not v.armed, 30.0)
    assert v.plant.status.value == "ok"
    assert math.hypot(v.est.pos_ned_m[0] - 2.0, v.est.pos_ned_m[1] - 1.0) < 1.0


@pytest.mark.slow
@pytest.mark.parametrize("gap_s", [0.0, 0.1])
def test_two_lost_rotors_still_terminate(gap_s):
    """Two adjacent rotors (the second after the first was detected, or at once): no
    three-rotor flight holds the thrust axis; the attitude failure detector on that axis
    terminates (CBRK_FLIGHTTERM 0) before the ground."""
    sim = vehicle()
    setp(sim, "CBRK_FLIGHTTERM", 0)
    hover(sim, 4.0)
    sim.run(2.0)
    assert sim.command(*INJECT, 1) == mav.MAV_RESULT_ACCEPTED
    sim.run(gap_s)
    assert (sim.vehicle.control.recovery is not None) is (gap_s > 0.0)
    assert sim.command(*INJECT, 2) == mav.MAV_RESULT_ACCEPTED
    assert sim.run_until(lambda v: v.mode is FlightMode.TERMINATION, 5.0)
    assert "Crash: ground-crash, vehicle reset" not in texts(sim)


def test_touchdown_needs_a_commanded_descent_the_vehicle_does_not_follow():
    t = Touchdown()
    for k in range(30):                                   # descending normally: no contact
        t = _touchdown(t, k * 0.01, 0.05, 0.7, 0.7)
    assert not t.down
    for k in range(30):                                   # stuck 0.3 m above the setpoint
        t = _touchdown(t, 1.0 + k * 0.01, 0.3, 0.7, 0.0)
    assert t.down


def test_three_rotor_control_needs_yaw_damping():
    with pytest.raises(ValueError, match="yaw damping"):
        ThreeRotorControl(load_vehicle(), 1, (0.0, 0.0, -2.0))
