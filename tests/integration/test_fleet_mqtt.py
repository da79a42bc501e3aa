"""Fleets against a real mosquitto: ``flightcore sitl --count N --mqtt``, ``fleet monitor``,
``fly --fleet``, and a broker killed and restarted while a vehicle flies.

Margins are for a loaded 2-core machine: short flights, generous timeouts, tolerances on what
must hold (every sysid, every drop counted), not on speed."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

from bridge.geo import Geo, to_ned
from tests.integration.fleet_harness import FleetProc
from tests.integration.test_mqtt_support import (
    Mosquitto,
    MqttTap,
    free_port,
    require_mosquitto,
    wait_until,
)

CLI = [sys.executable, "-m", "tools.cli"]
FATES = ("published", "rate_limited", "filtered", "queue_dropped", "unconfirmed",
         "left_in_queue", "encode_errors")


def assert_accounted(m: dict[str, Any]) -> None:
    """Every message the vehicle sent on its GCS link is published, limited or dropped."""
    assert m["error"] is None, m
    assert m["received"] == sum(m[k] for k in FATES), m


def test_five_vehicles_publish_under_five_sysids_and_the_monitor_shows_them(
        tmp_path: Path) -> None:
    with Mosquitto() as mq, MqttTap(mq.port, "fleet/#") as tap, \
            FleetProc(5, ("--mqtt", f"mqtt://127.0.0.1:{mq.port}/fleet", "--spacing", "4"),
                      sysid=21) as fleet:
        for sysid in range(21, 26):
            tap.wait(f"fleet/{sysid}/status", lambda m: m.json().get("online"), timeout_s=60.0)
            tap.wait(f"fleet/{sysid}/GLOBAL_POSITION_INT", timeout_s=30.0)
        pos = [tap.on(f"fleet/{s}/GLOBAL_POSITION_INT")[-1].json() for s in range(21, 26)]
        home = Geo(pos[0]["lat"] / 1e7, pos[0]["lon"] / 1e7, 0.0)
        east_m = [to_ned(home, p["lat"] / 1e7, p["lon"] / 1e7, 0.0)[1] for p in pos]
        steps_m = [b - a for a, b in itertools.pairwise(east_m)]
        assert all(abs(s - 4.0) < 0.2 for s in steps_m), steps_m     # homes 4 m apart, east
        mon = subprocess.run([*CLI, "fleet", "monitor", "--broker", mq.broker, "--prefix",
                              "fleet", "--json", "--duration", "4"], capture_output=True,
                             text=True, timeout=60)
        assert mon.returncode == 0, mon.stderr
        last = json.loads(mon.stdout.strip().splitlines()[-1])
        rows = {v["sysid"]: v for v in last["vehicles"]}
        assert sorted(rows) == [21, 22, 23, 24, 25], last
        for v in rows.values():
            assert v["state"] == "online" and v["mode"] == "AUTO.LOITER" and not v["armed"], v
            assert v["msg_rate_hz"] > 1.0 and v["link_age_s"] < 5.0, v
            assert abs(v["lat_deg"] - 47.397742) < 1e-4 and v["battery_pct"] == 100, v
        text = subprocess.run([*CLI, "fleet", "monitor", "--broker", mq.broker, "--prefix",
                               "fleet", "--duration", "2.5"], capture_output=True, text=True,
                              timeout=60)
        table = text.stdout.strip().split("\n\n")[-1].splitlines()
        assert table[0].split()[:2] == ["sysid", "state"] and len(table) == 6, text.stdout
        stats = fleet.stop()
        for sysid in range(21, 26):        # each vehicle says goodbye (retained)
            tap.wait(f"fleet/{sysid}/status", lambda m: m.json().get("state") == "offline")
    assert [v["sysid"] for v in stats["vehicles"]] == [21, 22, 23, 24, 25], fleet.output()
    for v in stats["vehicles"]:
        assert v["exits"] == [0] and v["stats"]["ticks"] > 0, v
        assert v["stats"]["mqtt"]["connects"] == 1, v
        assert_accounted(v["stats"]["mqtt"])
    assert "fleet loop health" in fleet.output()


def test_one_vehicle_dies_the_others_fly_on() -> None:
    with FleetProc(2, ("--restart", "1")) as fleet:
        first, second = fleet.pids()
        subprocess.run(["kill", "-9", str(first)], check=True)
        wait_until(lambda: any("exited on its own" in ln for ln in fleet.lines), 30.0,
                   "the supervisor to report the crash")
        wait_until(lambda: sum(ln.startswith("flightcore sitl: ready") for ln in fleet.lines)
                   >= 3, 60.0, "the restarted vehicle")
        assert second in fleet.pids()
        stats = fleet.stop()
    v0, v1 = stats["vehicles"]
    assert v0["exits"][0] == -9 and v0["restarts"] == 1 and v0["exits"][-1] == 0, v0
    assert v1["exits"] == [0] and v1["restarts"] == 0, v1


def test_a_shared_process_has_one_stall_watchdog() -> None:
    """``--watchdog-ms`` reaches the fleet host: its one control thread is watched (bound
    0.02 ms: every tick counts as late), reported with the host's first vehicle."""
    from pymavlink import mavutil

    from tests.conftest import STARTUP_S
    with FleetProc(2, ("--processes", "1", "--watchdog-ms", "0.02")) as fleet:
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{fleet.gcs_remote}")
        try:      # HOME_POSITION: vehicle 1's design is done, its loop health (and the
            # watchdog) record from then on
            home = gcs.recv_match(type="HOME_POSITION", blocking=True, timeout=STARTUP_S)
        finally:
            gcs.close()
        assert home is not None, fleet.output()
        time.sleep(2.0)                  # the watchdog records ticks
        stats = fleet.stop()
    first, second = (v["stats"] for v in stats["vehicles"])
    wd = first["watchdog"]
    assert wd["bound_ms"] == 0.02 and wd["count"] > 0 and wd["stalls"], wd
    assert "watchdog" not in second, second.keys()


def test_broker_killed_and_restarted_mid_flight_loses_only_counted_messages() -> None:
    require_mosquitto()
    port = free_port()
    mq = Mosquitto(port).start()
    try:
        with MqttTap(port, "kr/#") as tap, \
                FleetProc(1, ("--mqtt", f"mqtt://127.0.0.1:{port}/kr", "--mqtt-rate", "0",
                           "--mqtt-queue", "50"),
                          sysid=9) as fleet:
            tap.client.reconnect_delay_set(0.1, 0.3)    # the subscriber is back at once
            tap.wait("kr/9/status", lambda m: m.json().get("online"), timeout_s=60.0)
            fly = subprocess.Popen([*CLI, "fly", "hover", "--duration", "14", "--no-log",
                                    "--json", "--no-progress", "--connect",
                                    f"udpin:127.0.0.1:{fleet.api_remote}"],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            tap.wait("kr/9/status", lambda m: m.json().get("armed") is True, timeout_s=90.0)
            time.sleep(2.0)
            mq.stop()                                       # the broker dies mid-flight
            time.sleep(3.0)
            mq = Mosquitto(port).start()                    # and comes back on the same port
            back = time.monotonic()
            tap.wait("kr/9/ATTITUDE", after=back, timeout_s=60.0)
            out, err = fly.communicate(timeout=180)
            assert fly.returncode == 0, err[-3000:]
            result = json.loads(out)
            assert result["ok"] and result["rmse_m"] < 0.2, result
            got = Counter(m.topic.split("/")[-1] for m in tap.messages
                          if not m.retain and m.topic.count("/") == 2
                          and not m.topic.endswith("/status"))
            stats = fleet.stop()
    finally:
        mq.stop()
    v, = stats["vehicles"]
    m = v["stats"]["mqtt"]
    assert_accounted(m)
    assert m["connects"] >= 2 and m["queue_dropped"] > 0, m     # 3 s away, 50 queued
    # What the subscriber got is what was published, minus at most what was in flight when
    # the broker died (QoS 0: written to the socket, counted as published, never delivered)
    # and what was published on the new broker before the subscriber was back (< 0.3 s).
    # A publish that raised when the broker died is counted "unconfirmed", not published,
    # though its bytes may have reached the broker and the subscriber: the lower bound.
    lost = m["published"] - sum(got.values())
    print(f"published {m['published']} dropped {m['queue_dropped']} lost {lost}")
    assert -m["unconfirmed"] <= lost <= 0.02 * m["published"] + 60, (lost, m)
    assert m["by_type"]["ATTITUDE"] >= got["ATTITUDE"] > 0.5 * m["by_type"]["ATTITUDE"], m
    assert v["exits"] == [0] and v["stats"]["ticks"] > 0, v


def test_fly_fleet_three_vehicles_at_once() -> None:
    with FleetProc(3, ("--spacing", "6")) as fleet:
        t0 = time.monotonic()
        fly = subprocess.run([*CLI, "fly", "hover", "--duration", "3", "--fleet", "3",
                              "--spacing", "6", "--no-log", "--json", "--connect",
                              f"udpin:127.0.0.1:{fleet.api_remote}", "--sysid", "1"],
                             capture_output=True, text=True, timeout=300)
        wall_s = time.monotonic() - t0
        stats = fleet.stop()
    assert fly.returncode == 0, fly.stderr[-4000:]
    doc = json.loads(fly.stdout)
    # at once, not one after the other: the whole took less than two of its flights
    assert wall_s < 2.0 * max(v["duration_s"] for v in doc["vehicles"]), wall_s
    assert doc["ok"] and [v["sysid"] for v in doc["vehicles"]] == [1, 2, 3], doc
    for v in doc["vehicles"]:
        assert v["ok"] and v["landed"] and v["rmse_m"] < 0.2 and v["error_samples"] > 20, v
        assert v["offset_east_m"] == 6.0 * v["vehicle"]
    for v in stats["vehicles"]:
        assert v["exits"] == [0] and v["stats"]["vehicle"].get("rx_position_target", 0) > 50, v


def test_mqtt_commands_go_into_the_vehicle_receiver_only_with_commands() -> None:
    with Mosquitto() as mq, MqttTap(mq.port, "c/#") as tap, \
            FleetProc(2, ("--mqtt", f"mqtt://127.0.0.1:{mq.port}/c", "--commands"),
                      sysid=4) as fleet:
        tap.wait("c/5/status", lambda m: m.json().get("online"), timeout_s=60.0)
        deadline = time.monotonic() + 60.0            # the controller design takes a moment
        while True:
            sent = time.monotonic()
            tap.publish("c/5/cmd", json.dumps({"cmd": "arm", "id": "a1"}))
            res = tap.wait("c/5/cmd/result", lambda m: m.json()["id"] == "a1", after=sent)
            assert res.json()["forwarded"] is True, res.json().get("reason")
            ack = tap.wait("c/5/COMMAND_ACK", lambda m: m.json()["command"] == 400,
                           after=sent).json()
            if ack["result"] == 0 or time.monotonic() > deadline:
                break
            time.sleep(0.5)                            # TEMPORARILY_REJECTED while booting
        # the vehicle's own ACK, addressed to the identity the MQTT side speaks with
        assert (ack["result"], ack["target_system"], ack["target_component"]) == (0, 254, 191)
        tap.wait("c/5/status", lambda m: m.json().get("armed") is True, after=sent)
        assert not any(m.json().get("armed") for m in tap.on("c/4/status"))   # only sysid 5
        sent = time.monotonic()
        tap.publish("c/5/cmd", json.dumps({"cmd": "takeoff"}))                # not whitelisted
        bad = tap.wait("c/5/cmd/result", after=sent).json()
        assert bad["forwarded"] is False and "not allowed" in bad["reason"], bad
        tap.publish("c/5/cmd", json.dumps({"cmd": "disarm"}))
        tap.wait("c/5/status", lambda m: m.json().get("armed") is False, after=sent)
        stats = fleet.stop()
    m = stats["vehicles"][1]["stats"]["mqtt"]
    assert m["commands_injected"] >= 2 and m["commands_rejected"] == 1, m
    assert stats["vehicles"][1]["stats"]["vehicle"]["rx_command"] >= 2, stats


def test_mqtt_commands_are_off_by_default() -> None:
    with Mosquitto() as mq, MqttTap(mq.port, "o/#") as tap, \
            FleetProc(1, ("--mqtt", f"mqtt://127.0.0.1:{mq.port}/o"), sysid=3):
        tap.wait("o/3/status", lambda m: m.json().get("online"), timeout_s=60.0)
        tap.publish("o/3/cmd", json.dumps({"cmd": "arm"}))
        time.sleep(2.0)
        assert tap.on("o/3/cmd/result") == [] and tap.on("o/3/COMMAND_ACK") == []


def test_fly_sysid_on_a_link_two_vehicles_share() -> None:
    """Two vehicles send their API link to the same port; ``fly --sysid 2`` flies only
    sysid 2 (the other ignores setpoints and commands addressed to another system)."""
    from tests.integration.sitl_harness import SitlPorts, SitlVehicle
    from tests.ports import distinct_free_ports
    g1, r1, a1, g2, r2, a2, shared = distinct_free_ports(7)
    with SitlVehicle(SitlPorts(g1, r1, a1, shared, sysid=1)) as one, \
            SitlVehicle(SitlPorts(g2, r2, a2, shared, sysid=2)) as two:
        fly = subprocess.run([*CLI, "fly", "hover", "--duration", "3", "--sysid", "2",
                              "--no-log", "--json", "--no-progress", "--connect",
                              f"udpin:127.0.0.1:{shared}"],
                             capture_output=True, text=True, timeout=300)
        one.stop()
        two.stop()
    assert fly.returncode == 0, fly.stderr[-3000:]
    doc = json.loads(fly.stdout)
    assert doc["ok"] and doc["rmse_m"] < 0.2, doc
    assert "sysid 2" in fly.stderr
    assert one.stats is not None and two.stats is not None
    assert two.stats["vehicle"].get("rx_position_target", 0) > 50, two.stats["vehicle"]
    assert one.stats["vehicle"].get("rx_position_target", 0) == 0, one.stats["vehicle"]
    assert one.stats["vehicle"].get("not_for_us", 0) > 50, one.stats["vehicle"]


def test_a_failsafe_in_a_shared_process_leaves_the_other_vehicles_flying() -> None:
    """Three vehicles in one process (one control loop): sysid 1 loses two rotors in flight and
    is terminated by its failsafe while sysids 2 and 3 fly a hover to the end."""
    from types import SimpleNamespace

    from tests.integration.test_failsafes import TERMINATION, Gcs, mavlink
    with FleetProc(3, ("--processes", "1")) as fleet:
        assert len(fleet.pids()) == 1
        g = Gcs(SimpleNamespace(ports=SimpleNamespace(api_remote=fleet.api_remote),
                                check_alive=lambda: None))    # type: ignore[arg-type]
        try:
            g.ready()
            fly = subprocess.Popen([*CLI, "fly", "hover", "--duration", "8", "--fleet", "2",
                                    "--no-log", "--json", "--connect",
                                    f"udpin:127.0.0.1:{fleet.api_remote + 1}", "--sysid", "2"],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            g.set_param("CBRK_FLIGHTTERM", 0)
            g.set_param("SYS_FAILURE_EN", 1)
            g.takeoff(4.0)
            g.sleep(4.5)                            # past COM_SPOOLUP_TIME + 3 s of arming
            for motor in (1, 2):
                g.accept(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SYSTEM_MOTOR,
                         mavlink.FAILURE_TYPE_OFF, motor)
            g.wait_mode(TERMINATION, 10.0)
            out, err = fly.communicate(timeout=300)
        finally:
            g.close()
        stats = fleet.stop()
    assert fly.returncode == 0, err[-4000:]
    doc = json.loads(out)
    assert doc["ok"] and [v["sysid"] for v in doc["vehicles"]] == [2, 3], doc
    for v in doc["vehicles"]:
        assert v["ok"] and v["landed"] and v["rmse_m"] < 0.2, v
    assert [v["process"] for v in stats["vehicles"]] == [0, 0, 0], stats
    for v in stats["vehicles"]:
        assert v["exits"] == [0] and v["stats"]["handler_errors"] == 0, v
