"""``flightcore mqtt`` against a real mosquitto, fed by a fake PX4 vehicle over real UDP."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.conftest import REPO, STARTUP_S, require_tool
from tests.integration.test_mqtt_support import (
    PX4_AUTO_LOITER,
    BridgeProc,
    FakeVehicle,
    Mosquitto,
    MqttTap,
    free_port,
    require_mosquitto,
    wait_until,
)

P = "flightcore/1"


@pytest.fixture
def broker() -> Iterator[Mosquitto]:
    with Mosquitto() as mq:
        yield mq


@pytest.fixture
def tap(broker: Mosquitto) -> Iterator[MqttTap]:
    with MqttTap(broker.port) as t:
        yield t


def test_topics_json_retained_and_clean_stop(broker: Mosquitto, tap: MqttTap,
                                             tmp_path: Path) -> None:
    stats = tmp_path / "stats.json"
    with BridgeProc(broker.broker, "--rate", "10", stats=stats) as bridge, \
            FakeVehicle(bridge.mav_port, attitude_hz=100.0) as vehicle:
        bridge.wait_ready()
        vehicle.statustext("Takeoff detected")
        hb = tap.wait(f"{P}/HEARTBEAT").json()
        att = tap.wait(f"{P}/ATTITUDE").json()
        lpos = tap.wait(f"{P}/LOCAL_POSITION_NED").json()
        quat = tap.wait(f"{P}/ATTITUDE_QUATERNION").json()
        text = tap.wait(f"{P}/STATUSTEXT").json()
        status = tap.wait(f"{P}/status").json()
        # a subscriber arriving later gets HEARTBEAT and status from the retained store
        with MqttTap(broker.port, f"{P}/+") as late:
            r_status = late.wait(f"{P}/status", lambda m: m.retain)
            r_hb = late.wait(f"{P}/HEARTBEAT", lambda m: m.retain)
            assert not any(m.retain for m in late.on(f"{P}/ATTITUDE"))
        t_rate = time.monotonic()
        time.sleep(2.0)
        n_att = len([m for m in tap.on(f"{P}/ATTITUDE") if m.at >= t_rate])
        rc = bridge.interrupt()
        assert rc == 0, bridge.output()
    assert set(hb) >= {"t", "sysid", "compid", "type", "autopilot", "base_mode", "custom_mode"}
    assert (hb["sysid"], hb["compid"], hb["autopilot"], hb["type"]) == (1, 1, 12, 2)
    assert hb["custom_mode"] == PX4_AUTO_LOITER
    assert abs(att["t"] - time.time()) < 120 and att["time_boot_ms"] >= 0
    assert (att["roll"], att["pitch"], att["yaw"]) == (0.1, -0.2, 1.5)   # float32 shortest
    assert (lpos["x"], lpos["vx"], lpos["vy"], lpos["vz"]) == (1.0, None, None, 0.0)  # NaN -> null
    assert quat["repr_offset_q"] == [0.0, 0.0, 0.0, 0.0]
    assert text["text"] == "Takeoff detected" and text["severity"] == 6
    assert status["online"] is True and status["state"] == "online"
    assert status["armed"] is False and status["mode"] == "AUTO.LOITER"
    assert (status["autopilot"], status["type"], status["system_status"]) == \
        ("PX4", "QUADROTOR", "STANDBY")
    assert r_status.json()["sysid"] == 1 and r_hb.json()["autopilot"] == 12
    # 100 Hz in, --rate 10 out: far below the input rate (no tight timing bound on a busy box)
    assert 1 <= n_att <= 2.0 * 10 * 2 + 5, n_att
    final = tap.wait(f"{P}/status", lambda m: m.json()["state"] == "offline")
    assert final.json()["reason"] == "bridge stopped" and final.json()["t"] > 0
    s = json.loads(stats.read_text())
    assert s["rate_limited"] > 0 and s["queue_dropped"] == 0 and s["connects"] == 1
    assert_accounted(s)
    assert s["by_type"]["ATTITUDE"] > s["published"] / 4
    assert "flightcore mqtt: received" in "".join(bridge.out)


def test_last_will_on_crash(broker: Mosquitto, tap: MqttTap) -> None:
    with BridgeProc(broker.broker, "--keepalive", "5") as bridge, \
            FakeVehicle(bridge.mav_port, attitude_hz=20.0):
        bridge.wait_ready()
        tap.wait(f"{P}/status", lambda m: m.json()["online"])
        killed = time.monotonic()
        bridge.kill()                                   # SIGKILL: no clean offline
        will = tap.wait(f"{P}/status", lambda m: m.json()["state"] == "offline",
                        timeout_s=20.0, after=killed)
    assert will.json() == {"sysid": 1, "online": False, "state": "offline",
                           "reason": "bridge connection lost"}
    with MqttTap(broker.port, f"{P}/status") as late:  # and it is what the broker retains
        assert late.wait(f"{P}/status", lambda m: m.retain).json()["state"] == "offline"


def test_link_lost_then_back(broker: Mosquitto, tap: MqttTap) -> None:
    with BridgeProc(broker.broker, "--link-timeout", "1") as bridge, \
            FakeVehicle(bridge.mav_port, attitude_hz=20.0) as vehicle:
        bridge.wait_ready()
        tap.wait(f"{P}/status", lambda m: m.json()["online"])
        vehicle.heartbeats = False
        lost = tap.wait(f"{P}/status", lambda m: m.json()["state"] == "lost").json()
        assert lost["online"] is False and lost["mode"] == "AUTO.LOITER"
        back_from = time.monotonic()
        vehicle.heartbeats = True
        tap.wait(f"{P}/status", lambda m: m.json()["state"] == "online", after=back_from)


def test_types_filter_keeps_status(broker: Mosquitto, tap: MqttTap) -> None:
    with BridgeProc(broker.broker, "--types", "ATTITUDE", "--duration", "30") as bridge, \
            FakeVehicle(bridge.mav_port, attitude_hz=50.0):
        bridge.wait_ready()
        tap.wait(f"{P}/ATTITUDE")
        tap.wait(f"{P}/status")
        time.sleep(0.5)
    topics = {m.topic for m in tap.messages}
    assert f"{P}/LOCAL_POSITION_NED" not in topics and f"{P}/HEARTBEAT" not in topics


def test_missing_broker_is_one_clear_error() -> None:
    port = free_port()                               # nothing listens there
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "mqtt", "--connect",
                           f"udpin:127.0.0.1:{free_port()}", "--broker",
                           f"127.0.0.1:{port}"], cwd=REPO, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("flightcore: error: cannot connect to the MQTT broker")
    assert f"127.0.0.1:{port}" in lines[0] and "--retry" in lines[0]


def test_retry_waits_for_broker_and_survives_restart(tmp_path: Path) -> None:
    require_mosquitto()
    port = free_port()
    stats = tmp_path / "stats.json"
    with BridgeProc(f"127.0.0.1:{port}", "--retry", "--queue", "10", stats=stats) as bridge, \
            FakeVehicle(bridge.mav_port, attitude_hz=20.0):
        # the bridge is retrying (it says so; when depends on its start-up time, i.e. on the
        # machine's load), reading MAVLink, overflowing its queue
        wait_until(lambda: "cannot connect to the MQTT broker" in "".join(bridge.err),
                   STARTUP_S, "the bridge's first failed connect")
        time.sleep(1.0)
        assert bridge.proc is not None and bridge.proc.poll() is None, bridge.output()
        with Mosquitto(port) as mq, MqttTap(mq.port) as tap:
            tap.wait(f"{P}/status", lambda m: m.json()["online"], timeout_s=30.0)
        # broker gone: the bridge keeps running and comes back on a new broker on that port
        time.sleep(0.5)
        assert bridge.proc.poll() is None, bridge.output()
        with Mosquitto(port) as mq, MqttTap(mq.port) as tap:
            tap.wait(f"{P}/ATTITUDE", timeout_s=30.0)
            tap.wait(f"{P}/status", lambda m: m.json()["online"], timeout_s=30.0)
            rc = bridge.interrupt()
    assert rc == 0, bridge.output()
    s = json.loads(stats.read_text())
    assert s["connects"] >= 2 and s["connect_failures"] >= 1, s
    assert s["queue_dropped"] > 0, s         # oldest dropped while no broker, reader unblocked
    assert_accounted(s)


def assert_accounted(s: dict) -> None:
    """Every message the reader decoded is published, limited, filtered, dropped or lost."""
    fates = ("published", "rate_limited", "filtered", "queue_dropped", "unconfirmed",
             "left_in_queue", "encode_errors")
    assert s["received"] == sum(s[k] for k in fates), s


def test_commands_are_off_by_default(broker: Mosquitto, tap: MqttTap) -> None:
    with BridgeProc(broker.broker) as bridge, \
            FakeVehicle(bridge.mav_port, attitude_hz=20.0) as vehicle:
        bridge.wait_ready()
        tap.wait(f"{P}/status")
        tap.publish(f"{P}/cmd", json.dumps({"cmd": "arm"}))
        time.sleep(1.0)
        assert vehicle.commands == []
        assert tap.on(f"{P}/cmd/result") == []


def test_commands_whitelist(broker: Mosquitto, tap: MqttTap) -> None:
    # a retained command is never acted on (it would replay on every (re)subscription)
    tap.publish(f"{P}/cmd", json.dumps({"cmd": "land"}), retain=True)
    with BridgeProc(broker.broker, "--commands") as bridge, \
            FakeVehicle(bridge.mav_port, attitude_hz=20.0) as vehicle:
        bridge.wait_ready()
        tap.wait(f"{P}/status")
        tap.wait(f"{P}/cmd/result", lambda m: "retained" in m.json().get("reason", ""))
        tap.publish(f"{P}/cmd", json.dumps({"cmd": "arm", "id": 7}))
        ok = tap.wait(f"{P}/cmd/result", lambda m: m.json()["cmd"] == "arm").json()
        assert ok["forwarded"] is True and ok["id"] == 7
        wait_until(lambda: any(c.command == 400 for c in vehicle.commands), 10.0, "ARM command")
        tap.wait(f"{P}/status", lambda m: m.json()["armed"] is True)
        tap.wait(f"{P}/COMMAND_ACK", lambda m: m.json()["command"] == 400)
        for bad in (b'{"cmd": "takeoff"}', b"arm", b'{"cmd": "arm", "force": true}',
                    b"[1, 2]"):
            tap.publish(f"{P}/cmd", bad)
        tap.publish("flightcore/9/cmd", json.dumps({"cmd": "rtl"}))
        tap.publish(f"{P}/cmd", json.dumps({"cmd": "hold"}))
        hold = tap.wait(f"{P}/cmd/result", lambda m: m.json()["cmd"] == "hold").json()
        assert hold["forwarded"] is True
        wait_until(lambda: any(c.command == 176 for c in vehicle.commands), 10.0, "hold")
        unknown = tap.wait("flightcore/9/cmd/result").json()
        assert unknown["forwarded"] is False and "sysid 9" in unknown["reason"]
        rejected = [m.json() for m in tap.on(f"{P}/cmd/result") if not m.json()["forwarded"]]
        reasons = " | ".join(r["reason"] for r in rejected)
        assert len(rejected) == 5, reasons
        for part in ("retained", "not allowed", "not JSON", "unexpected key", "JSON object"):
            assert part in reasons, reasons
    cmds = [c.command for c in vehicle.commands]
    assert cmds.count(400) == 1 and cmds.count(176) == 1 and 21 not in cmds, cmds
    hold_cmd = next(c for c in vehicle.commands if c.command == 176)
    assert (hold_cmd.param1, hold_cmd.param2, hold_cmd.param3) == (1.0, 4.0, 3.0)
    assert "rejected" in "".join(bridge.err)


def test_mavlink_port_in_use_is_one_clear_error(broker: Mosquitto) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        proc = subprocess.run([sys.executable, "-m", "tools.cli", "mqtt", "--connect",
                               f"udpin:127.0.0.1:{port}", "--broker", broker.broker],
                              cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot open MAVLink" in lines[0], proc.stderr


def test_broker_credentials(tmp_path: Path) -> None:
    require_mosquitto()
    require_tool(shutil.which("mosquitto_passwd") is not None, "mosquitto_passwd")
    pw = tmp_path / "passwd"
    subprocess.run(["mosquitto_passwd", "-b", "-c", str(pw), "drone", "s3cret"], check=True,
                   capture_output=True, timeout=30)
    port = free_port()
    conf = tmp_path / "mosquitto.conf"
    conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous false\npassword_file {pw}\n"
                    "user root\n")
    with Mosquitto(port, conf) as mq:
        proc = subprocess.run([sys.executable, "-m", "tools.cli", "mqtt", "--connect",
                               f"udpin:127.0.0.1:{free_port()}", "--broker", mq.broker,
                               "--username", "drone", "--retry"], cwd=REPO,
                              capture_output=True, text=True, timeout=60,
                              env=dict(os.environ, FLIGHTCORE_MQTT_PASSWORD="nope"))
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "cannot connect to the MQTT broker" in lines[0], lines
        assert "--username" in lines[0]          # a refusal is final, even with --retry
        assert "s3cret" not in proc.stderr and "nope" not in proc.stderr
        with MqttTap(mq.port, auth=("drone", "s3cret")) as tap, \
                BridgeProc(mq.broker, "--username", "drone",
                           env={"FLIGHTCORE_MQTT_PASSWORD": "s3cret"}) as bridge, \
                FakeVehicle(bridge.mav_port, attitude_hz=20.0):
            tap.wait(f"{P}/status", lambda m: m.json().get("online"))
