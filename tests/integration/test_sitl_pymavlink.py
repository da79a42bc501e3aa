"""`flightcore sitl` over real UDP on 127.0.0.1 with pymavlink as the GCS."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from bridge.modes import px4_custom_mode
from tests.conftest import REPO, STARTUP_S
from tests.ports import free_port

FLIGHTCORE = [sys.executable, "-m", "tools.cli"]
NAN = math.nan


class Sitl:
    """A running `flightcore sitl` on free ports plus a pymavlink connection on its API link."""

    def __init__(self, tmp: Path, *extra: str) -> None:
        from pymavlink import mavutil
        self.api_local = free_port()          # where the vehicle sends API traffic
        self.gcs_local = free_port()
        self.api_port = free_port()
        self.gcs_port = free_port()
        self.tlog = tmp / "run.tlog"
        self.stats = tmp / "stats.json"
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.api_local}",
                                               source_system=255, source_component=190,
                                               dialect="common")
        cmd = [*FLIGHTCORE, "sitl", "--sysid", "7", "--api-port", str(self.api_port),
               "--api-remote", f"127.0.0.1:{self.api_local}", "--gcs-port", str(self.gcs_port),
               "--gcs-remote", f"127.0.0.1:{self.gcs_local}", "--log", str(self.tlog),
               "--stats-json", str(self.stats), *extra]
        self.t_start = time.monotonic()
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True,
                                     env={**os.environ, "PYTHONPATH": str(REPO)})
        assert self.proc.stdout is not None
        self.ready = self.proc.stdout.readline().strip()
        # udpin can send only after this
        self.first_hb = self.conn.wait_heartbeat(timeout=STARTUP_S)
        self.first_hb_s = time.monotonic() - self.t_start

    def recv(self, name: str, timeout: float = 5.0, cond=None):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.conn.recv_match(type=name, blocking=True, timeout=0.2)
            if m is not None and (cond is None or cond(m)):
                return m
        return None

    def latest(self, name: str, timeout: float = 5.0):
        """The next ``name`` after dropping everything already buffered."""
        while self.conn.recv_match(blocking=False) is not None:
            pass
        return self.recv(name, timeout)

    def command(self, command: int, *params: float, timeout: float = 5.0) -> int | None:
        """Send COMMAND_LONG and return the ACK's result (None: no ACK in ``timeout`` s).

        Resent each second with the confirmation field counted up, as MAVSDK and QGC do: the
        ACK can be lost like any datagram (a receive buffer filled by telemetry we did not
        read drops it), and the vehicle answers every copy.
        """
        ps = list(params) + [0.0] * (7 - len(params))
        end = time.monotonic() + timeout
        confirmation = 0
        while time.monotonic() < end:
            self.conn.mav.command_long_send(7, 1, command, confirmation, *ps)
            ack = self.recv("COMMAND_ACK", min(1.0, end - time.monotonic()),
                            lambda m: m.command == command)
            if ack is not None:
                return int(ack.result)
            confirmation = min(confirmation + 1, 255)
        return None

    def close(self) -> tuple[str, str]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            out, err = self.proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()                 # fail, but leave no vehicle running behind
            self.proc.communicate()
            raise
        finally:
            self.conn.close()
        return out, err


@pytest.fixture
def sitl(tmp_path: Path) -> Iterator[Sitl]:
    s = Sitl(tmp_path)
    yield s
    s.close()


def test_ready_line_and_first_heartbeat(sitl: Sitl) -> None:
    # (how soon it comes is a speed target: bench interop measures it; a wall-clock bound in
    # a test fails on a loaded machine)
    assert sitl.ready.startswith("flightcore sitl: ready sysid=7 gcs=127.0.0.1:")
    assert f"api=127.0.0.1:{sitl.api_port}->127.0.0.1:{sitl.api_local}" in sitl.ready
    hb = sitl.first_hb
    assert hb is not None
    assert (hb.type, hb.autopilot) == (2, 12)
    assert hb.base_mode & 1 and hb.custom_mode == px4_custom_mode("AUTO.LOITER")
    assert hb.get_srcSystem() == 7 and hb.get_srcComponent() == 1


def test_streams_present(sitl: Sitl) -> None:
    want = {"HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "ATTITUDE", "ATTITUDE_QUATERNION",
            "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "HOME_POSITION", "GPS_RAW_INT",
            "ALTITUDE", "BATTERY_STATUS"}
    seen: dict[str, int] = {}
    end = time.monotonic() + 15.0             # HOME_POSITION comes once the design is done
    while time.monotonic() < end and not want <= set(seen):
        m = sitl.conn.recv_match(blocking=True, timeout=0.2)
        if m is not None:
            seen[m.get_type()] = seen.get(m.get_type(), 0) + 1
    assert want <= set(seen), want - set(seen)
    gp = sitl.recv("GLOBAL_POSITION_INT")
    assert abs(gp.lat * 1e-7 - 47.397742) < 1e-5 and abs(gp.alt - 488000) < 500


def test_request_message_and_unsupported(sitl: Sitl) -> None:
    sitl.conn.mav.command_long_send(7, 1, 512, 0, 148, NAN, NAN, NAN, NAN, NAN, NAN)
    av = sitl.recv("AUTOPILOT_VERSION")
    assert av is not None and av.capabilities & 8192 and av.capabilities & 4
    assert sitl.recv("COMMAND_ACK", 5, lambda m: m.command == 512).result == 0
    assert sitl.command(31000, NAN) == 3                  # UNSUPPORTED


def test_fly_takeoff_offboard_land_over_udp(sitl: Sitl) -> None:
    assert sitl.recv("HEARTBEAT") is not None
    for _ in range(40):                                   # wait for the controller design
        if sitl.command(400, 1) == 0:
            break
        time.sleep(0.25)
    assert sitl.recv("HEARTBEAT", 3, lambda m: m.base_mode & 128) is not None
    assert sitl.command(22, *[NAN] * 7) == 0
    assert sitl.recv("HEARTBEAT", 15, lambda m: m.custom_mode == px4_custom_mode("AUTO.LOITER")
                     ) is not None
    lp = sitl.latest("LOCAL_POSITION_NED")
    assert abs(lp.z + 2.5) < 0.2
    # offboard: stream, switch, go 2 m north
    t_end = time.monotonic() + 6.0
    switched = False
    while time.monotonic() < t_end:
        sitl.conn.mav.set_position_target_local_ned_send(0, 7, 1, 1, 0x0DF8, 2.0, 0.0, -2.5,
                                                         0, 0, 0, 0, 0, 0, 0.0, 0.0)
        if not switched:
            switched = sitl.command(176, 1, 6, 0, timeout=1.0) == 0
        time.sleep(0.05)
    assert switched
    lp = sitl.latest("LOCAL_POSITION_NED")
    assert math.dist((lp.x, lp.y, lp.z), (2.0, 0.0, -2.5)) < 0.3
    assert sitl.command(21, *[NAN] * 7) == 0
    assert sitl.recv("EXTENDED_SYS_STATE", 15, lambda m: m.landed_state == 1) is not None
    assert sitl.recv("HEARTBEAT", 6, lambda m: not m.base_mode & 128) is not None
    out, _ = sitl.close()
    assert "jitter" in out
    stats = json.loads(sitl.stats.read_text())
    assert stats["latency_n"] > 0 and stats["ticks"] > 0
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(sitl.tlog), dialect="common")
    types = set()
    while (m := log.recv_match()) is not None:
        types.add(m.get_type())
    assert {"HEARTBEAT", "COMMAND_LONG", "COMMAND_ACK", "SET_POSITION_TARGET_LOCAL_NED"} <= types
