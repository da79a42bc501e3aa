"""Unmodified MAVSDK 4.1 (native binding, ``mavsdk.asyncio``) flies ``flightcore sitl``.

One vehicle and one MAVSDK instance (a ground station, sysid 245 / compid 190, listening on
``udpin://127.0.0.1:<api remote port>`` as with PX4 SITL) for the whole module; the tests run in
file order and each flight starts from "on the ground, disarmed". All waits are bounded.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest

from tests.conftest import STARTUP_S, require_tool
from tests.integration.sitl_harness import (
    LOCALHOST,
    SitlVehicle,
    mavsdk_available,
    ned_offset_to_latlon,
    until,
)

pytestmark = [pytest.mark.interop, pytest.mark.slow]

TAKEOFF_ALT_M = 2.0
SQUARE_SIDE_M = 2.0
CORNER_TOL_M = 0.3
RTL_ALT_M = 3.0
CMD_TIMEOUT_S = 10.0       # MAVSDK itself gives up on a command after ~2 s


@dataclass
class Client:
    """The MAVSDK side: instance, system and plugins, plus the vehicle it talks to."""

    vehicle: SitlVehicle
    mavsdk: Any
    system: Any
    action: Any
    telemetry: Any
    offboard: Any
    param: Any
    mission: Any

    def run(self, coro: Any, timeout_s: float = 120.0) -> Any:
        """Run one async flow with an overall bound; add the vehicle's output on failure."""
        self.vehicle.check_alive()
        try:
            return asyncio.run(asyncio.wait_for(coro, timeout_s))
        except BaseException as exc:
            if not self.vehicle.alive():
                raise AssertionError(f"{exc}\n{self.vehicle.output()}") from exc
            raise


async def _connect(vehicle: SitlVehicle) -> Client:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    m = Mavsdk(cfg)
    await asyncio.wait_for(
        m.add_any_connection(f"udpin://{LOCALHOST}:{vehicle.ports.api_remote}"), 10.0)
    system = await asyncio.wait_for(m.first_autopilot(timeout_s=15.0), 20.0)
    if system is None:
        m.destroy()
        raise AssertionError("MAVSDK did not discover the vehicle within 15 s\n"
                             + vehicle.output())
    return Client(vehicle, m, system, ActionAsync(system), TelemetryAsync(system),
                  OffboardAsync(system), ParamAsync(system), MissionAsync(system))


@pytest.fixture(scope="module")
def client() -> Iterator[Client]:
    require_tool(mavsdk_available(), "MAVSDK 4.1 (mavsdk.asyncio)")
    vehicle = SitlVehicle()
    vehicle.start()
    c = None
    try:
        c = asyncio.run(_connect(vehicle))
        yield c
    finally:
        if c is not None:
            c.mavsdk.destroy()
        vehicle.stop()


# ---------------------------------------------------------------- helpers

async def _cmd(coro: Any, what: str) -> Any:
    try:
        return await asyncio.wait_for(coro, CMD_TIMEOUT_S)
    except TimeoutError:
        raise AssertionError(f"{what}: no answer within {CMD_TIMEOUT_S} s") from None


async def _flight_mode(c: Client, mode_name: str, timeout_s: float = 5.0) -> None:
    from mavsdk.asyncio.plugins.telemetry import FlightMode
    want = FlightMode[mode_name]
    await until(c.telemetry.subscribe_flight_mode, lambda m: m == want, timeout_s,
                f"flight mode {mode_name}")


async def _ned(c: Client) -> tuple[float, float, float]:
    pv = await until(c.telemetry.subscribe_position_velocity_ned, lambda _: True, 5.0,
                     "position_velocity_ned")
    p = pv.position
    return (p.north_m, p.east_m, p.down_m)


async def _on_ground_disarmed(c: Client, timeout_s: float = 20.0) -> None:
    await until(c.telemetry.subscribe_in_air, lambda a: not a, timeout_s, "in_air False")
    await until(c.telemetry.subscribe_armed, lambda a: not a, timeout_s, "disarmed")


async def _arm_and_takeoff(c: Client) -> tuple[float, float, float]:
    """Arm, take off to TAKEOFF_ALT_M, wait for HOLD; the hover position NED [m]."""
    await _on_ground_disarmed(c)
    await until(c.telemetry.subscribe_health, lambda h: h.is_armable, STARTUP_S, "is_armable")
    await _cmd(c.action.set_takeoff_altitude(TAKEOFF_ALT_M), "set_takeoff_altitude")
    await _cmd(c.action.arm(), "arm")
    await until(c.telemetry.subscribe_armed, lambda a: a, 5.0, "armed")
    await _cmd(c.action.takeoff(), "takeoff")
    await until(c.telemetry.subscribe_in_air, lambda a: a, 10.0, "in_air")
    await until(c.telemetry.subscribe_position,
                lambda p: abs(p.relative_altitude_m - TAKEOFF_ALT_M) < 0.2, 25.0,
                f"relative altitude {TAKEOFF_ALT_M} m")
    await _flight_mode(c, "HOLD", 15.0)
    return await _ned(c)


async def _land_and_disarm(c: Client) -> None:
    await _cmd(c.action.land(), "land")
    await until(c.telemetry.subscribe_in_air, lambda a: not a, 30.0, "landed (in_air False)")
    await _cmd(c.action.disarm(), "disarm")   # accepted also when already auto-disarmed
    await until(c.telemetry.subscribe_armed, lambda a: not a, 5.0, "disarmed")


# ---------------------------------------------------------------- tests

def test_discover_health_and_identity(client: Client) -> None:
    async def flow() -> None:
        from mavsdk.asyncio import Autopilot
        assert await client.system.is_connected()
        assert await client.system.get_system_id() == client.vehicle.ports.sysid
        assert await client.system.autopilot_type() == Autopilot.PX4
        await until(client.telemetry.subscribe_health_all_ok, lambda ok: ok, STARTUP_S,
                    "health_all_ok")
        home = await until(client.telemetry.subscribe_home, lambda _: True, 5.0, "home")
        assert math.isclose(home.latitude_deg, 47.397742, abs_tol=1e-6)
        assert math.isclose(home.longitude_deg, 8.545594, abs_tol=1e-6)
        assert math.isclose(home.absolute_altitude_m, 488.0, abs_tol=0.5)
        await _flight_mode(client, "HOLD", 5.0)
        assert not await until(client.telemetry.subscribe_armed, lambda _: True, 5.0, "armed")
        await until(client.telemetry.subscribe_battery, lambda b: b.remaining_percent > 0, 10.0,
                    "battery")
    client.run(flow())


def test_param_set_get(client: Client) -> None:
    async def flow() -> None:
        p = client.param
        alt0 = await _cmd(p.get_param_float("MIS_TAKEOFF_ALT"), "get MIS_TAKEOFF_ALT")
        assert math.isfinite(alt0)
        await _cmd(p.set_param_float("MIS_TAKEOFF_ALT", 2.25), "set MIS_TAKEOFF_ALT")
        assert await _cmd(p.get_param_float("MIS_TAKEOFF_ALT"), "get") == pytest.approx(2.25)
        await _cmd(client.action.set_takeoff_altitude(TAKEOFF_ALT_M), "set_takeoff_altitude")
        assert await _cmd(client.action.get_takeoff_altitude(), "get_takeoff_altitude") == \
            pytest.approx(TAKEOFF_ALT_M)
        await _cmd(client.action.set_return_to_launch_altitude(RTL_ALT_M), "set RTL alt")
        assert await _cmd(client.action.get_return_to_launch_altitude(), "get RTL alt") == \
            pytest.approx(RTL_ALT_M)
        assert await _cmd(p.get_param_float("RTL_RETURN_ALT"), "get") == pytest.approx(RTL_ALT_M)
        allp = await asyncio.wait_for(p.get_all_params(), 30.0)
        names = {x.name for x in allp.float_params} | {x.name for x in allp.int_params}
        assert {"MIS_TAKEOFF_ALT", "RTL_RETURN_ALT", "COM_OF_LOSS_T"} <= names, sorted(names)
        # an int parameter set to its own value round-trips (bytewise INT32 encoding)
        if allp.int_params:
            ip = allp.int_params[0]
            await _cmd(p.set_param_int(ip.name, ip.value), f"set {ip.name}")
            assert await _cmd(p.get_param_int(ip.name), f"get {ip.name}") == ip.value
    client.run(flow())


def test_takeoff_offboard_square_land(client: Client) -> None:
    async def flow() -> None:
        from mavsdk.asyncio.plugins.offboard import PositionNedYaw
        n0, e0, d0 = await _arm_and_takeoff(client)
        assert abs(-d0 - TAKEOFF_ALT_M) < 0.3
        off = client.offboard
        await _cmd(off.set_position_ned(PositionNedYaw(n0, e0, d0, 0.0)), "first setpoint")
        await _cmd(off.start(), "offboard start")
        await _flight_mode(client, "OFFBOARD", 5.0)
        s = SQUARE_SIDE_M
        for dn, de in ((s, 0.0), (s, s), (0.0, s), (0.0, 0.0)):
            corner = (n0 + dn, e0 + de, d0)
            await _cmd(off.set_position_ned(PositionNedYaw(*corner, 0.0)), "setpoint")
            pv = await until(client.telemetry.subscribe_position_velocity_ned,
                             lambda v, c=corner: math.dist(
                                 (v.position.north_m, v.position.east_m, v.position.down_m),
                                 c) < CORNER_TOL_M,
                             20.0, f"corner {corner} within {CORNER_TOL_M} m")
            assert pv is not None
            await asyncio.sleep(0.5)
            here = await _ned(client)
            assert math.dist(here, corner) < CORNER_TOL_M, (here, corner)
            assert await _cmd(off.is_active(), "is_active")
        await _cmd(off.stop(), "offboard stop")
        await _flight_mode(client, "HOLD", 5.0)
        # goto_location: DO_REPOSITION as COMMAND_INT (AMSL altitude, yaw in degrees)
        home = await until(client.telemetry.subscribe_home, lambda _: True, 5.0, "home")
        lat, lon = ned_offset_to_latlon(home.latitude_deg, home.longitude_deg, 1.0, 1.0)
        await _cmd(client.action.goto_location(lat, lon, home.absolute_altitude_m + 2.5, 0.0),
                   "goto_location")
        await until(client.telemetry.subscribe_position_velocity_ned,
                    lambda v: math.dist((v.position.north_m, v.position.east_m,
                                         v.position.down_m), (1.0, 1.0, -2.5)) < CORNER_TOL_M,
                    20.0, "goto_location reached")
        await _land_and_disarm(client)
    client.run(flow(), 150.0)


def test_mission_upload_fly_then_rtl(client: Client) -> None:
    async def flow() -> None:
        from mavsdk.asyncio.plugins.mission import MissionItem, MissionPlan
        home = await until(client.telemetry.subscribe_home, lambda _: True, 5.0, "home")
        await _cmd(client.action.set_return_to_launch_altitude(RTL_ALT_M), "set RTL alt")
        legs = ((4.0, 0.0), (4.0, 4.0), (0.0, 4.0))
        items = []
        for n, e in legs:
            lat, lon = ned_offset_to_latlon(home.latitude_deg, home.longitude_deg, n, e)
            items.append(MissionItem(latitude_deg=lat, longitude_deg=lon,
                                     relative_altitude_m=3.0, speed_m_s=3.0,
                                     is_fly_through=False, acceptance_radius_m=0.5,
                                     vehicle_action=MissionItem.VehicleAction.NONE))
        await _cmd(client.mission.clear_mission(), "clear_mission")
        await asyncio.wait_for(client.mission.upload_mission(MissionPlan(items)), 20.0)
        down = await asyncio.wait_for(client.mission.download_mission(), 20.0)
        assert len(down.mission_items) == len(items)
        for a, b in zip(items, down.mission_items, strict=True):
            assert a.latitude_deg == pytest.approx(b.latitude_deg, abs=1e-6)
            assert a.longitude_deg == pytest.approx(b.longitude_deg, abs=1e-6)
            assert a.relative_altitude_m == pytest.approx(b.relative_altitude_m, abs=0.01)
        await _cmd(client.mission.set_return_to_launch_after_mission(False), "rtl after")
        await _on_ground_disarmed(client)
        n0, e0, _ = await _ned(client)       # PX4 sets home where it arms on the ground
        await _arm_and_takeoff(client)
        await _cmd(client.mission.start_mission(), "start_mission")
        await _flight_mode(client, "MISSION", 5.0)
        await until(client.mission.subscribe_mission_progress,
                    lambda pr: pr.total == len(items) and pr.current >= pr.total, 60.0,
                    "mission finished")
        assert await _cmd(client.mission.is_mission_finished(), "is_mission_finished")
        n, e, d = await _ned(client)
        assert math.dist((n, e), legs[-1]) < 1.0 and abs(-d - 3.0) < 0.5, (n, e, d)
        # return to launch: climb/keep RTL_RETURN_ALT, fly home, land, auto-disarm
        await _cmd(client.action.return_to_launch(), "return_to_launch")
        await _flight_mode(client, "RETURN_TO_LAUNCH", 5.0)
        await until(client.telemetry.subscribe_in_air, lambda a: not a, 60.0, "RTL landed")
        await until(client.telemetry.subscribe_armed, lambda a: not a, 10.0, "auto-disarm")
        n, e, d = await _ned(client)
        assert math.hypot(n - n0, e - e0) < 1.0 and abs(d) < 0.2, (n, e, d, n0, e0)
    client.run(flow(), 200.0)
