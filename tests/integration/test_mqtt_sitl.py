"""End to end: ``flightcore sitl`` (GCS link) -> ``flightcore mqtt`` -> mosquitto -> subscriber,
and an MQTT arm/disarm back to the vehicle."""

from __future__ import annotations

import json
import time
from pathlib import Path

from tests.integration.sitl_harness import SitlPorts, running_vehicle
from tests.integration.test_mqtt_support import BridgeProc, Mosquitto, MqttTap


def test_sitl_telemetry_and_commands_through_mqtt(tmp_path: Path) -> None:
    ports = SitlPorts.pick(sysid=3)
    stats = tmp_path / "stats.json"
    p = "flightcore/3"
    with Mosquitto() as mq, MqttTap(mq.port) as tap, running_vehicle(ports=ports) as sitl, \
            BridgeProc(mq.broker, "--commands", "--rate", "20", mav_port=ports.gcs_remote,
                       stats=stats) as bridge:
        bridge.wait_ready()
        status = tap.wait(f"{p}/status", lambda m: m.json().get("online")).json()
        assert (status["autopilot"], status["type"], status["mode"], status["armed"]) == \
            ("PX4", "QUADROTOR", "AUTO.LOITER", False)
        gpos = tap.wait(f"{p}/GLOBAL_POSITION_INT").json()
        assert abs(gpos["lat"] / 1e7 - 47.397742) < 1e-3 and gpos["sysid"] == 3
        att = tap.wait(f"{p}/ATTITUDE").json()
        assert all(isinstance(att[k], float) for k in ("roll", "pitch", "yaw"))
        tap.wait(f"{p}/SYS_STATUS")
        deadline = time.monotonic() + 30.0          # the controller design takes a moment
        for cmd, armed in (("arm", True), ("disarm", False)):
            while True:
                sent = time.monotonic()
                tap.publish(f"{p}/cmd", json.dumps({"cmd": cmd}))
                tap.wait(f"{p}/cmd/result", lambda m, c=cmd: m.json()["cmd"] == c
                         and m.json()["forwarded"], after=sent)
                ack = tap.wait(f"{p}/COMMAND_ACK", lambda m: m.json()["command"] == 400,
                               after=sent).json()
                if ack["result"] == 0 or time.monotonic() > deadline:
                    break
                time.sleep(0.5)                     # TEMPORARILY_REJECTED while initialising
            assert ack["result"] == 0 and ack["target_system"] == 254   # our MAVLink identity
            tap.wait(f"{p}/status", lambda m, a=armed: m.json().get("armed") is a, after=sent)
        text = tap.wait(f"{p}/STATUSTEXT").json()       # the vehicle narrates (wording is its own)
        assert isinstance(text["text"], str) and text["text"] and "severity" in text
        # a second bridge on the API link with udpout: it must say HEARTBEAT first (automatic
        # for udpout) before the vehicle answers it
        with BridgeProc(mq.broker, "--prefix", "api", "--types", "ATTITUDE,HEARTBEAT",
                        connect=f"udpout:127.0.0.1:{ports.api}") as api:
            tap.wait("api/3/status", lambda m: m.json().get("online"))
            tap.wait("api/3/ATTITUDE")
            assert api.interrupt() == 0, api.output()
        assert not [m for m in tap.messages if m.topic.startswith("api/3/SYS_STATUS")]
        sitl.check_alive()
        assert bridge.interrupt() == 0, bridge.output()
    s = json.loads(stats.read_text())
    assert s["commands_forwarded"] >= 2 and s["queue_dropped"] == 0, s
    assert s["by_type"]["ATTITUDE"] > s["by_type"]["HEARTBEAT"] > 0, s
