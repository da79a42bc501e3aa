"""``flightcore fly`` against our SITL vehicle over real UDP on 127.0.0.1.

Every built-in trajectory (short), a waypoint file through the CLI with ``--json``, the
``--mission`` path, Ctrl-C and a lost downlink (the vehicle must end landed and disarmed, checked
independently on the vehicle's GCS link), and a bad trajectory file. Flights run with a low
takeoff altitude and short durations; the built-ins fly three vehicles at a time.
"""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from bridge.modes import px4_custom_mode
from bridge.realtime import RT_PRIORITY_CLIENT, set_fifo
from tests.conftest import REPO
from tests.integration.sitl_harness import LOCALHOST, SitlVehicle
from tests.ports import distinct_free_ports
from tools.fly.commander import Commander, FlightResult, FlyOptions
from tools.fly.plan import TrajectorySpec, YawMode, resolve
from tools.fly.urls import parse_url

pytestmark = pytest.mark.slow
DATA = REPO / "tests" / "data"
TAKEOFF_M = "1.5"


class Monitor:
    """Independent pymavlink listener on the vehicle's GCS link (heartbeat, landed state)."""

    def __init__(self, port: int) -> None:
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil
        self.conn = mavutil.mavlink_connection(f"udpin:{LOCALHOST}:{port}", source_system=250,
                                               source_component=191)
        self.armed: bool | None = None
        self.landed_state: int | None = None
        self.modes: list[int] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self.conn.recv_match(blocking=True, timeout=0.2)
            if m is None or m.get_srcSystem() != 1 or m.get_srcComponent() != 1:
                continue
            if m.get_type() == "HEARTBEAT":
                self.armed = bool(m.base_mode & 128)
                if not self.modes or self.modes[-1] != m.custom_mode:
                    self.modes.append(m.custom_mode)
            elif m.get_type() == "EXTENDED_SYS_STATE":
                self.landed_state = m.landed_state

    def wait_down(self, timeout_s: float = 30.0) -> bool:
        """True once the vehicle reports disarmed and on the ground."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.armed is False and self.landed_state == 1:
                return True
            time.sleep(0.1)
        return False

    def close(self) -> None:
        self._stop.set()
        self._t.join(2.0)
        self.conn.close()


@contextmanager
def vehicle(realtime: bool = True) -> Iterator[tuple[SitlVehicle, Monitor]]:
    """A vehicle and its GCS-link monitor. ``realtime``: the vehicle's loop at SCHED_FIFO
    (where permitted), as the flying clients here (``--realtime``): these tests bound
    tracking error in wall time, which a CPU hog beside a normal-priority simulation breaks
    (the simulation falls behind the clock, not the controller behind the setpoint)."""
    v = SitlVehicle(stats_json=False, realtime=realtime)
    v.start()
    mon = Monitor(v.ports.gcs_remote)
    try:
        yield v, mon
    finally:
        mon.close()
        v.stop()


def _fly_in_process(name: str, tmp: Path, **spec: Any) -> tuple[FlightResult, bool]:
    set_fifo(RT_PRIORITY_CLIENT, inherit=True)     # this thread and the commander's threads
    with vehicle() as (v, mon):
        shape = resolve(TrajectorySpec(name, **spec))
        opts = FlyOptions(parse_url(f"udpin:{LOCALHOST}:{v.ports.api_remote}"),
                          tlog=tmp / f"{name}.tlog", takeoff_alt_m=float(TAKEOFF_M),
                          heartbeat_timeout_s=20.0, progress=False)
        with open(os.devnull, "w") as devnull:
            result = Commander(shape, YawMode.HOLD, opts, out=devnull).run()
        down = mon.wait_down(15.0)
        assert v.alive(), v.output()
    return result, down


BUILTINS = [("paper-helix", {"duration_s": 4.0}), ("circle", {"duration_s": 5.0}),
            ("figure-eight", {"duration_s": 6.0, "speed_scale": 1.0}),
            ("square", {"duration_s": 8.0}), ("hover", {"duration_s": 2.0}),
            ("line", {"duration_s": 4.0})]


@pytest.mark.parametrize("batch", [BUILTINS[:3], BUILTINS[3:]],
                         ids=["helix-circle-eight", "square-hover-line"])
def test_builtin_trajectories_fly_and_land(tmp_path: Path,
                                           batch: list[tuple[str, dict[str, float]]]) -> None:
    with ThreadPoolExecutor(len(batch)) as pool:
        futures = {name: pool.submit(_fly_in_process, name, tmp_path, **spec)
                   for name, spec in batch}
        results = {name: f.result(timeout=120) for name, f in futures.items()}
    for name, (r, down) in results.items():
        assert r.ok, f"{name}: {r.reason}"
        assert down, f"{name}: vehicle not landed and disarmed"
        assert r.error.samples > 50, name
        assert r.error.rmse_m < 0.5, f"{name}: RMSE {r.error.rmse_m:.3f} m"
        assert r.error.max_error_m < 1.5, f"{name}: max {r.error.max_error_m:.3f} m"
        assert (tmp_path / f"{name}.tlog").stat().st_size > 10_000


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "tools.cli", "fly", *args, "--takeoff-alt", TAKEOFF_M,
            "--timeout", "20", "--no-progress", "--realtime"]


def _waypoint_cli(tmp_path: Path) -> None:
    with vehicle() as (v, mon):
        tlog = tmp_path / "wp.tlog"
        proc = subprocess.run(_cli(str(DATA / "waypoints.csv"), "--speed-scale", "2",
                                   "--rate", "30", "--yaw", "path",
                                   "--connect", f"udpin:{LOCALHOST}:{v.ports.api_remote}",
                                   "--log", str(tlog), "--json"),
                              cwd=REPO, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        doc = json.loads(proc.stdout)
        assert doc["ok"] is True and doc["landed"] is True
        assert {"rmse_m", "max_error_m", "duration_s", "ok"} <= set(doc)
        assert doc["rmse_m"] < 0.5 and doc["max_error_m"] < 1.5
        assert mon.wait_down(15.0)
    from tools.logs.reader import read_tlog
    counts = read_tlog(tlog).counts
    assert counts["SET_POSITION_TARGET_LOCAL_NED"] > 100 and counts["LOCAL_POSITION_NED"] > 100


def _mission_cli(tmp_path: Path) -> None:
    with vehicle() as (v, mon):
        proc = subprocess.run(_cli(str(DATA / "waypoints.json"), "--mission", "--json",
                                   "--connect", f"udpout:{LOCALHOST}:{v.ports.api}",
                                   "--log", str(tmp_path / "m.tlog")),
                              cwd=REPO, capture_output=True, text=True, timeout=150)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        doc = json.loads(proc.stdout)
        assert doc["ok"] is True and doc["mode"] == "mission"
        assert doc["error_kind"] == "cross_track" and doc["max_error_m"] < 2.0
        assert "upload" in doc["phases_s"] and "mission" in doc["phases_s"]
        mission_mode = px4_custom_mode("AUTO.MISSION")
        assert mission_mode in mon.modes
        assert mon.wait_down(15.0)


def test_waypoint_file_cli_json_and_mission_path(tmp_path: Path) -> None:
    """A CSV file in OFFBOARD (udpin, --rate 30, --yaw path) and a JSON file as a mission
    (udpout to the vehicle's port), on two vehicles at once."""
    with ThreadPoolExecutor(2) as pool:
        futures = [pool.submit(_waypoint_cli, tmp_path), pool.submit(_mission_cli, tmp_path)]
        for f in futures:
            f.result(timeout=200)


def _start_fly(args: list[str]) -> tuple[subprocess.Popen[str], list[str], threading.Event]:
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONFAULTHANDLER="1")
    proc = subprocess.Popen(args, cwd=REPO, text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, env=env)
    lines: list[str] = []
    tracking = threading.Event()

    def drain() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("fly: track:"):
                tracking.set()
    threading.Thread(target=drain, daemon=True).start()
    return proc, lines, tracking


def _wait(proc: subprocess.Popen[str], lines: list[str], timeout_s: float) -> int:
    """Exit code of ``proc``; on a hang dump its threads (faulthandler, SIGABRT) and fail."""
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        time.sleep(2.0)
        pytest.fail(f"fly did not exit within {timeout_s} s:\n" + "".join(lines))


def test_ctrl_c_holds_lands_and_disarms(tmp_path: Path) -> None:
    with vehicle() as (v, mon):
        proc, lines, tracking = _start_fly(_cli(
            "circle", "--duration", "60", "--connect", f"udpin:{LOCALHOST}:{v.ports.api_remote}",
            "--log", str(tmp_path / "c.tlog")))
        try:
            assert tracking.wait(60), "".join(lines)
            time.sleep(1.5)
            proc.send_signal(signal.SIGINT)
            rc = _wait(proc, lines, 60)
        finally:
            if proc.poll() is None:
                proc.kill()
        out = "".join(lines)
        assert rc == 130, out
        assert "interrupted" in out and "hold: switching to HOLD" in out
        assert mon.wait_down(15.0), out


class Relay:
    """UDP relay vehicle <-> commander; ``cut_downlink()`` drops vehicle -> commander traffic.

    The vehicle sends to ``vehicle_side`` port; the relay forwards to the commander's port from
    its ``gcs_side`` socket, and forwards the commander's replies to the vehicle.
    """

    def __init__(self, fly_port: int, vehicle_port: int, vehicle_side: int) -> None:
        self.fly_addr = (LOCALHOST, fly_port)
        self.vehicle_addr = (LOCALHOST, vehicle_port)
        self.vside = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vside.bind((LOCALHOST, vehicle_side))
        self.gside = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gside.bind((LOCALHOST, 0))
        self.downlink = True
        self.uplink_after_cut: list[bytes] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def cut_downlink(self) -> None:
        self.downlink = False

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.vside, self.gside], [], [], 0.1)
            for s in ready:
                data, _ = s.recvfrom(65535)
                if s is self.vside and self.downlink:
                    self.gside.sendto(data, self.fly_addr)
                elif s is self.gside:
                    if not self.downlink:
                        self.uplink_after_cut.append(data)
                    self.vside.sendto(data, self.vehicle_addr)

    def close(self) -> None:
        self._stop.set()
        self._t.join(2.0)
        self.vside.close()
        self.gside.close()


def _setpoints(frames: list[bytes]) -> int:
    """How many MAVLink 2 SET_POSITION_TARGET_LOCAL_NED (msgid 84) frames are in ``frames``."""
    return sum(1 for f in frames if len(f) > 10 and f[0] == 0xFD
               and int.from_bytes(f[7:10], "little") == 84)


def test_lost_downlink_stops_the_stream_and_the_vehicle_lands(tmp_path: Path) -> None:
    fly_port, vside = distinct_free_ports(2)
    v = SitlVehicle(stats_json=False)
    v.ports = type(v.ports)(v.ports.gcs, v.ports.gcs_remote, v.ports.api, vside)
    v.start()
    mon = Monitor(v.ports.gcs_remote)
    relay = Relay(fly_port, v.ports.api, vside)
    try:
        proc, lines, tracking = _start_fly(_cli(
            "circle", "--duration", "60", "--connect", f"udpin:{LOCALHOST}:{fly_port}",
            "--log", str(tmp_path / "l.tlog"), "--link-wait", "6"))
        try:
            assert tracking.wait(60), "".join(lines)
            time.sleep(1.5)
            relay.cut_downlink()
            t_cut = time.monotonic()
            assert mon.wait_down(60.0), "".join(lines)
            rc = _wait(proc, lines, 60)
        finally:
            if proc.poll() is None:
                proc.kill()
        out = "".join(lines)
        assert rc == 1, out
        assert "link lost" in out
        # the commander stopped streaming within its 2 s loss timeout (+ margin)
        late = _setpoints(relay.uplink_after_cut)
        assert late <= 50 * 4, f"{late} setpoints after the cut"
        assert time.monotonic() - t_cut < 120
    finally:
        relay.close()
        mon.close()
        v.stop()


def test_bad_trajectory_file_is_one_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t,north,east,down\n0,0,0,-2\n1,zero,0,-2\n")
    proc = subprocess.run(_cli(str(bad), "--connect", "udpin:127.0.0.1:9"), cwd=REPO,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("flightcore: error: waypoint file")
    assert "not a number" in err[0] and proc.stdout == ""
