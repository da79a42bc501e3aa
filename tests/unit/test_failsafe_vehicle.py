"""The failsafe wired into the vehicle core, in lockstep (no sockets): commander, navigator,
streams and the mission protocol's fence type, each against the PX4 rule named."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mav

from bridge.lockstep import Lockstep
from bridge.modes import FlightMode, LandedState
from bridge.streams import BUILDERS

NAN = math.nan


def setp(sim: Lockstep, name: str, value: float) -> None:
    v = sim.vehicle
    v.params.set(v.params.index[name], value)


def hover(sim: Lockstep, alt: float = 2.5) -> None:
    setp(sim, "MIS_TAKEOFF_ALT", alt)
    assert sim.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert sim.command(mav.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == mav.MAV_RESULT_ACCEPTED
    assert sim.run_until(lambda v: v.mode is FlightMode.HOLD, 20.0)


def offboard(sim: Lockstep, pos: tuple[float, float, float], seconds: float) -> None:
    for _ in range(round(seconds / 0.05)):
        sim.position_target(pos=pos)
        sim.run(0.05)


def texts(sim: Lockstep) -> list[str]:
    return [m.text for m in sim.messages("STATUSTEXT")]


def heartbeat(sim: Lockstep) -> object:
    return BUILDERS[mav.MAVLINK_MSG_ID_HEARTBEAT](sim.vehicle.snapshot)


def test_offboard_loss_while_disarmed_does_nothing():
    """FailsafeBase::getSelectedAction: not armed -> no action (mode stays OFFBOARD)."""
    sim = Lockstep()
    setp(sim, "COM_OBL_RC_ACT", 4)
    sim.position_target(pos=(0.0, 0.0, -2.0))
    assert sim.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mav.MAV_RESULT_ACCEPTED
    sim.run(3.0)
    assert sim.vehicle.mode is FlightMode.OFFBOARD
    assert "Failsafe activated" not in texts(sim)
    assert heartbeat(sim).system_status == mav.MAV_STATE_STANDBY


def test_offboard_loss_hold_then_back_and_mav_state():
    """Failsafe::checkModeFallback (COM_OBL_RC_ACT 5 = Hold, WhenConditionClears); HEARTBEAT
    MAV_STATE_CRITICAL while in failsafe (PX4 HEARTBEAT stream: vehicle_status.failsafe)."""
    sim = Lockstep()
    setp(sim, "COM_OBL_RC_ACT", 5)
    sim.position_target(pos=(0.0, 0.0, -2.0))
    sim.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    sim.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    offboard(sim, (0.0, 0.0, -2.0), 4.0)
    assert heartbeat(sim).system_status == mav.MAV_STATE_ACTIVE
    sim.run(1.3)
    v = sim.vehicle
    assert v.mode is FlightMode.HOLD and v.commander.user_mode is FlightMode.OFFBOARD
    assert heartbeat(sim).system_status == mav.MAV_STATE_CRITICAL
    assert heartbeat(sim).custom_mode == FlightMode.HOLD.custom_mode
    offboard(sim, (0.0, 0.0, -2.0), 0.3)
    assert v.mode is FlightMode.OFFBOARD
    assert heartbeat(sim).system_status == mav.MAV_STATE_ACTIVE


@pytest.mark.slow
def test_gcs_loss_only_after_a_gcs_was_seen():
    """Commander::dataLinkCheck: no GCS heartbeat ever -> no loss; then COM_DL_LOSS_T."""
    sim = Lockstep()
    setp(sim, "NAV_DLL_ACT", 3)
    setp(sim, "COM_DL_LOSS_T", 5)
    setp(sim, "COM_FAIL_ACT_T", 0.0)
    hover(sim)
    sim.run(6.0)
    assert sim.vehicle.mode is FlightMode.HOLD
    sim.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                           mav.MAV_STATE_ACTIVE, 3))
    sim.run(4.5)
    assert sim.vehicle.mode is FlightMode.HOLD
    sim.run(1.0)
    assert sim.vehicle.mode is FlightMode.LAND
    assert "Connection to ground station lost" in texts(sim)


def test_geofence_vertical_limit_holds_and_shows_in_sys_status():
    """Geofence::isBelowMaxAltitude (GF_MAX_VER_DIST) -> GF_ACTION 2 Hold; SYS_STATUS
    geofence present/enabled, unhealthy while breached."""
    sim = Lockstep()
    setp(sim, "GF_MAX_VER_DIST", 4.0)
    hover(sim, 2.0)
    st = BUILDERS[mav.MAVLINK_MSG_ID_SYS_STATUS](sim.vehicle.snapshot)
    assert st.onboard_control_sensors_present & mav.MAV_SYS_STATUS_GEOFENCE
    assert st.onboard_control_sensors_health & mav.MAV_SYS_STATUS_GEOFENCE
    sim.position_target(pos=(0.0, 0.0, -8.0))
    sim.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    offboard(sim, (0.0, 0.0, -8.0), 6.0)
    v = sim.vehicle
    assert v.mode is FlightMode.HOLD
    assert -v.est.pos_ned_m[2] < 5.5
    assert "Maximum altitude above home reached (4.00000)" in texts(sim)
    st = BUILDERS[mav.MAVLINK_MSG_ID_SYS_STATUS](v.snapshot)
    assert not st.onboard_control_sensors_health & mav.MAV_SYS_STATUS_GEOFENCE


def test_fence_mission_type_upload_download_and_bad_plan():
    """mavlink_mission with MAV_MISSION_TYPE_FENCE: upload, download, a polygon with too few
    vertices refused (MAV_MISSION_INVALID_PARAM1), clear."""
    sim = Lockstep()
    fence = mav.MAV_MISSION_TYPE_FENCE
    pts = [(47.3978, 8.5455), (47.3978, 8.5457), (47.3976, 8.5457)]

    def upload(n_param: int) -> int:
        sim.send(mav.MAVLink_mission_count_message(1, 1, len(pts), fence))
        for seq, (lat, lon) in enumerate(pts):
            sim.send(mav.MAVLink_mission_item_int_message(
                1, 1, seq, mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                0, 1, n_param, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), 0, fence))
        return sim.messages("MISSION_ACK")[-1].type

    assert upload(3) == mav.MAV_MISSION_ACCEPTED
    assert len(sim.vehicle.mission.fence) == 3 and sim.vehicle.mission.items == ()
    assert len(sim.vehicle.commander.safety.fence) == 1
    req = [m for m in sim.messages("MISSION_REQUEST_INT")]
    assert {m.mission_type for m in req} == {fence}
    sim.send(mav.MAVLink_mission_request_list_message(1, 1, fence))
    assert sim.messages("MISSION_COUNT")[-1].count == 3
    sim.send(mav.MAVLink_mission_request_int_message(1, 1, 2, fence))
    item = sim.messages("MISSION_ITEM_INT")[-1]
    assert (item.mission_type, item.command) == (fence,
                                                 mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION)
    assert upload(2) == mav.MAV_MISSION_INVALID_PARAM1       # 2-vertex polygon
    assert len(sim.vehicle.mission.fence) == 3                # the old fence stays
    sim.send(mav.MAVLink_mission_clear_all_message(1, 1, fence))
    assert sim.vehicle.mission.fence == () and sim.vehicle.commander.safety.fence == ()


@pytest.mark.slow
def test_injected_motor_failure_terminates():
    """MAV_CMD_INJECT_FAILURE (SYS_FAILURE_EN) -> FailureDetector roll/pitch ->
    fd_critical_failure -> Terminate (CBRK_FLIGHTTERM 0): motors off, MAV_STATE_FLIGHT_TERMINATION,
    never cleared, arming refused."""
    sim = Lockstep()
    setp(sim, "CBRK_FLIGHTTERM", 0)
    inject = (mav.MAV_CMD_INJECT_FAILURE, mav.FAILURE_UNIT_SYSTEM_MOTOR, mav.FAILURE_TYPE_OFF)
    assert sim.command(*inject, 1) == mav.MAV_RESULT_DENIED
    setp(sim, "SYS_FAILURE_EN", 1)
    hover(sim, 5.0)
    sim.run(4.0)
    for motor in (1, 2):                    # two adjacent rotors: it flips (one is survivable)
        assert sim.command(*inject, motor) == mav.MAV_RESULT_ACCEPTED
    v = sim.vehicle
    assert sim.run_until(lambda v: v.mode is FlightMode.TERMINATION, 5.0)
    assert heartbeat(sim).system_status == mav.MAV_STATE_FLIGHT_TERMINATION
    assert v.control.u == (0.0, 0.0, 0.0, 0.0) or not v.armed
    assert sim.run_until(lambda v: v.landed is LandedState.ON_GROUND and not v.armed, 10.0)
    assert v.mode is FlightMode.TERMINATION
    assert sim.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) != mav.MAV_RESULT_ACCEPTED


def test_attitude_failure_right_after_arming_disarms():
    """Failsafe::checkStateAndMode: within COM_SPOOLUP_TIME + 3 s of arming -> Disarm."""
    sim = Lockstep()
    setp(sim, "SYS_FAILURE_EN", 1)
    setp(sim, "MIS_TAKEOFF_ALT", 6.0)
    sim.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    sim.command(mav.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7)
    sim.run(2.0)                            # climbing, 2 s after arming
    for motor in (1, 2):
        sim.command(mav.MAV_CMD_INJECT_FAILURE, mav.FAILURE_UNIT_SYSTEM_MOTOR,
                    mav.FAILURE_TYPE_OFF, motor)
    assert sim.run_until(lambda v: not v.armed, 3.0)
    assert "Disarmed by failsafe" in texts(sim)


def test_battery_status_from_the_pack():
    """BATTERY_STATUS from sitl.battery (PX4 Battery: remaining, time remaining, charge state
    = warning + 1); hover draws ~6 A from a 3S pack."""
    sim = Lockstep()
    hover(sim)
    sim.run(3.0)
    b = BUILDERS[mav.MAVLINK_MSG_ID_BATTERY_STATUS](sim.vehicle.snapshot)
    cells = [c for c in b.voltages if c != 65535]
    assert len(cells) == 3 and 3800 < cells[0] < 4200
    assert 300 < b.current_battery < 900                    # cA
    assert 95 <= b.battery_remaining <= 100 and b.time_remaining > 600
    assert b.charge_state == mav.MAV_BATTERY_CHARGE_STATE_OK
    setp(sim, "BAT1_CAPACITY", 5.0)
    setp(sim, "COM_FAIL_ACT_T", 0.0)
    sim.run(3.5)                            # 5 mAh at ~6 A: empty in ~3 s
    b = BUILDERS[mav.MAVLINK_MSG_ID_BATTERY_STATUS](sim.vehicle.snapshot)
    assert b.charge_state == mav.MAV_BATTERY_CHARGE_STATE_EMERGENCY
    s = BUILDERS[mav.MAVLINK_MSG_ID_SYS_STATUS](sim.vehicle.snapshot)
    assert not s.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
    assert s.voltage_battery == sum(c for c in b.voltages if c != 65535)
