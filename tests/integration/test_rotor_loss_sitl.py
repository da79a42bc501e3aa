"""Losing a rotor over real UDP: a pymavlink client hovers ``flightcore sitl`` in OFFBOARD,
injects motor k off (MAV_CMD_INJECT_FAILURE, PX4's FailureInjector, SYS_FAILURE_EN) and
watches the vehicle detect it, show it and land on three rotors, for each of the four rotors.

One vehicle process flies the four flights in turn (the motor is repaired with FAILURE_TYPE_OK
between them). Detection time is measured in vehicle time: from the last ATTITUDE time_boot_ms
before the injection was acknowledged to the first after the detection STATUSTEXT (an upper
bound of the true delay). Waits are bounded with margins for a loaded 2-core machine.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
from pymavlink import mavutil

from tests.integration.gcs_client import (
    HOLD,
    LAND,
    MAIN_AUTO,
    MAIN_OFFBOARD,
    OFFBOARD,
    GcsClient,
)
from tests.integration.sitl_harness import SitlVehicle

mavlink = mavutil.mavlink
INT_PARAMS = frozenset({"SYS_FAILURE_EN", "COM_ACT_FAIL_ACT"})


@pytest.fixture(scope="module")
def client() -> Iterator[GcsClient]:
    with SitlVehicle() as v:
        c = GcsClient(v, INT_PARAMS)
        try:
            c.accept(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 50_000.0)   # 20 Hz position
            c.accept(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 100_000.0)   # 10 Hz HEARTBEAT
            c.wait(lambda: "SYS_STATUS" in c.last and c.last["SYS_STATUS"]
                   .onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK,
                   60.0, "pre-arm checks healthy")
            c.set_param("SYS_FAILURE_EN", 1)
            c.set_param("COM_FAIL_ACT_T", 2.0)      # Hold 2 s before Land (PX4 default 5 s)
            c.set_param("MIS_TAKEOFF_ALT", 3.0)
            yield c
        finally:
            c.close()


@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
def test_rotor_lost_in_offboard_hover_lands_on_three(client: GcsClient, rotor: int) -> None:
    """Hover in OFFBOARD, motor k off: detected within 0.2 s of vehicle time and announced
    ("Motor failure: Motor k ..."), three-rotor control, PX4's fd_motor_failure failsafe
    (COM_ACT_FAIL_ACT 2: Hold for COM_FAIL_ACT_T, then Land) with MAV_STATE_CRITICAL and
    SYS_STATUS motor outputs unhealthy; it descends, lands upright within 1 m and disarms."""
    c = client
    c.wait(lambda: not c.armed(), 30.0, "disarmed before the flight")
    c.accept(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SYSTEM_MOTOR,
             mavlink.FAILURE_TYPE_OK, 0)                         # every motor works again
    c.setpoint = None
    if c.mode() != HOLD:
        c.accept(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                 MAIN_AUTO, 3)
    c.accept(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    c.accept(mavlink.MAV_CMD_NAV_TAKEOFF, math.nan, 0, 0, math.nan, math.nan, math.nan, math.nan)
    c.wait(lambda: "LOCAL_POSITION_NED" in c.last and c.pos()[2] < -2.8 and c.mode() == HOLD,
           40.0, "hover at 3 m")
    here = c.pos()
    c.setpoint = here
    c.sleep(0.5)
    c.accept(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
             MAIN_OFFBOARD, 0)
    c.wait(lambda: c.mode() == OFFBOARD, 10.0, "OFFBOARD")
    c.sleep(1.5)
    c.reset_record()
    injected_ms = c.accept(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SYSTEM_MOTOR,
                           mavlink.FAILURE_TYPE_OFF, rotor)
    announced = f"Motor failure: Motor {rotor} thrust loss detected"
    c.wait(lambda: c.text_at(announced) is not None, 10.0, announced)
    c.wait(lambda: c.att_ms > c.text_at(announced), 5.0, "telemetry after the announcement")
    detected_ms = c.text_at(announced)
    assert detected_ms - injected_ms <= 200, (injected_ms, detected_ms)
    c.wait(lambda: c.text_at("Three-rotor control") is not None, 5.0, "three-rotor control")
    c.wait(lambda: LAND in c.modes, 20.0, "failsafe Land")
    assert c.modes[c.modes.index(LAND) - 1] == HOLD                 # Hold first (delay)
    assert c.text_at("Failsafe activated: switching to Land") is not None
    assert mavlink.MAV_STATE_CRITICAL in c.states
    c.wait(lambda: c.motors_unhealthy, 5.0, "SYS_STATUS motor outputs unhealthy")
    c.wait(lambda: not c.armed(), 60.0, "landed and disarmed")
    assert c.text_at("Landing detected") is not None
    assert mavlink.MAV_STATE_FLIGHT_TERMINATION not in c.states
    p = c.pos()
    assert abs(p[2]) < 0.2                                          # on the ground
    assert math.hypot(p[0] - here[0], p[1] - here[1]) <= 1.0, (p, here)
    att = c.last["ATTITUDE"]
    assert abs(att.roll) < 0.2 and abs(att.pitch) < 0.2              # upright
    c.setpoint = None
