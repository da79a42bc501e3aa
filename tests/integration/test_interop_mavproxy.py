"""Unmodified MAVProxy 1.8.75 as a ground station on the GCS link of ``flightcore sitl``.

MAVProxy listens with ``--master=udpin:127.0.0.1:<gcs remote port>`` (as with PX4 SITL, the
vehicle sends to it). Commands are piped into its stdin one at a time, each waiting for the
output that proves it worked (``--cmd`` would run before the vehicle is known). Its ``mode NAME``
does not work for PX4, so modes are selected with ``long DO_SET_MODE 1 <main> <sub>``.
"""

from __future__ import annotations

import contextlib
import re
import subprocess
import threading
import time
from collections.abc import Iterator

import pytest

from bridge.modes import px4_custom_mode
from tests.conftest import STARTUP_S, require_tool
from tests.integration.sitl_harness import LOCALHOST, REPO, SitlVehicle, mavproxy_path

pytestmark = [pytest.mark.interop, pytest.mark.slow]
PREARM_CHECK = 0x10000000            # MAV_SYS_STATUS_PREARM_CHECK


class MavProxy:
    """A MAVProxy subprocess fed through stdin; its output is collected by a thread."""

    def __init__(self, port: int) -> None:
        exe = mavproxy_path()
        assert exe is not None
        self.proc = subprocess.Popen(
            [str(exe), f"--master=udpin:{LOCALHOST}:{port}", "--no-state"],
            cwd=REPO, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, bufsize=1)
        self.lines: list[str] = []
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._lock:
                self.lines.append(line.rstrip("\n"))

    def text(self, start: int = 0) -> str:
        with self._lock:
            return "\n".join(self.lines[start:])

    def mark(self) -> int:
        with self._lock:
            return len(self.lines)

    def send(self, command: str) -> int:
        """Write one command line; returns the output mark from just before it."""
        m = self.mark()
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return m

    def expect(self, pattern: str, timeout_s: float, start: int = 0) -> re.Match[str]:
        """Wait until ``pattern`` (regex) appears in the output after mark ``start``."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            found = rx.search(self.text(start))
            if found:
                return found
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"MAVProxy: no {pattern!r} within {timeout_s} s; output:\n"
                             + self.text()[-4000:])

    def close(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(OSError, ValueError):
                assert self.proc.stdin is not None
                self.proc.stdin.close()               # EOF on stdin ends MAVProxy
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self._reader.join(2.0)


@pytest.fixture(scope="module")
def session() -> Iterator[tuple[SitlVehicle, MavProxy]]:
    require_tool(mavproxy_path() is not None, "MAVProxy 1.8.75 (mavproxy.py)")
    vehicle = SitlVehicle()
    vehicle.start()
    mp = None
    try:
        mp = MavProxy(vehicle.ports.gcs_remote)
        yield vehicle, mp
    finally:
        if mp is not None:
            mp.close()
        vehicle.stop()


def _fail_with_vehicle(vehicle: SitlVehicle, exc: AssertionError) -> None:
    raise AssertionError(f"{exc}\n{vehicle.output()}") from exc


def test_mavproxy_connects_and_shows_px4_modes(session: tuple[SitlVehicle, MavProxy]) -> None:
    vehicle, mp = session
    try:
        mp.expect(rf"Detected vehicle {vehicle.ports.sysid}:1", 20.0)
        mp.expect(r"online system", 10.0)
        mp.expect(r"\bLOITER>", 10.0)               # PX4 AUTO.LOITER as MAVProxy names it
        m = mp.send("status HEARTBEAT")
        hb = mp.expect(r"HEARTBEAT \{type : (\d+), autopilot : (\d+), base_mode : (\d+), "
                       r"custom_mode : (\d+)", 5.0, m)
        assert (int(hb[1]), int(hb[2])) == (2, 12)
        assert int(hb[4]) == px4_custom_mode("AUTO.LOITER")
    except AssertionError as exc:
        _fail_with_vehicle(vehicle, exc)


def test_mavproxy_fetches_parameters(session: tuple[SitlVehicle, MavProxy]) -> None:
    vehicle, mp = session
    try:
        # on connect MAVProxy tries MAVLink FTP (the vehicle NAKs it), then PARAM_REQUEST_LIST;
        # it prints the count once, when the whole set has arrived
        got = mp.expect(r"Received (\d+) parameters", 40.0)
        assert int(got[1]) > 10
        m = mp.send("param show MIS_TAKEOFF_ALT")
        mp.expect(r"MIS_TAKEOFF_ALT\s+[0-9.]+", 5.0, m)
        mp.send("param set MIS_TAKEOFF_ALT 3.0")
        for attempt in range(20):                     # PARAM_VALUE echo updates its table
            m = mp.send("param show MIS_TAKEOFF_ALT")
            try:
                mp.expect(r"MIS_TAKEOFF_ALT\s+3\.0?\b", 0.5, m)
                break
            except AssertionError:
                if attempt == 19:
                    raise
    except AssertionError as exc:
        _fail_with_vehicle(vehicle, exc)


def _wait_armable(mp: MavProxy, timeout_s: float = STARTUP_S) -> None:
    """Poll ``status SYS_STATUS`` until the PREARM_CHECK health bit is set (as a pilot waits for
    the pre-arm checks; the vehicle refuses to arm while its controller is being designed)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = mp.send("status SYS_STATUS")
        try:
            got = mp.expect(r"SYS_STATUS \{.*onboard_control_sensors_health : (\d+)", 1.0, m)
        except AssertionError:
            continue
        if int(got[1]) & PREARM_CHECK:
            return
        time.sleep(0.5)
    raise AssertionError(f"pre-arm checks not healthy within {timeout_s} s\n" + mp.text())


def test_mavproxy_arms_takes_off_lands_disarms(session: tuple[SitlVehicle, MavProxy]) -> None:
    vehicle, mp = session
    try:
        _wait_armable(mp)
        m = mp.send("arm throttle")
        mp.expect(r"\bARMED\b", 10.0, m)
        m = mp.send("disarm")
        mp.expect(r"\bDISARMED\b", 10.0, m)
        # arm again, AUTO.TAKEOFF by command (MIS_TAKEOFF_ALT), then AUTO.LAND; mode names
        m = mp.send("arm throttle")
        mp.expect(r"\bARMED\b", 10.0, m)
        m = mp.send("long NAV_TAKEOFF 0 0 0 nan nan nan nan")
        mp.expect(r"NAV_TAKEOFF: ACCEPTED", 10.0, m)
        mp.expect(r"Mode TAKEOFF", 10.0, m)
        m = mp.mark()
        mp.expect(r"Mode LOITER", 30.0, m)            # AUTO.TAKEOFF done -> AUTO.LOITER
        m = mp.send("status GLOBAL_POSITION_INT")
        alt = mp.expect(r"GLOBAL_POSITION_INT \{.*relative_alt : (-?\d+)", 5.0, m)
        assert abs(int(alt[1]) - 3000) < 300, alt[0]   # MIS_TAKEOFF_ALT 3.0 set above [mm]
        m = mp.send("long DO_SET_MODE 1 4 6")        # AUTO.LAND
        mp.expect(r"DO_SET_MODE: ACCEPTED", 10.0, m)
        mp.expect(r"Mode LAND", 10.0, m)
        m2 = mp.mark()
        mp.expect(r"\bDISARMED\b", 40.0, m2)          # land detector + auto-disarm
        # PX4 leaves AUTO.LAND for the last armable mode on disarm; arm again works
        mp.expect(r"Mode LOITER", 10.0, m2)
        m = mp.send("arm throttle")
        mp.expect(r"\bARMED\b", 10.0, m)
        m = mp.send("disarm")
        mp.expect(r"\bDISARMED\b", 10.0, m)
    except AssertionError as exc:
        _fail_with_vehicle(vehicle, exc)


def test_mavproxy_takeoff_10_takes_off(session: tuple[SitlVehicle, MavProxy]) -> None:
    """MAVProxy's ``takeoff 10`` sends NAV_TAKEOFF with param7 = 10, which PX4 reads as AMSL:
    Takeoff::set_takeoff_position raises it to the minimum (MIS_TAKEOFF_ALT above the
    vehicle) and takes off, where it used to be DENIED."""
    vehicle, mp = session
    try:
        _wait_armable(mp)
        m = mp.send("arm throttle")
        mp.expect(r"\bARMED\b", 10.0, m)
        m = mp.send("takeoff 10")
        mp.expect(r"NAV_TAKEOFF: ACCEPTED", 10.0, m)
        mp.expect(r"Mode TAKEOFF", 10.0, m)
        mp.expect(r"Using minimum takeoff altitude", 10.0, m)
        m = mp.mark()
        mp.expect(r"Mode LOITER", 30.0, m)
        m = mp.send("status GLOBAL_POSITION_INT")
        alt = mp.expect(r"GLOBAL_POSITION_INT \{.*relative_alt : (-?\d+)", 5.0, m)
        assert abs(int(alt[1]) - 3000) < 300, alt[0]   # MIS_TAKEOFF_ALT (3.0 m, set above)
        m = mp.send("long DO_SET_MODE 1 4 6")        # AUTO.LAND
        mp.expect(r"DO_SET_MODE: ACCEPTED", 10.0, m)
        mp.expect(r"\bDISARMED\b", 40.0, m)
    except AssertionError as exc:
        _fail_with_vehicle(vehicle, exc)
