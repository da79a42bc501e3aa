"""The MAVLink link to one vehicle: pymavlink connection, receiver thread, telemetry, commands.

One receiver thread reads every message, writes it to the tlog, updates ``Telemetry``, hands
it to the ``taps`` (callables ``tap(msg, t_rx_s)``, e.g. a router) and sends our heartbeat at
1 Hz (a GCS's by default; ``heartbeat`` sets MAV_TYPE and MAV_AUTOPILOT). All sends go
through ``send`` (one lock: pymavlink's sequence counter and the tlog are shared), so the
setpoint streamer thread and the main thread can both send. The tlog holds both directions
(8-byte big-endian microseconds since the epoch + frame), like MAVProxy's.
"""

from __future__ import annotations

import errno
import math
import os
import queue
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from flightcore.errors import FlightcoreError
from tools.fly import px4
from tools.fly.px4 import Cmd, Px4Mode, Result
from tools.fly.urls import Endpoint, Transport

NAN = float("nan")


class LinkError(FlightcoreError):
    """The vehicle did not answer or refused (a flight failure the user can act on)."""


class ClockSample(NamedTuple):
    """One TIMESYNC round trip: our receipt time [s, monotonic], round trip [s], and
    vehicle clock minus ours [s] (midpoint estimate)."""

    t_s: float
    rtt_s: float
    offset_s: float


class PosSample(NamedTuple):
    """LOCAL_POSITION_NED as received: receipt time [s, monotonic], vehicle time [s], NED [m]."""

    t_rx_s: float
    t_boot_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]


@dataclass
class Telemetry:
    """Latest vehicle state, written by the receiver thread (read under ``lock``)."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    sysid: int = 0
    compid: int = 0
    last_rx_s: float = 0.0
    heartbeats: int = 0
    base_mode: int = 0
    custom_mode: int = 0
    latest: dict[str, tuple[Any, float]] = field(default_factory=dict)
    recording: list[PosSample] | None = None
    targets: list[PosSample] | None = None     # POSITION_TARGET_LOCAL_NED while recording
    reached: set[int] = field(default_factory=set)
    clock: list[ClockSample] = field(default_factory=list)

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & px4.MAV_MODE_FLAG_ARMED)

    @property
    def mode(self) -> Px4Mode | None:
        return Px4Mode.from_custom(self.custom_mode)

    def get(self, name: str) -> Any | None:
        item = self.latest.get(name)
        return None if item is None else item[0]


class Link:
    """A connection to one PX4-like vehicle at ``endpoint`` as GCS ``sysid``/``compid``:
    the first autopilot heard, or the one with system id ``target_sysid`` (a shared link)."""

    def __init__(self, endpoint: Endpoint, *, sysid: int = 255, compid: int = 190,
                 tlog: Path | None = None, target_sysid: int | None = None,
                 heartbeat: tuple[int, int] = (px4.MAV_TYPE_GCS, px4.MAV_AUTOPILOT_INVALID)
                 ) -> None:
        self.endpoint = endpoint
        self.sysid, self.compid = sysid, compid
        self.target_sysid = target_sysid
        self.heartbeat_type = heartbeat
        self.taps: list[Callable[[Any, float], None]] = []
        self.tel = Telemetry()
        self.acks: queue.Queue[Any] = queue.Queue()
        self.mission_rx: queue.Queue[Any] = queue.Queue()
        self._send_lock = threading.Lock()
        self._log_lock = threading.Lock()
        self._tlog_path = tlog
        self._tlog: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.conn: Any = None
        self.rx_errors = 0
        self.poll_hook: Callable[[], None] | None = None   # run by every wait (may raise)

    # -- lifecycle -------------------------------------------------------------------------
    def open(self) -> None:
        """Open the connection and start the receiver thread; raises LinkError on failure."""
        self.conn = open_connection(self.endpoint, self.sysid, self.compid)
        if self._tlog_path is not None:
            self._tlog_path.parent.mkdir(parents=True, exist_ok=True)
            self._tlog = self._tlog_path.open("wb")
        self.conn.mav.set_send_callback(self._log_sent)
        self._thread = threading.Thread(target=self._rx_loop, name="fly-rx", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.conn is not None:
            self.conn.close()
        with self._log_lock:
            if self._tlog is not None:
                self._tlog.close()
                self._tlog = None

    # -- receive ---------------------------------------------------------------------------
    def _log(self, buf: bytes) -> None:
        with self._log_lock:
            if self._tlog is not None:
                self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(buf))

    def _log_sent(self, msg: Any, *_: Any, **__: Any) -> None:
        self._log(msg.get_msgbuf())

    def _rx_loop(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 1.0
                self._heartbeat()
                if self.tel.sysid:
                    self._timesync_request()
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, ValueError, struct.error):
                self.rx_errors += 1
                time.sleep(0.05)
                continue
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            self._log(msg.get_msgbuf())
            now = time.monotonic()
            self._on_message(msg, now)
            for tap in self.taps:
                tap(msg, now)

    def _heartbeat(self) -> None:
        try:
            self.send("heartbeat_send", *self.heartbeat_type, 0, 0, 4)   # MAV_STATE_ACTIVE
        except OSError:
            self.rx_errors += 1

    def _timesync_request(self) -> None:
        """TIMESYNC with tc1 = 0: the vehicle answers with its clock (PX4: boot time, ns)."""
        try:
            self.send("timesync_send", 0, time.monotonic_ns())
        except OSError:
            self.rx_errors += 1

    def _on_timesync(self, msg: Any, now: float) -> None:
        if msg.tc1 == 0:
            return
        sent = msg.ts1 / 1e9
        rtt = now - sent
        if 0.0 <= rtt < 1.0:
            self.tel.clock.append(ClockSample(now, rtt, msg.tc1 / 1e9 - (sent + now) / 2.0))

    def _on_message(self, msg: Any, now: float) -> None:
        name = msg.get_type()
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        tel = self.tel
        with tel.lock:
            if tel.sysid == 0:
                if (name != "HEARTBEAT" or msg.autopilot == px4.MAV_AUTOPILOT_INVALID
                        or msg.type == px4.MAV_TYPE_GCS
                        or (src, comp) == (self.sysid, self.compid)
                        or self.target_sysid not in (None, src)):
                    return
                tel.sysid, tel.compid = src, comp
            if src != tel.sysid or comp != tel.compid:
                return
            tel.last_rx_s = now
            tel.latest[name] = (msg, now)
            if name == "HEARTBEAT":
                tel.heartbeats += 1
                tel.base_mode, tel.custom_mode = msg.base_mode, msg.custom_mode
            elif name == "LOCAL_POSITION_NED" and tel.recording is not None:
                tel.recording.append(PosSample(now, msg.time_boot_ms / 1000.0,
                                               (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz)))
            elif name == "POSITION_TARGET_LOCAL_NED" and tel.targets is not None:
                tel.targets.append(PosSample(now, msg.time_boot_ms / 1000.0,
                                             (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz)))
            elif name == "TIMESYNC":
                self._on_timesync(msg, now)
            elif name == "MISSION_ITEM_REACHED":
                tel.reached.add(msg.seq)
        if name == "COMMAND_ACK" and msg.target_system in (0, self.sysid) \
                and msg.target_component in (0, self.compid):
            self.acks.put(msg)
        elif name in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"):
            self.mission_rx.put(msg)

    # -- send ------------------------------------------------------------------------------
    def send(self, method: str, *args: Any) -> None:
        """Call ``conn.mav.<method>(*args)`` under the send lock."""
        with self._send_lock:
            getattr(self.conn.mav, method)(*args)

    def send_raw(self, buf: bytes) -> None:
        """Write an already encoded MAVLink frame (forwarded traffic) and log it."""
        with self._send_lock:
            self.conn.write(buf)
        self._log(buf)

    @property
    def target(self) -> tuple[int, int]:
        return self.tel.sysid, self.tel.compid

    def age_s(self) -> float:
        """Seconds since the last message from the vehicle (inf before the first)."""
        t = self.tel.last_rx_s
        return math.inf if t == 0.0 else time.monotonic() - t

    def wait_for(self, cond: Callable[[], bool], timeout_s: float, poll_s: float = 0.02) -> bool:
        """Poll ``cond`` until true or ``timeout_s`` [s] passes."""
        end = time.monotonic() + timeout_s
        while True:
            if self.poll_hook is not None:
                self.poll_hook()
            if cond():
                return True
            if time.monotonic() >= end:
                return False
            time.sleep(poll_s)

    def command(self, cmd: Cmd, *params: float, retries: int = 4, timeout_s: float = 0.7,
                check: bool = True, what: str = "") -> Result | None:
        """COMMAND_LONG with retries until a COMMAND_ACK; returns the result (None: no answer).

        With ``check`` a missing or negative answer raises LinkError.
        """
        p = [*params, *([NAN] * (7 - len(params)))]
        sysid, compid = self.target
        while not self.acks.empty():
            self.acks.get_nowait()
        result: Result | None = None
        for attempt in range(retries):
            if self.poll_hook is not None:
                self.poll_hook()
            self.send("command_long_send", sysid, compid, int(cmd), attempt, *p)
            end = time.monotonic() + timeout_s
            while (left := end - time.monotonic()) > 0:
                try:
                    ack = self.acks.get(timeout=left)
                except queue.Empty:
                    break
                if ack.command != int(cmd):
                    continue
                result = _result(ack.result)
                if result is Result.IN_PROGRESS:
                    end = time.monotonic() + 5.0
                    continue
                break
            if result is not None:
                break
        if check and result is None:
            raise LinkError(f"no COMMAND_ACK for {what or cmd.name} after {retries} tries")
        if check and result is not Result.ACCEPTED:
            name = result.name if result is not None else "?"
            raise LinkError(f"vehicle refused {what or cmd.name}: {name}")
        return result

    def command_nowait(self, cmd: Cmd, *params: float) -> None:
        p = [*params, *([NAN] * (7 - len(params)))]
        self.send("command_long_send", *self.target, int(cmd), 0, *p)

    def set_mode(self, mode: Px4Mode, *, confirm_s: float = 0.0, check: bool = True) -> bool:
        """DO_SET_MODE to ``mode``; True when ACCEPTED (PX4 has switched when it ACKs).

        With ``confirm_s`` > 0 also wait until the heartbeat shows the mode (heartbeats come at
        1 Hz, so this costs up to a second; the flight loops check the mode themselves).
        """
        main, sub = mode.value
        base = px4.MAV_MODE_FLAG_CUSTOM | (px4.MAV_MODE_FLAG_ARMED if self.tel.armed else 0)
        res = self.command(Cmd.DO_SET_MODE, base, main, sub, check=check,
                           what=f"{mode.name} (DO_SET_MODE {main}/{sub})")
        if res is not Result.ACCEPTED and not check:
            return False
        if confirm_s <= 0.0:
            return True
        ok = self.wait_for(lambda: self.tel.mode is mode, confirm_s)
        if check and not ok:
            raise LinkError(f"vehicle did not enter {mode.name} within {confirm_s:g} s "
                            f"(heartbeat shows {self.mode_name()})")
        return ok

    def mode_name(self) -> str:
        m = self.tel.mode
        return m.name if m is not None else f"custom_mode {self.tel.custom_mode:#x}"

    def request_interval(self, msg_id: int, hz: float) -> None:
        """SET_MESSAGE_INTERVAL without waiting (vehicles that ignore it are fine)."""
        self.command_nowait(Cmd.SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz, 0, 0, 0, 0, 0)

    def send_setpoint(self, t_boot_ms: int, pos: tuple[float, float, float],
                      vel: tuple[float, float, float], acc: tuple[float, float, float],
                      yaw: float, yaw_rate: float) -> None:
        self.send("set_position_target_local_ned_send", t_boot_ms & 0xFFFFFFFF, *self.target,
                  px4.FRAME_LOCAL_NED, px4.TYPE_MASK_PVA_YAW_RATE, *pos, *vel, *acc, yaw,
                  yaw_rate)


def open_connection(ep: Endpoint, sysid: int, compid: int) -> Any:
    """A pymavlink connection to ``ep`` sending as ``sysid``/``compid``; LinkError on failure."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    if ep.transport is Transport.UDP_IN:
        _refuse_a_shared_port(ep)
    try:
        kwargs: dict[str, Any] = {"source_system": sysid, "source_component": compid,
                                  "dialect": "common"}
        if ep.transport is Transport.SERIAL:
            kwargs["baud"] = ep.baud
        if ep.transport is Transport.TCP:
            kwargs["retries"] = 0
        return mavutil.mavlink_connection(ep.pymavlink_device, **kwargs)
    except OSError as exc:
        raise LinkError(f"cannot open {ep}: {exc.strerror or exc}") from None


def _refuse_a_shared_port(ep: Endpoint) -> None:
    """LinkError when another program listens on ``ep``'s UDP port. pymavlink binds a udpin
    port with SO_REUSEADDR, so a second listener would not fail: the two would share the
    port and each see part of (or another vehicle's) telemetry. Checked by binding without
    SO_REUSEADDR; any other bind error is left to pymavlink's own open, which reports it."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind((ep.host, ep.port))
        except OSError as exc:
            if exc.errno != errno.EADDRINUSE:
                return
            raise LinkError(f"cannot open {ep}: {exc.strerror or exc} (another program "
                            "listens on this port; two listeners would share its "
                            "messages)") from None


def _result(value: int) -> Result:
    try:
        return Result(value)
    except ValueError:
        return Result.FAILED
