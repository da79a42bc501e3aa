"""A pymavlink GCS client on a vehicle's API link, for tests that fly ``flightcore sitl`` into
its failsafes (no tests here).

It keeps its own periodic traffic going while it waits (GCS HEARTBEAT at 1 Hz, offboard
position setpoints at 20 Hz when ``setpoint`` is set) and records what the vehicle says, each
STATUSTEXT and COMMAND_ACK with the vehicle time it arrived at (the last ATTITUDE
``time_boot_ms`` before it). Every wait is bounded.
"""

from __future__ import annotations

import math
import select
import struct
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from tests.integration.sitl_harness import LOCALHOST, SitlVehicle

mavlink = mavutil.mavlink
SYSID = 1
MAIN_AUTO, MAIN_OFFBOARD, MAIN_TERMINATION = 4, 6, 10
SUB_LOITER, SUB_RTL, SUB_LAND = 3, 5, 6
HOLD, RTL, LAND = (MAIN_AUTO, SUB_LOITER), (MAIN_AUTO, SUB_RTL), (MAIN_AUTO, SUB_LAND)
OFFBOARD, TERMINATION = (MAIN_OFFBOARD, 0), (MAIN_TERMINATION, 0)


def mode_of(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom mode (sub only for AUTO)."""
    main = (custom_mode >> 16) & 0xFF
    return main, (custom_mode >> 24) & 0xFF if main == MAIN_AUTO else 0


class GcsClient:
    """API-link client of ``vehicle``; ``int_params`` are the INT32 parameters it sets."""

    def __init__(self, vehicle: SitlVehicle, int_params: frozenset[str] = frozenset()) -> None:
        self.v = vehicle
        self.int_params = int_params
        self.conn = mavutil.mavlink_connection(f"udpin:{LOCALHOST}:{vehicle.ports.api_remote}",
                                               source_system=255, source_component=190,
                                               dialect="common")
        self.last: dict[str, Any] = {}
        self.texts: list[str] = []
        self.text_ms: list[int] = []                  # vehicle time of each of ``texts``
        self.modes: list[tuple[int, int]] = []        # every mode HEARTBEAT showed, in order
        self.states: set[int] = set()                 # every HEARTBEAT system_status
        self.motors_unhealthy = False                 # SYS_STATUS motor outputs ever unhealthy
        self.acks: list[tuple[Any, int]] = []         # (COMMAND_ACK, vehicle time)
        self.params: dict[str, float] = {}
        self.heartbeats = True
        self.setpoint: tuple[float, float, float] | None = None
        self.att_ms = 0                               # last ATTITUDE time_boot_ms
        self._next_hb = self._next_sp = 0.0
        self.last_hb_sent = -math.inf                 # time.monotonic of the last HEARTBEAT

    # ------------------------------------------------------------ receive and keep sending
    def pump(self, timeout_s: float = 0.02) -> None:
        now = time.monotonic()
        if self.heartbeats and now >= self._next_hb:
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                         0, 0, mavlink.MAV_STATE_ACTIVE)
            self._next_hb = now + 1.0
            self.last_hb_sent = now
        if self.setpoint is not None and now >= self._next_sp:
            n, e, d = self.setpoint
            self.conn.mav.set_position_target_local_ned_send(
                0, SYSID, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x0DF8, n, e, d, 0, 0, 0, 0, 0, 0,
                0, 0)
            self._next_sp = now + 0.05
        select.select([self.conn.port], [], [], timeout_s)
        while (m := self.conn.recv_match(blocking=False)) is not None:
            if m.get_srcSystem() == SYSID:
                self._record(m)

    def _record(self, m: Any) -> None:
        kind = m.get_type()
        self.last[kind] = m
        if kind == "ATTITUDE":
            self.att_ms = m.time_boot_ms
        elif kind == "STATUSTEXT":
            self.texts.append(m.text)
            self.text_ms.append(self.att_ms)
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
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what}; modes "
                                     f"{self.modes[-4:]}, texts {self.texts[-12:]}")
            self.pump()

    def sleep(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.pump()

    # ------------------------------------------------------------ state
    def mode(self) -> tuple[int, int]:
        hb = self.last.get("HEARTBEAT")
        return mode_of(hb.custom_mode) if hb is not None else (0, 0)

    def system_status(self) -> int:
        return int(self.last["HEARTBEAT"].system_status)

    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return hb is not None and bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def pos(self) -> tuple[float, float, float]:
        p = self.last["LOCAL_POSITION_NED"]
        return (p.x, p.y, p.z)

    def said(self, text: str) -> bool:
        return any(text in t for t in self.texts)

    def text_at(self, text: str) -> int | None:
        """Vehicle time [ms] of the first STATUSTEXT containing ``text`` (None: not yet)."""
        return next((ms for t, ms in zip(self.texts, self.text_ms, strict=True) if text in t),
                    None)

    def wait_text(self, text: str, timeout_s: float) -> None:
        self.wait(lambda: self.said(text), timeout_s, f"STATUSTEXT {text!r}")

    def wait_mode(self, mode: tuple[int, int], timeout_s: float) -> None:
        self.wait(lambda: self.mode() == mode, timeout_s, f"mode {mode}")

    def wait_seen(self, mode: tuple[int, int], timeout_s: float) -> None:
        """Wait until HEARTBEAT has shown ``mode`` (now or since the last ``wait_seen``)."""
        self.wait(lambda: mode in self.modes, timeout_s, f"mode {mode} seen")
        del self.modes[:self.modes.index(mode)]

    def reset_record(self) -> None:
        """Forget what was said and shown so far (the current mode stays)."""
        self.texts.clear()
        self.text_ms.clear()
        self.modes = [self.mode()]
        self.states.clear()
        self.motors_unhealthy = False

    # ------------------------------------------------------------ send
    def command_at(self, cmd: int, *params: float, timeout_s: float = 10.0) -> tuple[int, int]:
        """COMMAND_LONG, resent each second until its ACK: (MAV_RESULT, the vehicle time the
        ACK arrived at)."""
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

    def command(self, cmd: int, *params: float, timeout_s: float = 10.0) -> int:
        return self.command_at(cmd, *params, timeout_s=timeout_s)[0]

    def accept(self, cmd: int, *params: float) -> int:
        """The command must be accepted; returns the vehicle time of its ACK [ms]."""
        result, ms = self.command_at(cmd, *params)
        assert result == mavlink.MAV_RESULT_ACCEPTED, (cmd, params, result, self.texts[-8:])
        return ms

    def set_param(self, name: str, value: float) -> None:
        """PARAM_SET as MAVSDK does it (INT32 bytewise), until PARAM_VALUE echoes it."""
        if name in self.int_params:
            wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
            ptype = mavlink.MAV_PARAM_TYPE_INT32
        else:
            wire, ptype = float(value), mavlink.MAV_PARAM_TYPE_REAL32
        self.params.pop(name, None)
        deadline = time.monotonic() + 10.0
        while name not in self.params and time.monotonic() < deadline:
            self.conn.mav.param_set_send(SYSID, 1, name.encode(), wire, ptype)
            self.sleep(0.3)
        assert math.isclose(self.params.get(name, math.nan), value, rel_tol=1e-6), \
            (name, value, self.params.get(name))

    def set_mode(self, main: int, sub: int = 0) -> int:
        return self.command(mavlink.MAV_CMD_DO_SET_MODE,
                            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def close(self) -> None:
        self.conn.close()
