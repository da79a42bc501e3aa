"""The commander's sequence against a minimal in-test PX4 stand-in over real loopback UDP.

``FakePx4`` speaks just enough PX4 (heartbeat with custom modes, SYS_STATUS, LOCAL_POSITION_NED,
EXTENDED_SYS_STATE, COMMAND_ACK for arm/takeoff/mode/land, OFFBOARD only with a live stream and
a 0.5 s offboard-loss failsafe to HOLD) with kinematic motion, so the phase logic, the tlog and
the Ctrl-C/link-loss paths are tested without the real SITL (tests/integration does that).
"""

from __future__ import annotations

import _thread
import io
import math
import os
import socket
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from tests.ports import free_port
from tools.fly.commander import Commander, FlyOptions
from tools.fly.link import LinkError, open_connection
from tools.fly.plan import TrajectorySpec, YawMode, resolve
from tools.fly.px4 import Px4Mode
from tools.fly.report import to_json
from tools.fly.urls import parse_url


class FakePx4:
    """A kinematic PX4 look-alike sending to 127.0.0.1:``port``."""

    def __init__(self, port: int, *, reject_offboard: bool = False) -> None:
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                               source_component=1, dialect="common")
        self.mode = Px4Mode.HOLD
        self.armed = False
        self.pos = [0.0, 0.0, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.target_d = 0.0
        self.sp: Any = None
        self.sp_time = 0.0
        self.mute = False             # simulate a dead downlink
        self.ever_offboard = False
        self.reject_offboard = reject_offboard
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> FakePx4:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.conn.close()

    def _ack(self, msg: Any, result: int) -> None:
        self.conn.mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(),
                                       msg.get_srcComponent())

    def _command(self, msg: Any) -> None:
        c = msg.command
        if c == 400:
            self.armed = msg.param1 == 1
            self._ack(msg, 0)
        elif c == 22:
            self.mode, self.target_d = Px4Mode.TAKEOFF, -1.0
            self._ack(msg, 0)
        elif c == 21:
            self.mode = Px4Mode.LAND
            self._ack(msg, 0)
        elif c == 176:
            mode = next(m for m in Px4Mode if m.value == (int(msg.param2), int(msg.param3)))
            live = time.monotonic() - self.sp_time < 0.5
            if mode is Px4Mode.OFFBOARD and (not live or self.reject_offboard):
                self._ack(msg, 1)
                return
            self.mode = mode
            self.ever_offboard |= mode is Px4Mode.OFFBOARD
            self._ack(msg, 0)
        else:
            self._ack(msg, 0)

    def _step(self, dt: float) -> None:
        now = time.monotonic()
        if self.mode is Px4Mode.OFFBOARD and now - self.sp_time > 0.5:
            self.mode = Px4Mode.HOLD                       # offboard-loss failsafe
        if self.mode is Px4Mode.OFFBOARD and self.sp is not None:
            self.pos = [self.sp.x, self.sp.y, self.sp.z]
            self.vel = [self.sp.vx, self.sp.vy, self.sp.vz]
            return
        vz = 0.0
        if self.mode is Px4Mode.TAKEOFF:
            vz = -1.5 if self.pos[2] > self.target_d + 0.02 else 0.0
            if vz == 0.0:
                self.mode = Px4Mode.HOLD
        elif self.mode is Px4Mode.LAND and self.armed:
            vz = 1.5 if self.pos[2] < 0.0 else 0.0
            if self.pos[2] >= 0.0:
                self.pos[2] = 0.0
                self.armed = False
        self.pos[2] = min(self.pos[2] + vz * dt, 0.0)
        self.vel = [0.0, 0.0, vz]

    def _run(self) -> None:
        mav = self.conn.mav
        t0 = time.monotonic()
        k = 0
        while not self.stop.is_set():
            while (msg := self.conn.recv_match(blocking=False)) is not None:
                name = msg.get_type()
                if name == "COMMAND_LONG":
                    self._command(msg)
                elif name == "SET_POSITION_TARGET_LOCAL_NED":
                    self.sp, self.sp_time = msg, time.monotonic()
            self._step(0.01)
            t_ms = int((time.monotonic() - t0) * 1000)
            if not self.mute:
                if k % 100 == 0:
                    main, sub = self.mode.value
                    mav.heartbeat_send(2, 12, 1 | (128 if self.armed else 0) | 4 | 8 | 16,
                                       (sub << 24) | (main << 16), 4 if self.armed else 3)
                if k % 20 == 0:
                    mav.sys_status_send(0x10000027, 0x10000027, 0x10000027, 500, 12000, -1, -1,
                                        0, 0, 0, 0, 0, 0)
                    mav.extended_sys_state_send(0, 2 if self.pos[2] < -0.05 else 1)
                if k % 2 == 0:
                    mav.local_position_ned_send(t_ms, *self.pos, *self.vel)
                if k % 10 == 0:
                    mav.attitude_send(t_ms, 0, 0, 0.0, 0, 0, 0)
            k += 1
            time.sleep(0.01)


def _fly(port: int, name: str, tmp_path: Path, **kw: Any) -> Commander:
    shape = resolve(TrajectorySpec(name, duration_s=kw.pop("duration_s", 3.0), ramp_s=0.5))
    opts = FlyOptions(parse_url(f"udpin:127.0.0.1:{port}"), tlog=tmp_path / "f.tlog",
                      heartbeat_timeout_s=10.0, progress=False, takeoff_alt_m=1.0, **kw)
    # (not an unclosed open(os.devnull): its finalizer runs Python code (a ResourceWarning)
    # whenever the collector frees it, and a Ctrl-C arriving then was lost inside it)
    return Commander(shape, YawMode.HOLD, opts, out=io.StringIO())


def test_full_sequence_records_tlog_and_tracks(tmp_path: Path) -> None:
    port = free_port()
    cmdr = _fly(port, "circle", tmp_path)
    with FakePx4(port) as fake:
        result = cmdr.run()
    assert result.ok, result.reason
    assert fake.ever_offboard and not fake.armed and fake.mode is Px4Mode.LAND
    names = [p for p, _ in result.phases]
    assert names == ["connect", "health", "arm", "takeoff", "offboard", "track", "hold", "land"]
    assert result.error.samples > 20
    assert result.error.max_error_m < 0.5           # the fake follows setpoints exactly
    doc = to_json(result)
    assert doc["ok"] is True and doc["rmse_m"] is not None
    from tools.logs.reader import read_tlog
    log = read_tlog(tmp_path / "f.tlog")
    counts = log.counts
    assert counts.get("SET_POSITION_TARGET_LOCAL_NED", 0) > 50
    assert counts.get("LOCAL_POSITION_NED", 0) > 50


def test_offboard_refused_lands_and_reports(tmp_path: Path) -> None:
    port = free_port()
    cmdr = _fly(port, "hover", tmp_path)
    with FakePx4(port, reject_offboard=True) as fake:
        result = cmdr.run()
    assert not result.ok and "OFFBOARD" in result.reason
    assert not fake.armed


def test_ctrl_c_during_tracking_holds_and_lands(tmp_path: Path) -> None:
    port = free_port()
    cmdr = _fly(port, "circle", tmp_path, duration_s=30.0)
    with FakePx4(port) as fake:
        def interrupt() -> None:
            deadline = time.monotonic() + 30.0
            while fake.mode is not Px4Mode.OFFBOARD and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(0.5)
            _thread.interrupt_main()
        threading.Thread(target=interrupt, daemon=True).start()
        result = cmdr.run()
    assert result.reason.startswith("interrupted")
    assert not fake.armed and fake.pos[2] == 0.0
    assert not cmdr.streamer.running


def test_link_loss_stops_the_stream_and_vehicle_failsafe_holds(tmp_path: Path) -> None:
    port = free_port()
    cmdr = _fly(port, "circle", tmp_path, duration_s=30.0, link_loss_s=1.0)
    with FakePx4(port) as fake:
        def cut() -> None:
            deadline = time.monotonic() + 30.0
            while fake.mode is not Px4Mode.OFFBOARD and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(0.5)
            fake.mute = True
            while fake.mode is Px4Mode.OFFBOARD and time.monotonic() < deadline + 30:
                time.sleep(0.05)
            time.sleep(1.0)
            fake.mute = False                       # the link comes back: commander lands
        threading.Thread(target=cut, daemon=True).start()
        result = cmdr.run()
    assert not result.ok and "link lost" in result.reason
    assert fake.mode in (Px4Mode.LAND, Px4Mode.HOLD)
    assert not fake.armed and math.isclose(fake.pos[2], 0.0)


def test_a_udpin_port_another_program_listens_on_is_refused() -> None:
    """pymavlink's udpin binds with SO_REUSEADDR: without the check a second commander on a
    port would share it with the listener already there and see its vehicle's telemetry."""
    port = free_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
        other.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)   # as pymavlink does
        other.bind(("127.0.0.1", port))
        with pytest.raises(LinkError, match="another program listens"):
            open_connection(parse_url(f"udpin:127.0.0.1:{port}"), 255, 190)
    conn = open_connection(parse_url(f"udpin:127.0.0.1:{port}"), 255, 190)   # free again
    conn.close()
