"""``flightcore companion`` in front of ``flightcore sitl`` (the autopilot) over real links.

The autopilot link is flown over UDP directly, and over TCP and a serial pseudo-terminal through
socat (started here; TCP/PTY on our side, UDP to the vehicle), so all three link kinds carry the
real traffic. MAVProxy on the GCS link sees the autopilot and our component through the router
and takes over (HOLD, then LAND); a GCS switching off the estimate streams and a cut autopilot
link end with the autopilot holding on its own (PX4 offboard-loss failsafe), checked on the
vehicle's own GCS link by an independent listener.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from bridge.realtime import RT_PRIORITY_CLIENT, set_fifo
from tests.conftest import REPO, require_tool
from tests.integration.sitl_harness import (
    LOCALHOST,
    SitlVehicle,
    mavproxy_path,
)
from tests.integration.test_fly_sitl import Monitor, vehicle
from tests.ports import distinct_free_ports

pytestmark = pytest.mark.slow
DATA = REPO / "tests" / "data"
HOLD = (4 << 16) | (3 << 24)
OFFBOARD = 6 << 16
LAND = (4 << 16) | (6 << 24)
# --estimate-timeout 0.8: a loaded 2-core machine stalls for 0.3 s at times; --realtime: the
# companion's loop, like the vehicle's (tests.integration.test_fly_sitl.vehicle), at SCHED_FIFO
FLIGHT = ["--takeoff-alt", "1.5", "--descent-speed", "3", "--timeout", "20", "--no-progress",
          "--estimate-timeout", "0.8", "--realtime"]


@contextlib.contextmanager
def socat(*addresses: str) -> Iterator[subprocess.Popen[bytes]]:
    """A socat relay between two addresses (killed on exit). It stands in for a kernel
    serial or network link, so it runs at the companion's SCHED_FIFO priority where
    permitted: a busy machine must not delay it more than it delays the two ends."""
    exe = shutil.which("socat")
    require_tool(exe is not None, "socat")
    assert exe is not None
    proc = subprocess.Popen([exe, *addresses], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    set_fifo(RT_PRIORITY_CLIENT, proc.pid)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(5.0)


def _wait_for(cond: object, timeout_s: float, what: str, c: Companion | None = None) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():   # type: ignore[operator]
            return
        time.sleep(0.05)
    seen = "" if c is None else "\ncompanion stderr:\n" + "".join(c.err[-40:])
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}{seen}")


def _offboard_loss_holds(mon: Monitor) -> None:
    """COM_OBL_RC_ACT 5 (Hold): the offboard-loss action an operator sets for a companion
    (PX4's default without RC is NAV_RCL_ACT's Return). PARAM_SET on the vehicle's GCS link
    through the listener's own connection (the link keeps its first partner), INT32 sent
    bytewise as PX4 expects; the HOLD asserted later shows it took."""
    import struct
    _wait_for(lambda: mon.armed is not None, 20.0, "the vehicle's heartbeat")
    value = struct.unpack("<f", struct.pack("<i", 5))[0]
    for _ in range(3):
        mon.conn.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", value, 6)   # MAV_PARAM_TYPE_INT32
        time.sleep(0.2)


def _after(modes: list[int], first: int, then: int) -> bool:
    """``then`` shows in the heartbeat's mode history after ``first`` did."""
    return first in modes and then in modes[modes.index(first) + 1:]


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "tools.cli", "companion", *args, *FLIGHT]


class Companion:
    """A ``flightcore companion --json`` subprocess with its stderr collected."""

    def __init__(self, args: list[str]) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONFAULTHANDLER="1")
        self.proc = subprocess.Popen(_cli(*args, "--json"), cwd=REPO, text=True, env=env,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        self.err: list[str] = []
        self._t = threading.Thread(target=self._drain, daemon=True)
        self._t.start()

    def _drain(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.err.append(line)

    def saw(self, text: str) -> bool:
        return any(text in line for line in list(self.err))

    def result(self, timeout_s: float) -> tuple[int, dict[str, object]]:
        try:
            out, _ = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.send_signal(signal.SIGABRT)
            out, _ = self.proc.communicate(timeout=10)
            raise AssertionError("companion hung:\n" + "".join(self.err[-60:])) from None
        self._t.join(2.0)
        try:
            return self.proc.returncode, json.loads(out)
        except ValueError:
            raise AssertionError(f"no JSON (exit {self.proc.returncode}):\n{out}\n"
                                 + "".join(self.err[-60:])) from None

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5.0)


def _check_flight(code: int, doc: dict[str, object], err: str) -> None:
    assert code == 0 and doc["ok"] is True and doc["landed"] is True, f"{doc}\n{err}"
    assert doc["stop"] is None and doc["setpoints_sent"] > 100
    assert doc["rmse_m"] < 0.5, doc["rmse_m"]       # metres, unrounded; loaded-machine margin
    assert isinstance(doc["latency_p50_ms"], float) and doc["latency_p50_ms"] < 500.0


@contextlib.contextmanager
def _autopilot_url(link: str, v: SitlVehicle, tmp: Path) -> Iterator[str]:
    """The companion's --autopilot URL over ``link``: UDP straight to the vehicle, TCP and a
    serial pty through socat (TCP/PTY on our side, UDP to the vehicle)."""
    if link == "udp":
        yield f"udpin:{LOCALHOST}:{v.ports.api_remote}"
    elif link == "tcp":
        (port,) = distinct_free_ports(1)
        with socat(f"TCP-LISTEN:{port},bind={LOCALHOST},reuseaddr",
                   f"UDP:{LOCALHOST}:{v.ports.api}"):
            time.sleep(0.5)
            yield f"tcp:{LOCALHOST}:{port}"
    else:
        pty = tmp / "autopilot-tty"
        with socat(f"PTY,link={pty},raw,echo=0", f"UDP:{LOCALHOST}:{v.ports.api}"):
            _wait_for(pty.exists, 10.0, "the socat pty")
            yield f"serial:{pty}:921600"


TRAJECTORIES = {"helix": ["paper-helix", "--duration", "6"],
                "waypoints": [str(DATA / "waypoints.csv"), "--speed-scale", "2"]}


@pytest.mark.parametrize("trajectory", sorted(TRAJECTORIES))
@pytest.mark.parametrize("link", ["udp", "tcp", "serial"])
def test_companion_flies_over_each_link_kind(tmp_path: Path, link: str, trajectory: str) -> None:
    """The helix and a waypoint file, each over UDP, TCP and a serial pty; over UDP the tlog
    shows attitude setpoints only (our loop flies, not the vehicle's position loop)."""
    tlog = tmp_path / "companion.tlog"
    with vehicle() as (v, mon):
        with _autopilot_url(link, v, tmp_path) as url:
            c = Companion([*TRAJECTORIES[trajectory], "--autopilot", url, "--log", str(tlog)])
            code, doc = c.result(180)
        _check_flight(code, doc, "".join(c.err))
        assert OFFBOARD in mon.modes and mon.wait_down(15.0)
    from tools.logs.reader import read_tlog
    counts = read_tlog(tlog).counts
    assert counts["SET_ATTITUDE_TARGET"] > 200
    assert counts.get("SET_POSITION_TARGET_LOCAL_NED", 0) == 0


class MavProxy:
    """MAVProxy listening on the GCS link (commands piped into its stdin)."""

    def __init__(self, port: int) -> None:
        exe = mavproxy_path()
        assert exe is not None
        self.proc = subprocess.Popen([str(exe), f"--master=udpin:{LOCALHOST}:{port}",
                                      "--no-state"], cwd=REPO, text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, bufsize=1)
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def saw(self, text: str) -> bool:
        return any(text in line for line in list(self.lines))

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def close(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            assert self.proc.stdin is not None
            self.proc.stdin.close()
        try:
            self.proc.wait(5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5.0)


@pytest.mark.interop
def test_mavproxy_sees_both_through_the_router_and_takes_over(tmp_path: Path) -> None:
    require_tool(mavproxy_path() is not None, "MAVProxy 1.8.75 (mavproxy.py)")
    with vehicle() as (v, mon):
        (gcs_port,) = distinct_free_ports(1)
        mp = MavProxy(gcs_port)
        tlog = tmp_path / "takeover.tlog"
        c = Companion(["hover", "--duration", "120", "--autopilot",
                       f"udpin:{LOCALHOST}:{v.ports.api_remote}",
                       "--gcs", f"udpout:{LOCALHOST}:{gcs_port}", "--log", str(tlog)])
        try:
            # both components through the router, ids kept (MAVProxy shows only its primary
            # vehicle's STATUSTEXT; ours reach a GCS in the stale-estimate test)
            _wait_for(lambda: mp.saw("Detected vehicle 1:1 "), 30.0, "MAVProxy sees 1:1")
            _wait_for(lambda: mp.saw("Detected vehicle 1:191 "), 10.0, "MAVProxy sees 1:191")
            _wait_for(lambda: c.saw("fly: track:"), 60.0, "the companion tracking", c)
            _wait_for(lambda: mp.saw("OFFBOARD>"), 10.0, "MAVProxy shows OFFBOARD")
            mp.send("long DO_SET_MODE 1 4 3")    # the pilot takes over: HOLD
            _wait_for(lambda: c.saw("stopped streaming"), 10.0, "the companion to stop", c)
            _wait_for(lambda: _after(mon.modes, OFFBOARD, HOLD), 10.0, "HOLD on the vehicle")
            mp.send("long DO_SET_MODE 1 4 6")    # and lands it, still through the router
            _wait_for(lambda: _after(mon.modes, HOLD, LAND), 10.0, "LAND on the vehicle")
            assert mon.wait_down(40.0), "vehicle did not land and disarm"
            code, doc = c.result(60)
        finally:
            c.kill()
            mp.close()
    assert code == 1 and doc["ok"] is False, doc
    assert str(doc["stop"]).startswith("autopilot left OFFBOARD"), doc["stop"]
    assert doc["routed"]["to_autopilot"] > 0 and doc["routed"]["to_gcs"] > 100
    i_off = mon.modes.index(OFFBOARD)
    i_land = mon.modes.index(LAND, i_off)
    assert HOLD in mon.modes[i_off:i_land] and OFFBOARD not in mon.modes[i_off + 1:], mon.modes
    _assert_silent_after_stop(tlog)


def _assert_silent_after_stop(tlog: Path) -> None:
    """No SET_ATTITUDE_TARGET in our tlog after our 'stopped streaming' STATUSTEXT."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(tlog))
    stopped_at = None
    after = 0
    while (m := log.recv_match(type=["STATUSTEXT", "SET_ATTITUDE_TARGET"])) is not None:
        if m.get_type() == "STATUSTEXT" and m.get_srcComponent() == 191 \
                and "stopped streaming" in m.text:
            stopped_at = stopped_at or m._timestamp
        elif m.get_type() == "SET_ATTITUDE_TARGET" and stopped_at is not None:
            after += 1
    assert stopped_at is not None and after == 0, (stopped_at, after)


class Gcs:
    """A pymavlink ground station listening on the companion's GCS link."""

    def __init__(self, port: int) -> None:
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil
        self.conn = mavutil.mavlink_connection(f"udpin:{LOCALHOST}:{port}", source_system=255,
                                               source_component=190)
        self.seen: set[tuple[int, int]] = set()
        self.texts: list[str] = []
        self.pos: tuple[float, float, float] | None = None    # the autopilot's, via us
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            if time.monotonic() > next_hb and self.seen:
                next_hb = time.monotonic() + 1.0
                self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is None:
                continue
            if m.get_type() == "HEARTBEAT":
                self.seen.add((m.get_srcSystem(), m.get_srcComponent()))
            elif m.get_type() == "STATUSTEXT":
                self.texts.append(m.text)
            elif m.get_type() == "LOCAL_POSITION_NED" and m.get_srcComponent() == 1:
                self.pos = (m.x, m.y, m.z)

    def stop_streams(self) -> None:
        """SET_MESSAGE_INTERVAL -1 for every estimate stream, to the autopilot (1/1)."""
        for msg_id in (331, 32, 31, 105):    # ODOMETRY, LOCAL_POSITION_NED, ATT_Q, HIGHRES_IMU
            self.conn.mav.command_long_send(1, 1, 511, 0, msg_id, -1, 0, 0, 0, 0, 0)

    def close(self) -> None:
        self._stop.set()
        self._t.join(2.0)
        self.conn.close()


def test_stale_estimate_stops_streaming_and_the_autopilot_holds() -> None:
    with vehicle() as (v, mon):
        _offboard_loss_holds(mon)
        (gcs_port,) = distinct_free_ports(1)
        gcs = Gcs(gcs_port)
        c = Companion(["hover", "--duration", "120", "--autopilot",
                       f"udpin:{LOCALHOST}:{v.ports.api_remote}",
                       "--gcs", f"udpout:{LOCALHOST}:{gcs_port}", "--no-log"])
        try:
            _wait_for(lambda: c.saw("fly: track:"), 60.0, "the companion tracking", c)
            assert {(1, 1), (1, 191)} <= gcs.seen, gcs.seen      # both, through the router
            _wait_for(lambda: OFFBOARD in mon.modes, 10.0, "OFFBOARD")
            gcs.stop_streams()
            _wait_for(lambda: c.saw("stale estimate"), 10.0, "a stale-estimate stop", c)
            _wait_for(lambda: _after(mon.modes, OFFBOARD, HOLD), 10.0, "the vehicle's HOLD")
            _wait_for(lambda: any("stopped streaming" in t for t in gcs.texts), 5.0,
                      "our STATUSTEXT at the GCS")
            time.sleep(2.0)
            assert mon.modes[-1] == HOLD and mon.armed, mon.modes
            c.proc.send_signal(signal.SIGINT)            # we quit; the autopilot keeps holding
            code, doc = c.result(30)
        finally:
            c.kill()
            gcs.close()
    assert code != 0 and str(doc["stop"]).startswith("stale estimate"), doc


class UdpRelay:
    """A UDP relay on 127.0.0.1 between the companion and the vehicle that can be cut."""

    def __init__(self, vehicle_port: int) -> None:
        import socket
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind((LOCALHOST, 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind((LOCALHOST, 0))
        self.port = self.front.getsockname()[1]
        self.vehicle = (LOCALHOST, vehicle_port)
        self.peer: tuple[str, int] | None = None
        self.cut = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        import select
        while not self.cut.is_set():
            ready, _, _ = select.select([self.front, self.back], [], [], 0.1)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                    if self.cut.is_set():
                        return
                    if sock is self.front:
                        self.peer = addr
                        self.back.sendto(data, self.vehicle)
                    elif self.peer is not None:
                        self.front.sendto(data, self.peer)
                except OSError:
                    continue

    def close(self) -> None:
        self.cut.set()
        self._t.join(2.0)
        self.front.close()
        self.back.close()


def test_autopilot_link_loss_stops_streaming_and_the_autopilot_holds() -> None:
    with vehicle() as (v, mon):
        _offboard_loss_holds(mon)
        relay = UdpRelay(v.ports.api)
        c = Companion(["hover", "--duration", "120", "--autopilot",
                       f"udpout:{LOCALHOST}:{relay.port}", "--no-log"])
        try:
            _wait_for(lambda: c.saw("fly: track:"), 60.0, "the companion tracking", c)
            _wait_for(lambda: OFFBOARD in mon.modes, 10.0, "OFFBOARD")
            relay.cut.set()                                  # the link is cut both ways
            _wait_for(lambda: c.saw("autopilot link lost"), 15.0, "a link-loss stop", c)
            code, doc = c.result(30)
            _wait_for(lambda: _after(mon.modes, OFFBOARD, HOLD), 10.0, "the vehicle's HOLD")
            assert mon.armed, "the autopilot holds in the air on its own"
        finally:
            c.kill()
            relay.close()
    assert code == 1 and str(doc["stop"]).startswith("autopilot link lost"), doc


def test_listen_flies_a_scripts_position_setpoints() -> None:
    """A MAVROS-style script on the GCS link: stream position setpoints, OFFBOARD, arm, move,
    LAND; the companion flies the setpoints with its own loop (they never reach the vehicle)."""
    with vehicle() as (v, mon):
        (gcs_port,) = distinct_free_ports(1)
        gcs = Gcs(gcs_port)
        c = Companion(["--listen", "--autopilot", f"udpin:{LOCALHOST}:{v.ports.api_remote}",
                       "--gcs", f"udpout:{LOCALHOST}:{gcs_port}", "--no-log"])
        stop = threading.Event()
        target = [0.0, 0.0, -1.5]

        def stream() -> None:                    # position + yaw (MAVSDK): 0x09F8
            while not stop.is_set():
                gcs.conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0x09F8, *target,
                                                                0, 0, 0, 0, 0, 0, 0, 0)
                time.sleep(0.05)
        streamer = threading.Thread(target=stream, daemon=True)
        try:
            _wait_for(lambda: c.saw("listening for SET_POSITION_TARGET"), 60.0,
                      "the companion listening", c)
            _wait_for(lambda: (1, 1) in gcs.seen, 10.0, "the autopilot through the router")
            streamer.start()
            time.sleep(1.0)
            gcs.conn.mav.command_long_send(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)   # OFFBOARD
            _wait_for(lambda: mon.modes[-1] == OFFBOARD, 10.0, "OFFBOARD on the script's ask", c)
            gcs.conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)   # arm
            _wait_for(lambda: mon.armed, 10.0, "armed")
            _wait_for(lambda: gcs.pos is not None and abs(gcs.pos[2] + 1.5) < 0.1, 20.0,
                      "the climb to the script's setpoint", c)
            target[0] = 1.0
            _wait_for(lambda: gcs.pos is not None and abs(gcs.pos[0] - 1.0) < 0.1, 20.0,
                      "the move to the script's next setpoint", c)
            gcs.conn.mav.command_long_send(1, 1, 21, 0, 0, 0, 0, math.nan, math.nan,
                                           math.nan, math.nan)                  # NAV_LAND
            _wait_for(lambda: _after(mon.modes, OFFBOARD, LAND), 10.0, "LAND")
            stop.set()
            assert mon.wait_down(40.0)
            code, doc = c.result(60)
        finally:
            stop.set()
            c.kill()
            gcs.close()
    assert code == 0 and doc["ok"] is True, doc
    assert doc["gcs_setpoints"] > 40 and doc["setpoints_sent"] > 100, doc
    assert str(doc["stop"]).startswith("autopilot left OFFBOARD"), doc


def test_listen_gives_way_to_a_gcs_hold_and_the_script_takes_offboard_back() -> None:
    """PX4's rules around a takeover, over UDP: the GCS's HOLD stops our stream and we do not
    fight it (the autopilot stays in HOLD, and with the script silent an OFFBOARD request is
    refused: nothing streams); a new stream from the script restarts ours, and the script's
    OFFBOARD request puts the autopilot back on our loop (stream first, then switch)."""
    with vehicle() as (v, mon):
        (gcs_port,) = distinct_free_ports(1)
        gcs = Gcs(gcs_port)
        c = Companion(["--listen", "--autopilot", f"udpin:{LOCALHOST}:{v.ports.api_remote}",
                       "--gcs", f"udpout:{LOCALHOST}:{gcs_port}", "--no-log"])
        streaming = threading.Event()
        quit_ = threading.Event()
        target = [0.0, 0.0, -1.5]

        def stream() -> None:                    # position + yaw (MAVSDK): 0x09F8
            while not quit_.is_set():
                if streaming.is_set():
                    gcs.conn.mav.set_position_target_local_ned_send(
                        0, 1, 1, 1, 0x09F8, *target, 0, 0, 0, 0, 0, 0, 0, 0)
                time.sleep(0.05)

        def set_mode(main: int, sub: int = 0) -> None:
            gcs.conn.mav.command_long_send(1, 1, 176, 0, 1, main, sub, 0, 0, 0, 0)

        script = threading.Thread(target=stream, daemon=True)
        try:
            _wait_for(lambda: c.saw("listening for SET_POSITION_TARGET"), 60.0,
                      "the companion listening", c)
            _wait_for(lambda: (1, 1) in gcs.seen, 10.0, "the autopilot through the router")
            script.start()
            streaming.set()
            time.sleep(1.0)
            set_mode(6)                                                   # OFFBOARD
            _wait_for(lambda: mon.modes[-1] == OFFBOARD, 10.0, "OFFBOARD on the script's ask", c)
            gcs.conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)   # arm
            _wait_for(lambda: gcs.pos is not None and abs(gcs.pos[2] + 1.5) < 0.1, 30.0,
                      "the climb to the script's setpoint", c)
            streaming.clear()                    # the script falls silent, the GCS holds
            set_mode(4, 3)                                                # AUTO.LOITER
            _wait_for(lambda: c.saw("autopilot left OFFBOARD"), 10.0, "our stop", c)
            _wait_for(lambda: mon.modes[-1] == HOLD, 10.0, "the GCS's HOLD")
            time.sleep(2.0)                      # > COM_OF_LOSS_T with nothing streaming
            set_mode(6)                          # refused: no offboard signal
            time.sleep(2.0)
            assert mon.modes[-1] == HOLD and mon.armed, mon.modes
            streaming.set()                      # a new stream, then the switch (PX4's order)
            target[0] = 1.0
            _wait_for(lambda: c.saw("streaming again"), 10.0, "our stream restarting", c)
            time.sleep(1.0)
            assert mon.modes[-1] == HOLD, "the stream alone never changes the mode"
            set_mode(6)
            _wait_for(lambda: mon.modes[-1] == OFFBOARD, 10.0, "OFFBOARD again", c)
            _wait_for(lambda: gcs.pos is not None and abs(gcs.pos[0] - 1.0) < 0.1, 20.0,
                      "the move to the script's new setpoint", c)
            streaming.clear()                    # MAVSDK: offboard.stop(), then land
            gcs.conn.mav.command_long_send(1, 1, 21, 0, 0, 0, 0, math.nan, math.nan,
                                           math.nan, math.nan)                  # NAV_LAND
            _wait_for(lambda: mon.modes[-1] == LAND, 10.0, "LAND")
            quit_.set()
            assert mon.wait_down(40.0)
            code, doc = c.result(60)
        finally:
            quit_.set()
            c.kill()
            gcs.close()
    assert code == 0 and doc["ok"] is True, doc
    assert doc["resumes"] == 1, doc
    assert str(doc["stop"]).startswith("autopilot left OFFBOARD"), doc
