"""Fleets without sockets: the in-process MQTT tap, MQTT commands into the vehicle's receiver,
the ``--mqtt`` URL, the fleet table, and the per-vehicle command lines of ``sitl --count`` and
``fly --fleet``."""

from __future__ import annotations

import json
import math
from collections import deque
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mav

from bridge.geo import Geo, to_ned
from bridge.mqtt_commands import CommandRequest, to_mavlink
from bridge.mqtt_options import MqttBridgeError
from bridge.mqtt_queue import DropOldestQueue, RateLimiter
from bridge.mqtt_reader import Sample
from bridge.mqtt_tap import TapReader
from bridge.mqtt_vehicle import MqttUrl, VehicleMqtt, parse_mqtt_url, vehicle_options
from bridge.streams import LinkKind
from tools.cli import build_parser
from tools.fleet.monitor import FleetView, json_line, table_lines

VEHICLE = mav.MAVLink(None, srcSystem=7, srcComponent=1)


def sent(msg: Any) -> Any:
    """``msg`` as the runner holds it after sending (packed: its header carries sysid 7)."""
    msg.pack(VEHICLE)
    return msg


def heartbeat(armed: bool = False) -> Any:
    return sent(mav.MAVLink_heartbeat_message(2, 12, 128 if armed else 0, (4 << 16) | (3 << 24),
                                              3, 3))


def attitude(t_ms: int) -> Any:
    return sent(mav.MAVLink_attitude_message(t_ms, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))


def make_tap(inbox: deque[Any] | None = None, rate_hz: float = 10.0,
             telemetry_size: int = 100) -> tuple[TapReader, DropOldestQueue[Sample],
                                                 DropOldestQueue[Sample]]:
    events: DropOldestQueue[Sample] = DropOldestQueue(16)
    tel: DropOldestQueue[Sample] = DropOldestQueue(telemetry_size)

    def inject(m: Any) -> bool:
        if inbox is None or len(inbox) >= 2:
            return False
        inbox.append((m, 0))
        return True
    tap = TapReader(events, tel, types=None, limiter=RateLimiter(rate_hz), inject=inject)
    tap.start()
    return tap, events, tel


def test_tap_sorts_like_the_socket_reader() -> None:
    tap, events, tel = make_tap()
    tap.feed(heartbeat())
    for i in range(100):             # 100 ATTITUDE in one go: the limiter passes the first only
        tap.feed(attitude(i))
    ev, te = events.drain(), tel.drain()
    assert [s.name for s in ev] == ["HEARTBEAT"] and ev[0].msg.get_srcSystem() == 7
    assert [s.name for s in te] == ["ATTITUDE"]
    assert tap.stats.received == 101 and tap.stats.rate_limited == 99
    assert tap.stats.by_type == {"HEARTBEAT": 1, "ATTITUDE": 100}
    tap.stop()
    tap.feed(heartbeat())            # after stop: ignored
    assert tap.stats.received == 101


def test_tap_queue_bounded_drops_counted() -> None:
    tap, _, tel = make_tap(rate_hz=0.0, telemetry_size=10)
    for i in range(25):
        tap.feed(attitude(i))
    assert len(tel) == 10 and tel.dropped == 15


def test_mqtt_command_becomes_a_real_command_long_the_vehicle_acks() -> None:
    """An MQTT "arm" goes into the receiver as a parsed COMMAND_LONG from 254/191 and the
    vehicle's own command handler (PX4 Commander::handle_command semantics) decides and ACKs."""
    from bridge.lockstep import Lockstep
    from bridge.mqtt_codec import VehicleStatus
    sim = Lockstep()
    inbox: deque[Any] = deque()
    tap, _, _ = make_tap(inbox)
    hb = heartbeat()
    status = VehicleStatus.from_heartbeat(hb, 0.0)
    cmd = to_mavlink(CommandRequest("arm"), status)
    tap.send_command_long(1, 1, cmd.command, cmd.params)
    (msg, link), = inbox
    assert msg.get_type() == "COMMAND_LONG" and link == 0
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (254, 191)
    sim.vehicle.handle(msg, link)
    sim._collect()
    ack = sim.messages("COMMAND_ACK")[-1]
    assert ack.command == mav.MAV_CMD_COMPONENT_ARM_DISARM
    assert ack.result == mav.MAV_RESULT_ACCEPTED and sim.vehicle.armed
    assert (ack.target_system, ack.target_component) == (254, 191)
    # the same validation as any MAVLink command: an out-of-range arm parameter is denied
    inbox.clear()
    tap.send_command_long(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, (math.nan,) + (0.0,) * 6)
    sim.vehicle.handle(*inbox.popleft())
    sim._collect()
    assert sim.messages("COMMAND_ACK")[-1].result == mav.MAV_RESULT_DENIED
    tap.send_command_long(1, 1, 400, (1.0,) + (0.0,) * 6)
    tap.send_command_long(1, 1, 400, (1.0,) + (0.0,) * 6)
    with pytest.raises(RuntimeError):             # receiver full: refused, counted
        tap.send_command_long(1, 1, 400, (1.0,) + (0.0,) * 6)
    assert tap.injected == 4 and tap.inject_refused == 1


def test_tap_without_receiver_cannot_command() -> None:
    events: DropOldestQueue[Sample] = DropOldestQueue(4)
    tap = TapReader(events, events, types=None, limiter=RateLimiter(0))
    with pytest.raises(RuntimeError):
        tap.send_command_long(1, 1, 400, (1.0,) * 7)


def test_vehicle_mqtt_publishes_the_gcs_link_only() -> None:
    opts = vehicle_options(MqttUrl("127.0.0.1", 1883), 7)
    pub = VehicleMqtt(opts, inbox=deque())
    gcs, api = SimpleNamespace(kind=LinkKind.GCS), SimpleNamespace(kind=LinkKind.API)
    pub.on_send(heartbeat(), gcs)
    assert pub.early == 1                        # before the publisher is up: counted
    events: DropOldestQueue[Sample] = DropOldestQueue(16)
    tel: DropOldestQueue[Sample] = DropOldestQueue(16)
    tap = pub._make_tap(events, tel, RateLimiter(10.0))
    tap.start()
    pub.on_send(heartbeat(), api)                # API link: not published
    pub.on_send(heartbeat(), gcs)
    assert len(events) == 1
    assert opts.retry and opts.sysid == opts.commands_for == 7
    assert opts.client_id.startswith("flightcore-sitl-7-")


@pytest.mark.parametrize(("url", "want"), [
    ("mqtt://127.0.0.1", MqttUrl("127.0.0.1", 1883, None, "flightcore")),
    ("mqtt://bob@broker.local:1884/fleet/a", MqttUrl("broker.local", 1884, "bob", "fleet/a")),
    ("mqtt://[::1]:1885/", MqttUrl("::1", 1885, None, "flightcore")),
])
def test_mqtt_url(url: str, want: MqttUrl) -> None:
    assert parse_mqtt_url(url) == want


@pytest.mark.parametrize("url", ["tcp://h:1", "mqtt://u:pw@h:1", "mqtt://h:99999",
                                 "mqtt://:1883", "mqtt://h/a/#", "mqtt://h/p?x=1"])
def test_bad_mqtt_url(url: str) -> None:
    with pytest.raises(MqttBridgeError):
        parse_mqtt_url(url)


def payload(**kw: Any) -> bytes:
    return json.dumps(kw).encode()


def test_fleet_view_rows() -> None:
    v = FleetView("fc", window_s=5.0)
    v.update("fc/2/status", payload(state="online", mode="OFFBOARD", armed=True), 0.0)
    v.update("fc/2/GLOBAL_POSITION_INT", payload(lat=473977420, lon=85455940,
                                                 relative_alt=2500, vx=300, vy=-400, vz=0), 1.0)
    v.update("fc/2/SYS_STATUS", payload(battery_remaining=87, voltage_battery=16100), 2.0)
    v.update("fc/2/STATUSTEXT", payload(text="Takeoff detected", severity=6), 3.0)
    v.update("fc/1/status", payload(state="offline", online=False), 0.0, retained=True)
    v.update("fc/1/HEARTBEAT", b"not json", 0.5)
    v.update("fc/2/cmd", payload(cmd="land"), 3.5)           # commands are not telemetry
    v.update("other/3/status", payload(state="online"), 1.0)  # another prefix
    v.update("fc/x/status", payload(state="online"), 1.0)
    r1, r2 = v.rows(4.0)
    assert (r1.sysid, r1.state, r1.link_age_s) == (1, "offline", 3.5)
    assert (r2.mode, r2.armed, r2.lat_deg, r2.lon_deg, r2.rel_alt_m) == \
        ("OFFBOARD", True, 47.397742, 8.545594, 2.5)
    assert r2.speed_m_s == pytest.approx(5.0) and r2.battery_pct == 87
    assert r2.battery_v == pytest.approx(16.1) and r2.text == "Takeoff detected"
    assert r2.msg_rate_hz == pytest.approx(4 / 4.0) and r2.link_age_s == pytest.approx(1.0)
    assert v.bad == 0                     # HEARTBEAT has no handler: its payload is not parsed
    v.update("fc/2/STATUSTEXT", b"[1,2]", 4.0)
    assert v.bad == 1
    assert v.rows(100.0)[1].msg_rate_hz == 0.0
    lines = table_lines(v.rows(4.0), width=200)
    assert lines[0].split()[:3] == ["sysid", "state", "mode"] and len(lines) == 3
    assert "ARMED" in lines[2] and "87% 16.1V" in lines[2] and "Takeoff detected" in lines[2]
    doc = json.loads(json_line(v.rows(4.0), 1e9))
    assert doc["count"] == 2 and doc["vehicles"][1]["lat_deg"] == 47.397742


def parse(*argv: str) -> Any:
    return build_parser().parse_args(list(argv))


def test_sitl_count_vehicle_k_is_instance_k(tmp_path: Path) -> None:
    from tools.fleet.group import plan_group
    plans = plan_group(parse("sitl", "--count", "3", "--spacing", "10"), tmp_path)
    assert [p.sysid for p in plans] == [1, 2, 3]
    a = plans[2].argv
    def val(flag: str) -> str:
        return a[a.index(flag) + 1]
    assert (val("--gcs-port"), val("--gcs-remote"), val("--api-port"), val("--api-remote")) \
        == ("18572", "127.0.0.1:14552", "14582", "127.0.0.1:14542")
    home = a[a.index("--home") + 1:a.index("--home") + 4]
    n, e, d = to_ned(Geo(47.397742, 8.545594, 488.0), *map(float, home))
    assert abs(n) < 1e-3 and e == pytest.approx(20.0, abs=1e-3) and abs(d) < 1e-3
    assert "--mqtt" not in a and val("--stats-json").endswith("vehicle_2.json")


def test_sitl_count_offsets_explicit_ports_and_passes_options(tmp_path: Path) -> None:
    from tools.fleet.group import plan_group
    plans = plan_group(parse("sitl", "--count", "2", "--sysid", "10", "--gcs-port", "30000",
                             "--gcs-remote", "127.0.0.1:31000", "--api-port", "32000",
                             "--api-remote", "127.0.0.1:33000", "--mqtt",
                             "mqtt://127.0.0.1:1883/x", "--commands", "--speed", "2",
                             "--log", str(tmp_path / "f.tlog")), tmp_path)
    a = plans[1].argv
    assert plans[1].sysid == 11
    for flag, want in (("--gcs-port", "30001"), ("--gcs-remote", "127.0.0.1:31001"),
                       ("--api-port", "32001"), ("--api-remote", "127.0.0.1:33001"),
                       ("--mqtt", "mqtt://127.0.0.1:1883/x"), ("--speed", "2.0"),
                       ("--log", str(tmp_path / "f_11.tlog"))):
        assert a[a.index(flag) + 1] == want, flag
    assert "--commands" in a


@pytest.mark.parametrize("argv", [("--count", "0"), ("--count", "2", "--spacing", "-1"),
                                  ("--count", "2", "--sysid", "255"),
                                  ("--count", "2", "--mqtt", "http://x"),
                                  ("--count", "2", "--commands")])
def test_sitl_count_bad_values(argv: tuple[str, ...], tmp_path: Path) -> None:
    from flightcore.errors import FlightcoreError
    from tools.fleet.group import plan_group
    with pytest.raises(FlightcoreError):
        plan_group(parse("sitl", *argv), tmp_path)


def test_fly_fleet_vehicle_k_on_port_plus_k(tmp_path: Path) -> None:
    from tools.fleet.fly import fleet_argv
    from tools.fly.urls import parse_url
    args = parse("fly", "circle", "--fleet", "3", "--connect", "udpin:127.0.0.1:24540",
                 "--sysid", "4", "--duration", "5", "--log", str(tmp_path / "a.tlog"))
    s = fleet_argv(args, parse_url(args.connect), 2)
    a = s.argv
    assert (s.url, s.sysid, s.offset_east_m) == ("udpin:127.0.0.1:24542", 6, 10.0)
    assert a[a.index("--sysid") + 1] == "6" and a[a.index("--duration") + 1] == "5.0"
    assert a[a.index("--log") + 1] == str(tmp_path / "a_2.tlog") and "--json" in a
    s0 = fleet_argv(parse("fly", "hover", "--fleet", "2", "--no-log"),
                    parse_url("udpin:0.0.0.0:14540"), 1)
    assert s0.sysid is None and "--sysid" not in s0.argv and "--no-log" in s0.argv
    assert s0.url == "udpin:0.0.0.0:14541"


def test_fly_sysid_targets_one_vehicle_on_a_shared_link() -> None:
    """With --sysid only that autopilot's heartbeat locks the link (others are ignored)."""
    from tools.fly.link import Link
    from tools.fly.urls import parse_url
    link = Link(parse_url("udpin:127.0.0.1:1"), target_sysid=3)
    for sysid in (1, 2, 3, 4):
        hb = mav.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
        hb.pack(mav.MAVLink(None, srcSystem=sysid, srcComponent=1))
        link._on_message(hb, 1.0)
    assert link.target == (3, 1) and link.tel.heartbeats == 1


def test_health_table_one_line_per_vehicle() -> None:
    from tools.fleet.group import health_table
    stats = {"rate_hz": 500.0, "ticks": 5000, "deadline_misses": 1, "stalls": 0,
             "jitter_p99_us": 300.0, "jitter_max_us": 2000.0, "cpu_percent": 4.5,
             "mqtt": {"published": 400, "queue_dropped": 3}}
    lines = health_table([{"sysid": 1, "exits": [0], "stats": stats},
                          {"sysid": 2, "exits": [-9], "stats": None}])
    assert lines[0].split()[:2] == ["sysid", "loop_hz"] and len(lines) == 3
    assert lines[1].split() == ["1", "500.0", "5000", "1", "0", "300", "2000", "4.5", "400",
                                "3", "0"]
    assert "no loop health" in lines[2] and "-9" in lines[2]


def test_fleet_flight_rows_and_table() -> None:
    from tools.fleet.fly import FleetFlight, Sortie, render_rows
    s = Sortie(1, "udpin:127.0.0.1:14541", 2, 5.0, ())
    ok = FleetFlight._row(s, SimpleNamespace(returncode=0),
                          json.dumps({"ok": True, "reason": "completed", "rmse_m": 0.012,
                                      "max_error_m": 0.03, "error_samples": 500}))
    bad = FleetFlight._row(Sortie(2, "udpin:127.0.0.1:14542", None, 10.0, ()),
                           SimpleNamespace(returncode=1), "")
    assert ok["ok"] and ok["sysid"] == 2 and ok["offset_east_m"] == 5.0
    assert bad["ok"] is False and "no result (exit 1)" in bad["reason"]
    text = render_rows([ok, bad]).splitlines()
    assert text[0] == "fleet flight FAILED: 2 vehicles"
    assert text[2].split()[:6] == ["1", "2", "5.0", "yes", "0.012", "0.030"]
    assert text[3].split()[:4] == ["2", "-", "10.0", "NO"]


def test_sitl_count_splits_vehicles_over_processes(tmp_path: Path) -> None:
    """--count 5 --processes 2: vehicles 0..2 and 3..4, each process told its block; a host's
    vehicle j gets exactly vehicle j's options (ports, sysid, home of --instance j)."""
    from tools.fleet.group import plan_group, plan_hosts
    from tools.fleet.host import member_options
    args = parse("sitl", "--count", "5", "--processes", "2", "--sysid", "7", "--gcs-port",
                 "30000", "--spacing", "3", "--speed", "2")
    hosts = plan_hosts(args, plan_group(args, tmp_path), tmp_path)
    assert [[v.sysid for v in h.vehicles] for h in hosts] == [[7, 8, 9], [10, 11]]
    assert hosts[1].sysid == "10,11"
    a = hosts[1].argv
    assert a[a.index("--members") + 1] == "3:2" and "--count" not in a
    opts = member_options(parse(*a))
    assert [o.setup.sysid for o, _ in opts] == [10, 11]
    assert [o.gcs_bind[1] for o, _ in opts] == [30003, 30004]
    assert [o.api_bind[1] for o, _ in opts] == [14583, 14584]
    assert opts[0][0].speed == 2.0 and opts[0][1] is None
    east = to_ned(Geo(47.397742, 8.545594, 488.0), *opts[1][0].setup.home)[1]
    assert east == pytest.approx(12.0, abs=1e-3)


def test_sitl_count_default_processes_and_one_per_vehicle(tmp_path: Path) -> None:
    import os

    from tools.fleet.group import plan_group, plan_hosts
    args = parse("sitl", "--count", "3")
    hosts = plan_hosts(args, plan_group(args, tmp_path), tmp_path)
    assert len(hosts) == min(3, os.cpu_count() or 1)
    assert sum(len(h.vehicles) for h in hosts) == 3
    one = parse("sitl", "--count", "3", "--processes", "3")
    assert [len(h.vehicles) for h in plan_hosts(one, plan_group(one, tmp_path), tmp_path)] \
        == [1, 1, 1]


@pytest.mark.parametrize("members", ["x", "1", "-1:2", "0:0", "1:2:3"])
def test_sitl_members_malformed(members: str) -> None:
    from flightcore.errors import FlightcoreError
    from tools.fleet.host import parse_members
    with pytest.raises(FlightcoreError):
        parse_members(members)
