"""PX4's failsafes over real UDP: a pymavlink client flies ``flightcore sitl`` into each one.

Each test names the PX4 source it follows. Waits are bounded with margins for a loaded 2-core
machine (vehicle time runs at wall speed; every deadline is several times the expected time).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator

import pytest
from pymavlink import mavutil

from tests.conftest import STARTUP_S
from tests.integration.gcs_client import (
    HOLD,
    LAND,
    MAIN_OFFBOARD,
    OFFBOARD,
    RTL,
    SYSID,
    TERMINATION,
    GcsClient,
)
from tests.integration.sitl_harness import SitlVehicle, ned_offset_to_latlon

mavlink = mavutil.mavlink
ZURICH = (47.397742, 8.545594)
INT_PARAMS = frozenset({"NAV_DLL_ACT", "COM_DL_LOSS_T", "GF_ACTION", "COM_LOW_BAT_ACT",
                        "COM_OBL_RC_ACT", "CBRK_FLIGHTTERM", "FD_FAIL_R", "FD_FAIL_P",
                        "SYS_FAILURE_EN", "NAV_RCL_ACT"})


class Gcs(GcsClient):
    """The shared GCS client with this file's flows (ready, takeoff, offboard)."""

    def __init__(self, vehicle: SitlVehicle) -> None:
        super().__init__(vehicle, INT_PARAMS)

    # ------------------------------------------------------------ flows
    def ready(self) -> None:
        self.accept(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 50_000.0)     # 20 Hz position
        self.accept(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 147, 200_000.0)   # 5 Hz battery
        self.accept(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 200_000.0)     # 5 Hz HEARTBEAT
        self.wait(lambda: "SYS_STATUS" in self.last and self.last[
            "SYS_STATUS"].onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK,
                  STARTUP_S, "pre-arm checks healthy")

    def takeoff(self, alt_m: float = 3.0) -> None:
        self.set_param("MIS_TAKEOFF_ALT", alt_m)
        self.accept(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        self.accept(mavlink.MAV_CMD_NAV_TAKEOFF, math.nan, 0, 0, math.nan, math.nan, math.nan,
                    math.nan)
        self.wait(lambda: "LOCAL_POSITION_NED" in self.last and abs(-self.pos()[2] - alt_m) < 0.2
                  and self.mode() == HOLD, 40.0, f"hover at {alt_m} m")

    def offboard(self, setpoint: tuple[float, float, float]) -> None:
        self.setpoint = setpoint
        self.sleep(0.5)
        assert self.set_mode(MAIN_OFFBOARD) == mavlink.MAV_RESULT_ACCEPTED, self.texts[-5:]
        self.wait_mode(OFFBOARD, 10.0)


@pytest.fixture
def fly() -> Iterator[Callable[..., Gcs]]:
    """``fly(*extra_args)`` starts a vehicle and returns a connected, ready Gcs."""
    started: list[tuple[SitlVehicle, Gcs]] = []

    def start(*extra: str) -> Gcs:
        v = SitlVehicle(extra_args=list(extra))
        v.start()
        g = Gcs(v)
        started.append((v, g))
        g.wait(lambda: "HEARTBEAT" in g.last, 20.0, "first HEARTBEAT")
        g.ready()
        return g

    yield start
    for v, g in started:
        g.close()
        v.stop()


# ---------------------------------------------------------------------------- offboard loss
def test_offboard_loss_does_not_fire_while_disarmed(fly):
    """FailsafeBase::getSelectedAction: nothing while disarmed (the old vehicle switched)."""
    g = fly()
    g.set_param("COM_OBL_RC_ACT", 4)
    g.offboard((0.0, 0.0, -2.0))
    g.setpoint = None
    g.sleep(3.0)                                    # > COM_OF_LOSS_T (1 s)
    assert g.mode() == OFFBOARD
    assert not g.said("Failsafe activated")
    assert g.system_status() == mavlink.MAV_STATE_STANDBY


@pytest.mark.parametrize(("obl", "want"), [(5, HOLD), (4, LAND), (3, RTL), (0, RTL)])
def test_offboard_loss_com_obl_rc_act(fly, obl, want):
    """Failsafe::checkModeFallback / fromOffboardLossActParam after COM_OF_LOSS_T; without RC
    Position mode (0) becomes NAV_RCL_ACT's RTL; setpoints back -> OFFBOARD again (the action
    clears WhenConditionClears)."""
    g = fly()
    g.set_param("COM_OBL_RC_ACT", obl)
    g.set_param("RTL_RETURN_ALT", 4.0)
    g.takeoff(3.0)
    hover = g.pos()
    g.offboard(hover)
    g.setpoint = None
    g.wait_mode(want, 10.0)
    g.wait_text("Failsafe activated", 5.0)
    g.wait(lambda: g.system_status() == mavlink.MAV_STATE_CRITICAL, 5.0, "MAV_STATE_CRITICAL")
    g.setpoint = hover
    g.wait_mode(OFFBOARD, 10.0)
    g.wait(lambda: g.system_status() == mavlink.MAV_STATE_ACTIVE, 5.0, "MAV_STATE_ACTIVE")


def test_offboard_loss_disarm_and_terminate(fly):
    """fromOffboardLossActParam: 7 Disarm (in the air: the vehicle falls), 6 Terminate."""
    g = fly()
    g.set_param("COM_OBL_RC_ACT", 7)
    g.takeoff(2.0)
    g.offboard(g.pos())
    g.setpoint = None
    g.wait(lambda: not g.armed(), 10.0, "disarmed by the failsafe")
    g2 = fly()
    g2.set_param("COM_OBL_RC_ACT", 6)
    g2.takeoff(2.0)
    g2.offboard(g2.pos())
    g2.setpoint = None
    g2.wait_mode(TERMINATION, 10.0)
    g2.wait(lambda: g2.system_status() == mavlink.MAV_STATE_FLIGHT_TERMINATION, 5.0,
            "MAV_STATE_FLIGHT_TERMINATION")


# ---------------------------------------------------------------------------- GCS link loss
def test_gcs_heartbeat_loss_holds_then_returns_and_lands(fly):
    """Commander::dataLinkCheck (COM_DL_LOSS_T) + fromNavDllOrRclActParam (NAV_DLL_ACT 2 =
    RTL) with the COM_FAIL_ACT_T Hold first (FailsafeBase::getSelectedAction); kept after the
    link returns (OnModeChangeOrDisarm); the land detector disarms after COM_DISARM_LAND."""
    g = fly()
    for name, value in (("NAV_DLL_ACT", 2), ("COM_DL_LOSS_T", 5), ("COM_FAIL_ACT_T", 2.0),
                        ("RTL_RETURN_ALT", 4.0), ("RTL_DESCEND_ALT", 3.0)):
        g.set_param(name, value)
    g.takeoff(3.0)
    g.accept(mavlink.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan,
             *ned_offset_to_latlon(*ZURICH, 6.0, 0.0), math.nan)
    g.wait(lambda: g.pos()[0] > 5.0, 20.0, "reposition 6 m north")
    g.heartbeats = False
    t0 = g.last_hb_sent             # (a loaded client may have sent its last one > 1 s ago)
    g.wait_text("Connection to ground station lost", 20.0)
    assert time.monotonic() - t0 > 4.0                      # COM_DL_LOSS_T = 5 s
    g.wait_text("Failsafe activated: entering Hold for 2 seconds", 5.0)
    assert g.mode() == HOLD
    g.wait_mode(RTL, 10.0)
    g.heartbeats = True
    g.wait_text("GCS connection regained", 10.0)
    g.sleep(1.0)
    assert g.mode() == RTL                                  # kept until the user changes mode
    g.wait_text("Landing detected", 60.0)
    g.wait(lambda: not g.armed(), 15.0, "disarmed by landing")
    assert abs(g.pos()[0]) < 1.0 and abs(g.pos()[1]) < 1.0  # back home


# ---------------------------------------------------------------------------- geofence
def test_geofence_cylinder_holds(fly):
    """Geofence::isCloserThanMaxDistToHome (GF_MAX_HOR_DIST) -> fromGfActParam 2 = Hold, shown
    in SYS_STATUS (geofence health bit cleared); a mode change takes over again."""
    g = fly()
    g.set_param("GF_MAX_HOR_DIST", 5.0)
    g.set_param("GF_ACTION", 2)
    g.takeoff(3.0)
    g.offboard((10.0, 0.0, -3.0))
    g.wait_mode(HOLD, 20.0)
    g.wait_text("Maximum distance from home reached (5.00000)", 5.0)
    assert 4.0 < g.pos()[0] < 8.0
    g.wait(lambda: not g.last["SYS_STATUS"].onboard_control_sensors_health
           & mavlink.MAV_SYS_STATUS_GEOFENCE, 5.0, "geofence unhealthy in SYS_STATUS")
    g.setpoint = (0.0, 0.0, -3.0)
    g.sleep(0.5)
    assert g.set_mode(MAIN_OFFBOARD) == mavlink.MAV_RESULT_ACCEPTED
    g.wait(lambda: g.pos()[0] < 2.0, 20.0, "back inside the fence")
    assert g.mode() == OFFBOARD


def test_geofence_uploaded_polygon_lands(fly):
    """A fence uploaded with the mission protocol (MAV_MISSION_TYPE_FENCE, polygon inclusion)
    -> Geofence::insidePolygon -> GF_ACTION 5 = Land."""
    g = fly()
    g.set_param("GF_ACTION", 5)
    corners = [(-4.0, -4.0), (-4.0, 4.0), (4.0, 4.0), (4.0, -4.0)]
    g.conn.mav.mission_count_send(SYSID, 1, len(corners), mavlink.MAV_MISSION_TYPE_FENCE)
    sent = 0
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline:
        g.pump()
        req = g.last.pop("MISSION_REQUEST_INT", None) or g.last.pop("MISSION_REQUEST", None)
        if req is not None and req.mission_type == mavlink.MAV_MISSION_TYPE_FENCE:
            lat, lon = ned_offset_to_latlon(*ZURICH, *corners[req.seq])
            g.conn.mav.mission_item_int_send(
                SYSID, 1, req.seq, mavlink.MAV_FRAME_GLOBAL,
                mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 0, 1, len(corners), 0, 0,
                0, round(lat * 1e7), round(lon * 1e7), 0.0, mavlink.MAV_MISSION_TYPE_FENCE)
            sent += 1
        ack = g.last.get("MISSION_ACK")
        if ack is not None and ack.mission_type == mavlink.MAV_MISSION_TYPE_FENCE:
            break
    assert g.last["MISSION_ACK"].type == mavlink.MAV_MISSION_ACCEPTED and sent >= 4
    g.takeoff(3.0)
    g.offboard((0.0, 8.0, -3.0))
    g.wait_mode(LAND, 20.0)
    assert 3.0 < g.pos()[1] < 7.0
    g.wait(lambda: not g.armed(), 40.0, "landed and disarmed")


# ---------------------------------------------------------------------------- battery
def test_battery_low_critical_emergency(fly):
    """Battery::determineWarning (BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR, spread apart
    here) on a tiny pack (BAT1_CAPACITY) -> fromBatteryWarningActParam with COM_LOW_BAT_ACT 3:
    warn, RTL at critical, Land at emergency; BATTERY_STATUS charge_state follows."""
    g = fly()
    for name, value in (("COM_LOW_BAT_ACT", 3), ("COM_FAIL_ACT_T", 0.0),
                        ("RTL_RETURN_ALT", 4.0), ("BAT_LOW_THR", 0.5), ("BAT_CRIT_THR", 0.25),
                        ("BAT_EMERGEN_THR", 0.09)):
        g.set_param(name, value)
    g.takeoff(3.0)
    bat = g.last["BATTERY_STATUS"]
    assert bat.battery_remaining > 90 and bat.current_battery > 100     # > 1 A at hover
    assert bat.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_OK
    g.set_param("BAT1_CAPACITY", 20.0)                # 20 mAh at ~6 A: ~13 s to empty
    g.wait_text("Low battery level, return advised", 30.0)
    g.wait(lambda: g.last["BATTERY_STATUS"].charge_state
           >= mavlink.MAV_BATTERY_CHARGE_STATE_LOW, 5.0, "charge_state LOW")
    assert g.mode() == HOLD                               # low only warns
    g.wait_seen(RTL, 20.0)
    g.wait_text("Critical battery level: switching to RTL", 5.0)
    g.wait_seen(LAND, 20.0)
    g.wait_text("Emergency battery level: switching to Land", 5.0)
    g.wait(lambda: g.last["BATTERY_STATUS"].charge_state
           == mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY, 5.0, "charge_state EMERGENCY")
    assert g.last["BATTERY_STATUS"].battery_remaining <= 10
    assert g.last["BATTERY_STATUS"].time_remaining > 0


# ---------------------------------------------------------------------------- attitude failure
def test_rotor_failure_attitude_terminates(fly):
    """MAV_CMD_INJECT_FAILURE (motor off, PX4's FailureInjector) -> FailureDetector roll/pitch
    beyond FD_FAIL_R/P for FD_FAIL_R_TTRI -> fd_critical_failure -> Terminate (CBRK_FLIGHTTERM
    0, Failsafe::checkStateAndMode); HEARTBEAT MAV_STATE_FLIGHT_TERMINATION."""
    g = fly()
    g.set_param("CBRK_FLIGHTTERM", 0)
    g.set_param("SYS_FAILURE_EN", 1)
    g.takeoff(4.0)
    g.sleep(4.5)                                    # past COM_SPOOLUP_TIME + 3 s of arming
    for motor in (1, 2):                            # two adjacent rotors: it flips
        g.accept(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SYSTEM_MOTOR,
                 mavlink.FAILURE_TYPE_OFF, motor)
    g.wait_mode(TERMINATION, 10.0)
    g.wait(lambda: g.system_status() == mavlink.MAV_STATE_FLIGHT_TERMINATION, 5.0,
           "MAV_STATE_FLIGHT_TERMINATION")
    assert g.said("Failsafe activated")
    g.sleep(2.0)
    assert g.mode() == TERMINATION                  # termination never clears


def test_inject_failure_needs_sys_failure_en(fly):
    """FailureInjector: without SYS_FAILURE_EN the command is DENIED (PX4 Commander)."""
    g = fly()
    assert g.command(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SYSTEM_MOTOR,
                     mavlink.FAILURE_TYPE_OFF, 1) == mavlink.MAV_RESULT_DENIED
