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
import select
import struct
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from pymavlink import mavutil

from tests.integration.sitl_harness import LOCALHOST, SitlVehicle

mavlink = mavutil.mavlink
SYSID = 1
INT_PARAMS = {"SYS_FAILURE_EN", "COM_ACT_FAIL_ACT"}
MAIN_AUTO, MAIN_OFFBOARD = 4, 6
HOLD, LAND, OFFBOARD = (MAIN_AUTO, 3), (MAIN_AUTO, 6), (MAIN_OFFBOARD, 0)


def mode_of(custom_mode: int) -> tuple[int, int]:
    main = (custom_mode >> 16) & 0xFF
    return main, (custom_mode >> 24) & 0xFF if main == MAIN_AUTO else 0


class Client:
    """API-link client: GCS HEARTBEAT at 1 Hz, offboard position setpoints at 20 Hz, and a
    record of what the vehicle said, with the vehicle time (ATTITUDE) around each message."""

    def __init__(self, vehicle: SitlVehicle) -> None:
        self.v = vehicle
        self.conn = mavutil.mavlink_connection(f"udpin:{LOCALHOST}:{vehicle.ports.api_remote}",
                                               source_system=255, source_component=190,
                                               dialect="common")
        self.last: dict[str, Any] = {}
        self.texts: list[tuple[str, int]] = []       # (text, last ATTITUDE time_boot_ms)
        self.modes: list[tuple[int, int]] = []
        self.states: set[int] = set()
        self.motors_unhealthy = False
        self.acks: list[tuple[Any, int]] = []
        self.params: dict[str, float] = {}
        self.setpoint: tuple[float, float, float] | None = None
        self.att_ms = 0
        self._next_hb = self._next_sp = 0.0

    def pump(self, timeout_s: float = 0.02) -> None:
        now = time.monotonic()
        if now >= self._next_hb:
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                         0, 0, mavlink.MAV_STATE_ACTIVE)
            self._next_hb = now + 1.0
        if self.setpoint is not None and now >= self._next_sp:
            n, e, d = self.setpoint
            self.conn.mav.set_position_target_local_ned_send(
                0, SYSID, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x0DF8, n, e, d, 0, 0, 0, 0, 0, 0,
                0, 0)
            self._next_sp = now + 0.05
        select.select([self.conn.port], [], [], timeout_s)
        while (m := self.conn.recv_match(blocking=False)) is not None:
            if m.get_srcSystem() != SYSID:
                continue
            kind = m.get_type()
            self.last[kind] = m
            if kind == "ATTITUDE":
                self.att_ms = m.time_boot_ms
            elif kind == "STATUSTEXT":
                self.texts.append((m.text, self.att_ms))
            elif kind == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.states.add(m.system_status)
                mode = mode_of(m.custom_mode)
                if not self.modes or self.modes[-1] != mode:
                    self.modes.append(mode)
            elif kind == "SYS_STATUS":
                self.motors_unhealthy |= not (m.onboard_control_sensors_health
                                              & mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
            elif kind == "COMMAND_ACK":
                self.acks.append((m, self.att_ms))
            elif kind == "PARAM_VALUE":
                self.params[m.param_id] = m.param_value if m.param_type != \
                    mavlink.MAV_PARAM_TYPE_INT32 else struct.unpack(
                        "<i", struct.pack("<f", m.param_value))[0]

    def wait(self, cond: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > deadline:
                self.v.check_alive()
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what}; "
                                     f"modes {self.modes[-4:]}, texts {self.texts[-10:]}")
            self.pump()

    def sleep(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.pump()

    def mode(self) -> tuple[int, int]:
        hb = self.last.get("HEARTBEAT")
        return mode_of(hb.custom_mode) if hb is not None else (0, 0)

    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return hb is not None and bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def pos(self) -> tuple[float, float, float]:
        p = self.last["LOCAL_POSITION_NED"]
        return (p.x, p.y, p.z)

    def text_at(self, text: str) -> int | None:
        return next((ms for t, ms in self.texts if text in t), None)

    def command(self, cmd: int, *params: float, timeout_s: float = 10.0) -> tuple[int, int]:
        """(MAV_RESULT, the last ATTITUDE time_boot_ms before the ACK arrived)."""
        p = [*params, *([0.0] * (7 - len(params)))]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.acks.clear()
            self.conn.mav.command_long_send(SYSID, 1, cmd, 0, *p)
            resend = time.monotonic() + 1.0
            while time.monotonic() < min(resend, deadline):
                self.pump()
                for a, ms in self.acks:
                    if a.command == cmd:
                        return int(a.result), ms
        raise AssertionError(f"no COMMAND_ACK for {cmd}")

    def accept(self, cmd: int, *params: float) -> int:
        result, ms = self.command(cmd, *params)
        assert result == mavlink.MAV_RESULT_ACCEPTED, (cmd, params, result, self.texts[-8:])
        return ms

    def set_param(self, name: str, value: float) -> None:
        if name in INT_PARAMS:
            wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
            ptype = mavlink.MAV_PARAM_TYPE_INT32
        else:
            wire, ptype = float(value), mavlink.MAV_PARAM_TYPE_REAL32
        self.params.pop(name, None)
        deadline = time.monotonic() + 10.0
        while name not in self.params and time.monotonic() < deadline:
            self.conn.mav.param_set_send(SYSID, 1, name.encode(), wire, ptype)
            self.sleep(0.3)
        assert math.isclose(self.params.get(name, math.nan), value, rel_tol=1e-6), name

    def reset_record(self) -> None:
        self.texts.clear()
        self.modes = [self.mode()]
        self.states.clear()
        self.motors_unhealthy = False

    def close(self) -> None:
        self.conn.close()


@pytest.fixture(scope="module")
def client() -> Iterator[Client]:
    with SitlVehicle() as v:
        c = Client(v)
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
def test_rotor_lost_in_offboard_hover_lands_on_three(client: Client, rotor: int) -> None:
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
