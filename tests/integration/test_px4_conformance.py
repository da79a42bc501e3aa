"""PX4 conformance over real UDP: one test per behaviour, each naming the PX4 function it follows.

The vehicle runs as ``flightcore sitl`` (subprocess, loopback); the client is pymavlink on its
API link, doing what MAVROS / the PX4 ROS 2 offboard example / DroneKit-style scripts do.
"""

from __future__ import annotations

import contextlib
import math
import struct
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mav

from bridge.modes import px4_custom_mode
from tests.conftest import STARTUP_S
from tests.integration.test_sitl_pymavlink import Sitl
from tests.mavraw import with_extension

NAN = math.nan
SYSID = 7
OFFBOARD = px4_custom_mode("OFFBOARD")
LOITER = px4_custom_mode("AUTO.LOITER")
SLOWED = (mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
          mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
          mav.MAVLINK_MSG_ID_ODOMETRY, mav.MAVLINK_MSG_ID_HIGHRES_IMU)      # to 10 Hz


class Client(Sitl):
    """The vehicle plus a pymavlink client with the few flows the tests need."""

    texts: list[str]

    def recv(self, name: str, timeout: float = 5.0, cond: Any = None) -> Any:
        """The next ``name`` message (matching ``cond``); every STATUSTEXT read on the way is
        kept in ``texts``."""
        if not hasattr(self, "texts"):
            self.texts = []
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.conn.recv_match(blocking=True, timeout=0.2)
            if m is None:
                continue
            if m.get_type() == "STATUSTEXT":
                self.texts.append(m.text)
            if m.get_type() == name and (cond is None or cond(m)):
                return m
        return None

    def said(self, fragment: str, timeout: float = 5.0) -> bool:
        """A STATUSTEXT containing ``fragment`` arrived (or arrives within ``timeout``)."""
        if any(fragment in t for t in getattr(self, "texts", [])):
            return True
        return self.recv("STATUSTEXT", timeout, lambda m: fragment in m.text) is not None

    def initialised(self, timeout: float = STARTUP_S) -> None:
        """Wait until the vehicle is initialised (HOME_POSITION is announced then), then slow
        the onboard link's fast streams: a Python client on a loaded 2-core machine reads
        slower than 100 Hz ATTITUDE + 50 Hz positions arrive, and its socket drops the ACKs."""
        assert self.recv("HOME_POSITION", timeout) is not None, "vehicle not initialised"
        for msgid in SLOWED:
            self.conn.mav.command_long_send(SYSID, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                            msgid, 1e5, 0, 0, 0, 0, 0)

    def param(self, name: str, timeout: float = 5.0) -> float | None:
        self.conn.mav.param_request_read_send(SYSID, 1, name.encode(), -1)
        m = self.recv("PARAM_VALUE", timeout, lambda m: m.param_id == name)
        return None if m is None else float(m.param_value)

    def set_mode(self, custom_mode: int) -> int | None:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            main, sub)

    def heartbeat(self, cond: Callable[[Any], bool], timeout: float = 5.0) -> Any:
        return self.recv("HEARTBEAT", timeout, cond)

    def altitude(self) -> float:
        m = self.latest("GLOBAL_POSITION_INT")
        assert m is not None
        return m.relative_alt * 1e-3

    def climb(self, alt_m: float = 2.5, timeout: float = 30.0) -> None:
        """Arm and take off to ``alt_m`` (NAV_TAKEOFF with NaN = MIS_TAKEOFF_ALT)."""
        assert self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        assert self.command(mav.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, NAN) == \
            mav.MAV_RESULT_ACCEPTED
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if abs(self.altitude() - alt_m) < 0.15 and self.heartbeat(
                    lambda m: m.custom_mode == LOITER, 0.5) is not None:
                return
        raise AssertionError("takeoff did not complete")

    def stream(self, send: Callable[[], None], seconds: float, hz: float = 50.0,
               during: Callable[[int], None] | None = None) -> None:
        """Call ``send`` at ``hz`` for ``seconds`` (and ``during(i)`` after each send)."""
        n = round(seconds * hz)
        t0 = time.monotonic()
        for i in range(n):
            send()
            if during is not None:
                during(i)
            delay = t0 + (i + 1) / hz - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def send_raw(self, data: bytes) -> None:
        self.conn.write(data)

    def attitude_target(self, q: list[float], thrust: float, *, mask: int = 7,
                        rates: tuple[float, float, float] = (0.0, 0.0, 0.0),
                        thrust_body: tuple[float, float, float] | None = None) -> None:
        msg = mav.MAVLink_set_attitude_target_message(0, SYSID, 1, mask, q, *rates, thrust)
        if thrust_body is None:
            self.conn.mav.send(msg)
            return
        self.send_raw(with_extension(msg, self.conn.mav, struct.pack("<3f", *thrust_body)))


@pytest.fixture
def px4(tmp_path: Path) -> Iterator[Client]:
    c = Client(tmp_path)
    try:
        c.initialised()
        yield c
    finally:
        c.close()


# ---------------------------------------------------------------- item 5: SET_ATTITUDE_TARGET
def test_attitude_client_hovers_at_mpc_thr_hover(px4: Client) -> None:
    """MavlinkReceiver::handle_message_set_attitude_target (mavlink_receiver.cpp) with
    fill_thrust: thrust_body[2] = -thrust, normalised so that 1 is full collective thrust;
    MPC_THR_HOVER (mc_pos_control) is the normalised thrust that hovers. A MAVROS-style
    attitude client reads it and holds its altitude with a level quaternion."""
    hover = px4.param("MPC_THR_HOVER")
    assert hover is not None and 0.1 <= hover <= 0.8
    px4.climb()
    level = [1.0, 0.0, 0.0, 0.0]
    px4.stream(lambda: px4.attitude_target(level, hover), 1.0)
    assert px4.set_mode(OFFBOARD) == mav.MAV_RESULT_ACCEPTED
    alt0 = px4.altitude()
    px4.stream(lambda: px4.attitude_target(level, hover), 3.0)
    assert px4.heartbeat(lambda m: m.custom_mode == OFFBOARD) is not None
    assert abs(px4.altitude() - alt0) < 0.3


def test_attitude_target_thrust_body_field_is_flown(px4: Client) -> None:
    """handle_message_set_attitude_target: with ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET
    (bit 5) thrust_body[] replaces ``thrust``: thrust_body[2] = -hover hovers even though the
    ``thrust`` field says 0."""
    hover = px4.param("MPC_THR_HOVER")
    assert hover is not None
    px4.climb()
    level = [1.0, 0.0, 0.0, 0.0]

    def send() -> None:
        px4.attitude_target(level, 0.0, mask=7 | 32, thrust_body=(0.0, 0.0, -hover))
    px4.stream(send, 1.0)
    assert px4.set_mode(OFFBOARD) == mav.MAV_RESULT_ACCEPTED
    alt0 = px4.altitude()
    px4.stream(send, 2.0)
    assert abs(px4.altitude() - alt0) < 0.3


def test_attitude_target_with_thrust_ignored_commands_zero_thrust(px4: Client) -> None:
    """handle_message_set_attitude_target: with THROTTLE_IGNORE the setpoint's thrust_body is
    left zero-initialised: the vehicle does not hold hover thrust, it descends."""
    hover = px4.param("MPC_THR_HOVER")
    assert hover is not None
    px4.climb(timeout=30.0)
    level = [1.0, 0.0, 0.0, 0.0]
    px4.stream(lambda: px4.attitude_target(level, hover), 1.0)
    assert px4.set_mode(OFFBOARD) == mav.MAV_RESULT_ACCEPTED
    px4.stream(lambda: px4.attitude_target(level, 0.0, mask=7 | 64), 0.3)
    m = px4.latest("LOCAL_POSITION_NED")
    assert m is not None and m.vz > 0.5                 # falling (NED: +z is down)
    px4.stream(lambda: px4.attitude_target(level, 0.8), 0.3)    # catch it again


def test_yaw_rate_only_attitude_target_is_not_a_setpoint(px4: Client) -> None:
    """handle_message_set_attitude_target publishes nothing (no offboard_control_mode) when
    the attitude is ignored and roll or pitch rate is ignored: a yaw-rate-only stream does not
    make OFFBOARD available (the commander rejects it while armed in the air)."""
    px4.climb()
    mask = mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE \
        | mav.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE \
        | mav.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    px4.stream(lambda: px4.attitude_target([1.0, 0.0, 0.0, 0.0], 0.3, mask=mask,
                                           rates=(0.0, 0.0, 0.5)), 1.0)
    assert px4.set_mode(OFFBOARD) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert px4.heartbeat(lambda m: m.custom_mode == LOITER) is not None


# ---------------------------------------------------------------- item 1: modes while disarmed
@pytest.mark.parametrize("name", ["AUTO.RTL", "AUTO.LAND", "AUTO.MISSION", "OFFBOARD"])
def test_any_mode_is_selectable_while_disarmed(px4: Client, name: str) -> None:
    """UserModeIntention::change (commander): "Always allow mode change while disarmed" —
    the HEARTBEAT shows the mode; arming then refuses what cannot run or prevents arming
    (mode_util::getModeRequirements: RTL/LAND mode_req_prevent_arming, MISSION needs a
    mission, OFFBOARD the setpoint signal)."""
    mode = px4_custom_mode(name)
    assert px4.set_mode(mode) == mav.MAV_RESULT_ACCEPTED
    assert px4.heartbeat(lambda m: m.custom_mode == mode) is not None
    assert px4.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == \
        mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert px4.set_mode(LOITER) == mav.MAV_RESULT_ACCEPTED
    assert px4.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED


def test_armed_mode_change_needs_the_mode_to_run(px4: Client) -> None:
    """UserModeIntention::change while armed: only when HealthAndArmingChecks::canRun —
    MISSION without a mission is TEMPORARILY_REJECTED; LAND is always allowed (Commander's
    DO_SET_MODE forces it)."""
    assert px4.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert px4.set_mode(px4_custom_mode("AUTO.MISSION")) == \
        mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert px4.set_mode(px4_custom_mode("AUTO.LAND")) == mav.MAV_RESULT_ACCEPTED


# ---------------------------------------------------------------- item 7: takeoff, targets, link
def test_takeoff_to_a_low_amsl_altitude_takes_off_to_the_minimum(px4: Client) -> None:
    """Takeoff::set_takeoff_position (navigator): param7 is AMSL; an altitude below the
    minimum (MIS_TAKEOFF_ALT above the vehicle) is raised to it and announced — MAVProxy's
    ``takeoff 10`` is ACCEPTED and climbs (Commander: NAV_TAKEOFF is a mode change)."""
    tko = px4.param("MIS_TAKEOFF_ALT")
    assert tko is not None
    assert px4.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert px4.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 10.0) == \
        mav.MAV_RESULT_ACCEPTED
    assert px4.said("minimum takeoff altitude")
    assert px4.heartbeat(lambda m: m.custom_mode == LOITER, 30.0) is not None
    assert abs(px4.altitude() - tko) < 0.2


def test_takeoff_below_the_current_altitude_does_not_descend(px4: Client) -> None:
    """Takeoff::set_takeoff_position: "If the suggestion is lower than our current alt, let's
    not go down" — in the air, a takeoff to 1 m above home is accepted and the vehicle does not
    descend."""
    px4.climb()
    home = px4.recv("HOME_POSITION", 5.0)
    assert home is not None
    alt0 = px4.altitude()
    assert px4.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN,
                       home.altitude * 1e-3 + 1.0) == mav.MAV_RESULT_ACCEPTED
    time.sleep(2.0)
    assert px4.altitude() > alt0 - 0.2


@pytest.mark.parametrize(("target_system", "target_component"), [(0, 0), (9, 1), (SYSID, 50)])
def test_commands_not_for_us_are_acked_failed(px4: Client, target_system: int,
                                              target_component: int) -> None:
    """MavlinkReceiver::evaluate_target_ok + handle_message_command_both: a command for
    another system or component, or broadcast to system 0, is answered FAILED, not run."""
    px4.conn.mav.command_long_send(target_system, target_component,
                                   mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    ack = px4.recv("COMMAND_ACK", 5.0,
                   lambda m: m.command == mav.MAV_CMD_COMPONENT_ARM_DISARM)
    assert ack is not None and ack.result == mav.MAV_RESULT_FAILED
    assert px4.heartbeat(lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED) \
        is not None


def test_capability_request_may_be_broadcast(px4: Client) -> None:
    """evaluate_target_ok: MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES to system 0 is served."""
    px4.conn.mav.command_long_send(0, 0, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0,
                                   1, 0, 0, 0, 0, 0, 0)
    assert px4.recv("AUTOPILOT_VERSION", 5.0) is not None


def test_a_second_client_does_not_take_the_link_partner(px4: Client) -> None:
    """MavlinkReceiver::run (UDP): the first sender becomes the partner
    (set_client_source_initialized) and keeps the telemetry; a second client on the same port
    is heard but not streamed to."""
    import socket
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    other.settimeout(0.2)
    try:
        gcs = mav.MAVLink(None, srcSystem=254, srcComponent=191)
        hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                           mav.MAV_STATE_ACTIVE, 3)
        for _ in range(3):
            other.sendto(bytes(hb.pack(gcs)), ("127.0.0.1", px4.api_port))
            time.sleep(0.1)
        got = 0
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            with contextlib.suppress(TimeoutError):
                got += len(other.recv(65535))
        assert got == 0
        assert px4.latest("HEARTBEAT", 3.0) is not None      # the partner still streams
    finally:
        other.close()


# ------------------------------------------------- item 2 + 8: SET_POSITION_TARGET_LOCAL_NED
def _position_target(px4: Client, mask: int, pos: tuple[float, float, float] = (0, 0, -2.5),
                     vel: tuple[float, float, float] = (0, 0, 0),
                     acc: tuple[float, float, float] = (0, 0, 0),
                     frame: int = mav.MAV_FRAME_LOCAL_NED) -> None:
    px4.conn.mav.set_position_target_local_ned_send(0, SYSID, 1, frame, mask, *pos, *vel, *acc,
                                                    0.0, 0.0)


def test_force_bit_without_acceleration_is_a_position_setpoint(px4: Client) -> None:
    """MavlinkReceiver::handle_message_set_position_target_local_ned refuses FORCE_SET only
    with an acceleration used: a 0x0FF8 position stream keeps OFFBOARD (used to be dropped)."""
    px4.climb()
    px4.stream(lambda: _position_target(px4, 0x0FF8), 1.0, hz=20.0)
    assert px4.set_mode(OFFBOARD) == mav.MAV_RESULT_ACCEPTED
    px4.stream(lambda: _position_target(px4, 0x0FF8), 2.0, hz=20.0)
    assert px4.heartbeat(lambda m: m.custom_mode == OFFBOARD) is not None


def test_force_bit_with_acceleration_is_refused(px4: Client) -> None:
    """handle_message_set_position_target_local_ned: "force not supported" when FORCE_SET
    comes with an acceleration: such a stream is no offboard signal."""
    px4.climb()
    mask = 0x0C00 | mav.POSITION_TARGET_TYPEMASK_FORCE_SET
    px4.stream(lambda: _position_target(px4, mask), 1.0, hz=20.0)
    assert px4.set_mode(OFFBOARD) == mav.MAV_RESULT_TEMPORARILY_REJECTED


def test_body_ned_velocity_is_rotated_and_position_ignored(px4: Client) -> None:
    """handle_message_set_position_target_local_ned, MAV_FRAME_BODY_NED: the velocity is
    rotated from the body by the attitude, the position fields are not used — a body-forward
    1 m/s flies along the heading (read from ATTITUDE: the vehicle holds the yaw it took off
    with, near but not exactly north) however far the x field points."""
    px4.climb()
    vel_only = 0x0DC7 | mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    send = lambda: _position_target(px4, vel_only, pos=(-50.0, 0, 0), vel=(1.0, 0, 0),  # noqa: E731
                                    frame=mav.MAV_FRAME_BODY_NED)
    px4.stream(send, 1.0, hz=20.0)
    assert px4.set_mode(OFFBOARD) == mav.MAV_RESULT_ACCEPTED
    a = px4.latest("LOCAL_POSITION_NED")
    px4.stream(send, 3.0, hz=20.0)
    b = px4.latest("LOCAL_POSITION_NED")
    att = px4.latest("ATTITUDE")
    assert a is not None and b is not None and att is not None
    dn, de = b.x - a.x, b.y - a.y
    off_heading = math.remainder(math.atan2(de, dn) - att.yaw, math.tau)
    assert math.hypot(dn, de) > 1.0, (dn, de)
    assert abs(off_heading) < 0.3, (dn, de, att.yaw)         # forward along the heading


def test_body_ned_position_only_is_not_a_setpoint(px4: Client) -> None:
    """handle_message_set_position_target_local_ned, BODY_NED: positions are NaN, so a
    position-only target uses nothing ("SET_POSITION_TARGET_LOCAL_NED invalid")."""
    px4.climb()
    px4.stream(lambda: _position_target(px4, 0x0DF8, frame=mav.MAV_FRAME_BODY_NED), 1.0,
               hz=20.0)
    assert px4.set_mode(OFFBOARD) == mav.MAV_RESULT_TEMPORARILY_REJECTED


# ---------------------------------------------------------------- item 3: streams
REQUESTABLE = ("VFR_HUD", "HIGHRES_IMU", "SYSTEM_TIME", "SCALED_IMU", "SERVO_OUTPUT_RAW",
               "ACTUATOR_OUTPUT_STATUS", "NAV_CONTROLLER_OUTPUT", "ESTIMATOR_STATUS",
               "VIBRATION", "GPS_GLOBAL_ORIGIN", "POSITION_TARGET_GLOBAL_INT", "WIND_COV")


def _msgid(name: str) -> int:
    return int(getattr(mav, f"MAVLINK_MSG_ID_{name}"))


def test_every_stream_arrives_on_request_message(px4: Client) -> None:
    """MavlinkReceiver::handle_request_message_command: a message with a stream is sent once
    and ACCEPTED; one without is DENIED."""
    for name in REQUESTABLE:
        px4.conn.mav.command_long_send(SYSID, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, _msgid(name),
                                       0, 0, 0, 0, 0, 0)
        assert px4.recv(name, 5.0) is not None, name
    time.sleep(0.5)
    while px4.conn.recv_match(blocking=False) is not None:     # earlier ACKs
        pass
    assert px4.command(mav.MAV_CMD_REQUEST_MESSAGE, 9999) == mav.MAV_RESULT_DENIED


def test_every_stream_can_be_set_streaming(px4: Client) -> None:
    """MavlinkReceiver::set_message_interval: any stream at a requested interval; -1 stops
    it, unknown ids are FAILED; GET_MESSAGE_INTERVAL reports it."""
    for name in REQUESTABLE:
        assert px4.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, _msgid(name), 1e5) == \
            mav.MAV_RESULT_ACCEPTED, name
    for name in REQUESTABLE:
        assert px4.recv(name, 5.0) is not None, name
    px4.conn.mav.command_long_send(SYSID, 1, mav.MAV_CMD_GET_MESSAGE_INTERVAL, 0,
                                   _msgid("VFR_HUD"), 0, 0, 0, 0, 0, 0)
    m = px4.recv("MESSAGE_INTERVAL", 5.0, lambda m: m.message_id == _msgid("VFR_HUD"))
    assert m is not None and m.interval_us == 100000
    assert px4.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1e5) == mav.MAV_RESULT_FAILED


def _interval_us(conn: Any, name: str) -> int | None:
    """MAV_CMD_GET_MESSAGE_INTERVAL -> MESSAGE_INTERVAL.interval_us on ``conn``'s link."""
    msgid = _msgid(name)
    conn.mav.command_long_send(SYSID, 1, mav.MAV_CMD_GET_MESSAGE_INTERVAL, 0, msgid, 0, 0, 0,
                               0, 0, 0)
    end = time.monotonic() + 5.0
    while time.monotonic() < end:
        m = conn.recv_match(type="MESSAGE_INTERVAL", blocking=True, timeout=0.2)
        if m is not None and m.message_id == msgid:
            return int(m.interval_us)
    return None


def _rate(px4: Client, name: str, seconds: float) -> float:
    while px4.conn.recv_match(blocking=False) is not None:
        pass
    n = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = px4.conn.recv_match(type=name, blocking=True, timeout=0.2)
        n += m is not None
    return n / seconds


def test_onboard_link_streams_px4_onboard_set(px4: Client) -> None:
    """Mavlink::configure_streams_to_default, MAVLINK_MODE_ONBOARD (the API link): HIGHRES_IMU
    50 Hz, VFR_HUD 10 Hz, SYSTEM_TIME 1 Hz ... (rates loose: a loaded machine). Interval 0
    restores the mode's default (set_message_interval)."""
    assert px4.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, _msgid("HIGHRES_IMU"), 0) == \
        mav.MAV_RESULT_ACCEPTED
    assert _interval_us(px4.conn, "HIGHRES_IMU") == 20000
    assert _interval_us(px4.conn, "VFR_HUD") == 100000
    assert _interval_us(px4.conn, "SYSTEM_TIME") == 1000000
    assert _interval_us(px4.conn, "ESTIMATOR_STATUS") == 1000000
    assert _rate(px4, "HIGHRES_IMU", 2.0) > 5.0          # arrives (a loaded client reads less)
    assert px4.recv("SYSTEM_TIME", 3.0) is not None


def test_normal_link_streams_px4_normal_set(tmp_path: Path) -> None:
    """Mavlink::configure_streams_to_default, MAVLINK_MODE_NORMAL (the GCS link): VFR_HUD
    4 Hz, ATTITUDE 15 Hz, no HIGHRES_IMU and no ATTITUDE_QUATERNION by default."""
    from pymavlink import mavutil
    c = Client(tmp_path)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{c.gcs_local}", source_system=255,
                                     source_component=190, dialect="common")
    try:
        assert gcs.wait_heartbeat(timeout=10) is not None
        seen: dict[str, int] = {}
        end = time.monotonic() + 4.0
        while time.monotonic() < end:
            m = gcs.recv_match(blocking=True, timeout=0.2)
            if m is not None:
                seen[m.get_type()] = seen.get(m.get_type(), 0) + 1
        assert seen.get("VFR_HUD", 0) <= 20 and seen.get("ATTITUDE", 0) <= 70, seen
        assert "HIGHRES_IMU" not in seen and "ATTITUDE_QUATERNION" not in seen, seen
        gcs.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                               mav.MAV_STATE_ACTIVE)
        assert _interval_us(gcs, "VFR_HUD") == 250000                  # 4 Hz
        assert _interval_us(gcs, "ATTITUDE") == round(1e6 / 15)        # 15 Hz
        assert _interval_us(gcs, "HIGHRES_IMU") == 0                   # only on request
    finally:
        gcs.close()
        c.close()


def test_highres_imu_reads_the_plant(px4: Client) -> None:
    """HIGHRES_IMU (streams/HIGHRES_IMU.hpp) from the simulator's IMU sample: at rest the
    accelerometer reads -g on z (FRD), the gyros 0, the barometer ISA pressure at 488 m."""
    m = px4.recv("HIGHRES_IMU", 5.0)
    assert m is not None
    assert abs(m.zacc + 9.81) < 0.1 and abs(m.xgyro) < 1e-3
    assert 950.0 < m.abs_pressure < 960.0


# ---------------------------------------------------------------- parameters
def test_unknown_parameters_are_answered_as_px4(px4: Client) -> None:
    """MavlinkParametersManager::handle_message: PARAM_SET of an unknown name announces
    "[pm] unknown param" and sends no PARAM_VALUE; a read of an unknown name is not answered, of
    an unknown index announced; "_HASH_CHECK" reads the parameter hash (UINT32, index -1)."""
    px4.conn.mav.param_set_send(SYSID, 1, b"NO_SUCH_PARAM", 1.0, mav.MAV_PARAM_TYPE_REAL32)
    assert px4.said("[pm] unknown param: NO_SUCH_PARAM")
    px4.conn.mav.param_request_read_send(SYSID, 1, b"NO_SUCH_PARAM", -1)
    assert px4.recv("PARAM_VALUE", 1.5, lambda m: m.param_id == "NO_SUCH_PARAM") is None
    px4.conn.mav.param_request_read_send(SYSID, 1, b"", 9999)
    assert px4.said("[pm] unknown param ID: 9999")
    px4.conn.mav.param_request_read_send(SYSID, 1, b"_HASH_CHECK", -1)
    h = px4.recv("PARAM_VALUE", 5.0, lambda m: m.param_id == "_HASH_CHECK")
    assert h is not None and h.param_index == 0xFFFF and h.param_type == mav.MAV_PARAM_TYPE_UINT32
    hover = px4.param("MPC_THR_HOVER")
    assert hover is not None and 0.1 <= hover <= 0.8


# ---------------------------------------------------------------- QGroundControl
def test_qgroundcontrol_initial_connect_sequence(tmp_path: Path) -> None:
    """QGroundControl's InitialConnectStateMachine (src/Vehicle/InitialConnectStateMachine.cc)
    replayed on the GCS link: REQUEST_MESSAGE AUTOPILOT_VERSION (capabilities), PROTOCOL_VERSION
    and component metadata (not offered: refused, QGC falls back), the parameter list, then the
    mission, geofence and rally lists — each answered as QGC needs to finish connecting."""
    from pymavlink import mavutil
    c = Client(tmp_path)
    qgc = mavutil.mavlink_connection(f"udpin:127.0.0.1:{c.gcs_local}", source_system=255,
                                     source_component=190, dialect="common")

    def recv(name: str, timeout: float = 5.0, cond: Any = None) -> Any:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = qgc.recv_match(type=name, blocking=True, timeout=0.2)
            if m is not None and (cond is None or cond(m)):
                return m
        return None

    def request(msgid: int) -> int | None:
        qgc.mav.command_long_send(SYSID, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, msgid, 0, 0, 0, 0,
                                  0, 0)
        ack = recv("COMMAND_ACK", 5.0, lambda m: m.command == mav.MAV_CMD_REQUEST_MESSAGE)
        return None if ack is None else ack.result

    try:
        assert qgc.wait_heartbeat(timeout=10) is not None
        assert recv("HOME_POSITION", STARTUP_S) is not None             # initialised
        qgc.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                               mav.MAV_STATE_ACTIVE)
        # 1. _stateRequestAutopilotVersion
        qgc.mav.command_long_send(SYSID, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0,
                                  mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        av = recv("AUTOPILOT_VERSION")
        assert av is not None
        ack = recv("COMMAND_ACK", 5.0, lambda m: m.command == mav.MAV_CMD_REQUEST_MESSAGE)
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
        need = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
        assert av.capabilities & need == need
        assert not av.capabilities & mav.MAV_PROTOCOL_CAPABILITY_FTP     # so QGC uses PARAM_*
        assert av.flight_sw_version >> 24 == 1
        # 2. _stateRequestProtocolVersion and 3. _stateRequestCompInfo: not offered here
        assert request(300) == mav.MAV_RESULT_DENIED                      # PROTOCOL_VERSION
        assert request(397) == mav.MAV_RESULT_DENIED                      # COMPONENT_METADATA
        # 4. _stateRequestParameters: the whole list, each index once
        qgc.mav.param_request_list_send(SYSID, 1)
        seen: dict[int, str] = {}
        total = None
        end = time.monotonic() + 20.0
        while time.monotonic() < end and (total is None or len(seen) < total):
            m = qgc.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
            if m is not None and m.param_index >= 0:
                seen[m.param_index] = m.param_id
                total = m.param_count
        assert total is not None and sorted(seen) == list(range(total))
        assert {"MPC_THR_HOVER", "MIS_TAKEOFF_ALT", "COM_OF_LOSS_T"} <= set(seen.values())
        # 5.-7. _stateRequestMission, _stateRequestGeoFence, _stateRequestRallyPoints
        for mtype in (mav.MAV_MISSION_TYPE_MISSION, mav.MAV_MISSION_TYPE_FENCE,
                      mav.MAV_MISSION_TYPE_RALLY):
            qgc.mav.mission_request_list_send(SYSID, 1, mtype)
            count = recv("MISSION_COUNT", 5.0, lambda m, t=mtype: m.mission_type == t)
            assert count is not None and count.count == 0, mtype
            qgc.mav.mission_ack_send(SYSID, 1, mav.MAV_MISSION_ACCEPTED, mtype)
    finally:
        qgc.close()
        c.close()


# ---------------------------------------------------------------- item 8: HEARTBEAT
def test_heartbeat_base_mode_and_state_follow_px4(px4: Client) -> None:
    """MavlinkStreamHeartbeat::send (streams/HEARTBEAT.hpp) with the control mode of
    mode_util::getVehicleControlMode: AUTO modes auto|guided|stabilize; OFFBOARD with a position
    setpoint only stabilize (no auto, no guided); MAV_STATE STANDBY disarmed, ACTIVE armed."""
    F = mav
    hb = px4.heartbeat(lambda m: m.custom_mode == LOITER)
    assert hb is not None and hb.system_status == F.MAV_STATE_STANDBY
    assert hb.base_mode == F.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | F.MAV_MODE_FLAG_AUTO_ENABLED \
        | F.MAV_MODE_FLAG_GUIDED_ENABLED | F.MAV_MODE_FLAG_STABILIZE_ENABLED
    px4.climb()
    px4.stream(lambda: _position_target(px4, 0x0DF8), 1.0, hz=20.0)
    assert px4.set_mode(OFFBOARD) == mav.MAV_RESULT_ACCEPTED
    box: list[Any] = []
    px4.stream(lambda: _position_target(px4, 0x0DF8), 2.0, hz=20.0,
               during=lambda i: box.append(px4.conn.recv_match(type="HEARTBEAT",
                                                               blocking=False)))
    hbs = [m for m in box if m is not None and m.custom_mode == OFFBOARD]
    assert hbs, "no OFFBOARD heartbeat"
    assert hbs[-1].base_mode == F.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED \
        | F.MAV_MODE_FLAG_STABILIZE_ENABLED | F.MAV_MODE_FLAG_SAFETY_ARMED
    assert hbs[-1].system_status == F.MAV_STATE_ACTIVE


def test_offboard_loss_failsafe_shows_critical_state(px4: Client) -> None:
    """HEARTBEAT system_status is MAV_STATE_CRITICAL while a failsafe holds the vehicle
    (vehicle_status.failsafe, streams/HEARTBEAT.hpp)."""
    px4.climb()
    px4.stream(lambda: _position_target(px4, 0x0DF8), 1.0, hz=20.0)
    assert px4.set_mode(OFFBOARD) == mav.MAV_RESULT_ACCEPTED
    px4.stream(lambda: _position_target(px4, 0x0DF8), 1.0, hz=20.0)
    time.sleep(2.0)                                   # > COM_OF_LOSS_T without setpoints
    hb = px4.heartbeat(lambda m: m.custom_mode != OFFBOARD, 5.0)
    assert hb is not None and hb.system_status == mav.MAV_STATE_CRITICAL


# ---------------------------------------------------------------- item 6: missions
def _upload_udp(px4: Client, items: list[Any], mtype: int = mav.MAV_MISSION_TYPE_MISSION
                ) -> int | None:
    """QGC-style upload: MISSION_COUNT, answer each MISSION_REQUEST_INT; the MISSION_ACK type."""
    px4.conn.mav.mission_count_send(SYSID, 1, len(items), mtype)
    end = time.monotonic() + 20.0
    while time.monotonic() < end:
        m = px4.conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True,
                                timeout=0.2)
        if m is None:
            continue
        if m.get_type() == "MISSION_ACK":
            return int(m.type)
        px4.conn.mav.send(items[m.seq])
    return None


def _wp(seq: int, n: float, e: float, alt: float, command: int = mav.MAV_CMD_NAV_WAYPOINT
        ) -> Any:
    lat = 47.397742 + n / 111319.49
    lon = 8.545594 + e / (111319.49 * math.cos(math.radians(47.397742)))
    return mav.MAVLink_mission_item_int_message(
        SYSID, 1, seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, 0, 1, 0.0, 0.5, 0.0, NAN,
        round(lat * 1e7), round(lon * 1e7), alt, 0)


def _do(seq: int, command: int, *params: float) -> Any:
    ps = list(params) + [0.0] * (4 - len(params))
    return mav.MAVLink_mission_item_int_message(SYSID, 1, seq, mav.MAV_FRAME_MISSION, command,
                                                0, 1, *ps, 0, 0, 0.0, 0)


def test_mission_with_delay_jump_camera_items_uploads_and_flies(px4: Client) -> None:
    """MavlinkMissionManager::parse_mavlink_mission_item takes NAV_DELAY, DO_JUMP and camera /
    gimbal items (MAV_FRAME_MISSION); the navigator flies them (the jump repeats once)."""
    items = [_wp(0, 0, 0, 3, mav.MAV_CMD_NAV_TAKEOFF), _wp(1, 4, 0, 3),
             _do(2, mav.MAV_CMD_NAV_DELAY, 1.0),
             _do(3, mav.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1),
             _do(4, mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, -45, 0),
             _do(5, mav.MAV_CMD_DO_JUMP, 1, 1), _wp(6, 0, 4, 3)]
    assert _upload_udp(px4, items) == mav.MAV_MISSION_ACCEPTED
    assert px4.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert px4.command(mav.MAV_CMD_MISSION_START, 0, 0) == mav.MAV_RESULT_ACCEPTED
    reached: list[int] = []
    end = time.monotonic() + 90.0
    while time.monotonic() < end and 6 not in reached:
        m = px4.conn.recv_match(type="MISSION_ITEM_REACHED", blocking=True, timeout=0.5)
        if m is not None:
            reached.append(m.seq)
    assert reached == [0, 1, 2, 1, 2, 6]


def test_mission_upload_keeps_asking_for_seconds(px4: Client) -> None:
    """MavlinkMissionManager::send: a missing item is re-requested every 250 ms until 5 s
    pass without an answer (it used to give up after ~1.5 s)."""
    px4.conn.mav.mission_count_send(SYSID, 1, 2, mav.MAV_MISSION_TYPE_MISSION)
    times = []
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        m = px4.conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True,
                                timeout=0.2)
        if m is not None:
            assert m.get_type() == "MISSION_REQUEST_INT" and m.seq == 0
            times.append(time.monotonic())
    assert len(times) >= 6 and times[-1] - times[0] > 2.0
    px4.conn.mav.send(_wp(0, 1, 0, 3))                      # still accepted after 3 s
    assert px4.recv("MISSION_REQUEST_INT", 3.0, lambda m: m.seq == 1) is not None


def test_second_count_mid_upload_is_refused_busy(px4: Client) -> None:
    """handle_mission_count in GETLIST after the first item: "WPM: REJ. CMD: Busy" and
    MAV_MISSION_ERROR, the running upload unharmed (it used to restart silently)."""
    px4.conn.mav.mission_count_send(SYSID, 1, 2, mav.MAV_MISSION_TYPE_MISSION)
    assert px4.recv("MISSION_REQUEST_INT", 5.0, lambda m: m.seq == 0) is not None
    px4.conn.mav.send(_wp(0, 1, 0, 3))
    assert px4.recv("MISSION_REQUEST_INT", 5.0, lambda m: m.seq == 1) is not None
    px4.conn.mav.mission_count_send(SYSID, 1, 5, mav.MAV_MISSION_TYPE_MISSION)
    ack = px4.recv("MISSION_ACK", 5.0)
    assert ack is not None and ack.type == mav.MAV_MISSION_ERROR
    assert px4.said("Busy")
    px4.conn.mav.send(_wp(1, 2, 0, 3))
    ack = px4.recv("MISSION_ACK", 5.0)
    assert ack is not None and ack.type == mav.MAV_MISSION_ACCEPTED


def test_fence_and_rally_plans_upload(px4: Client) -> None:
    """MAV_PROTOCOL_CAPABILITY_MISSION_FENCE / _RALLY (Mavlink::send_autopilot_capabilities):
    fence and rally plans upload and are listed back."""
    fence = _wp(0, 20, 0, 0, mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION)
    fence.param1 = 50.0                                     # radius [m]
    fence.mission_type = mav.MAV_MISSION_TYPE_FENCE
    assert _upload_udp(px4, [fence], mav.MAV_MISSION_TYPE_FENCE) == mav.MAV_MISSION_ACCEPTED
    rally = _wp(0, 5, 5, 10, mav.MAV_CMD_NAV_RALLY_POINT)
    rally.mission_type = mav.MAV_MISSION_TYPE_RALLY
    assert _upload_udp(px4, [rally], mav.MAV_MISSION_TYPE_RALLY) == mav.MAV_MISSION_ACCEPTED
    for mtype in (mav.MAV_MISSION_TYPE_FENCE, mav.MAV_MISSION_TYPE_RALLY):
        px4.conn.mav.mission_request_list_send(SYSID, 1, mtype)
        m = px4.recv("MISSION_COUNT", 5.0, lambda m, t=mtype: m.mission_type == t)
        assert m is not None and m.count == 1
