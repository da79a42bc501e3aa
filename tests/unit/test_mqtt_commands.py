"""MQTT command whitelist and its COMMAND_LONG mapping; CLI option checks (no sockets)."""

from __future__ import annotations

import argparse
import json
import math

import pytest

from bridge.mqtt import BridgeOptions, MqttBridgeError, check_options
from bridge.mqtt_codec import LinkState, VehicleStatus
from bridge.mqtt_commands import (
    CommandRejectedError,
    CommandRequest,
    parse_request,
    result_payload,
    to_mavlink,
)
from flightcore.errors import FlightcoreError
from tools import mqtt_cli


def vehicle(autopilot: int = 12, vtype: int = 2) -> VehicleStatus:
    return VehicleStatus(1, 1, LinkState.ONLINE, False, "AUTO.LOITER", "PX4", "QUADROTOR",
                         "STANDBY", 1, 0, autopilot, vtype, 0.0)


@pytest.mark.parametrize("name", ["arm", "disarm", "land", "rtl", "hold"])
def test_whitelisted(name: str) -> None:
    req = parse_request(json.dumps({"cmd": name, "id": "a1"}).encode())
    assert req == CommandRequest(name, "a1")


@pytest.mark.parametrize(("payload", "why"), [
    (b'{"cmd": "takeoff"}', "not allowed"),
    (b'{"cmd": "ARM"}', "not allowed"),
    (b'{"cmd": 400}', "not allowed"),
    (b'{"cmd": "arm", "param2": 21196}', "unexpected key"),
    (b'{"command": "arm"}', "unexpected key"),
    (b"arm", "not JSON"),
    (b"\xff\xfe", "not JSON"),
    (b'"arm"', "JSON object"),
    (b'{"cmd": "arm", "id": [1]}', "id must be"),
    (b'{"cmd": "arm", "id": true}', "id must be"),
    (b'{"cmd": "arm", "id": "' + b"x" * 100 + b'"}', "id must be"),
    (b'{"cmd": "arm", "id": "' + b"x" * 300 + b'"}', "bytes"),
])
def test_rejected(payload: bytes, why: str) -> None:
    with pytest.raises(CommandRejectedError, match=why):
        parse_request(payload)


def test_retained_rejected() -> None:
    with pytest.raises(CommandRejectedError, match="retained"):
        parse_request(b'{"cmd": "land"}', retained=True)


def test_mavlink_mapping_px4() -> None:
    v = vehicle()
    arm = to_mavlink(CommandRequest("arm"), v)
    assert (arm.command, arm.params[0], arm.params[1]) == (400, 1.0, 0.0)   # never forced
    assert to_mavlink(CommandRequest("disarm"), v).params[:2] == (0.0, 0.0)
    land = to_mavlink(CommandRequest("land"), v)
    assert land.command == 21 and all(math.isnan(p) for p in land.params[3:])
    assert to_mavlink(CommandRequest("rtl"), v).command == 20
    hold = to_mavlink(CommandRequest("hold"), v)
    assert (hold.command, hold.params[:3]) == (176, (1.0, 4.0, 3.0))


def test_hold_ardupilot_and_unknown() -> None:
    copter = to_mavlink(CommandRequest("hold"), vehicle(3, 2))
    assert (copter.command, copter.params[:2]) == (176, (1.0, 5.0))        # LOITER
    rover = to_mavlink(CommandRequest("hold"), vehicle(3, 10))
    assert rover.params[1] == 4.0                                            # HOLD
    with pytest.raises(CommandRejectedError, match="hold"):
        to_mavlink(CommandRequest("hold"), vehicle(0, 2))


def test_result_payload() -> None:
    r = result_payload(1.0, 1, CommandRequest("arm", 3), False, "nope")
    assert r == {"t": 1.0, "sysid": 1, "cmd": "arm", "id": 3, "forwarded": False,
                 "reason": "nope"}
    assert result_payload(1.0, 1, None, False, "bad")["cmd"] is None


@pytest.mark.parametrize(("kw", "why"), [
    ({"mavlink_url": "flight.tlog"}, "log files"),
    ({"mavlink_url": "bogus"}, "unknown MAVLink URL"),
    ({"mavlink_url": ""}, "--connect"),
    ({"prefix": "a/#"}, "prefix"),
    ({"prefix": "/a"}, "prefix"),
    ({"rate_hz": -1.0}, "--rate"),
    ({"duration_s": 0.0}, "--duration"),
    ({"sysid": 0}, "--sysid"),
    ({"types": ("ATTITUDE", "HEARTBEET")}, "did you mean HEARTBEAT"),
    ({"broker": ("h", 0)}, "broker"),
])
def test_check_options(kw: dict, why: str) -> None:
    opts = dict(mavlink_url="udpin:127.0.0.1:14550", broker=("127.0.0.1", 1883))
    opts.update(kw)
    with pytest.raises(MqttBridgeError, match=why) as info:
        check_options(BridgeOptions(**opts))
    assert isinstance(info.value, FlightcoreError)


def test_check_options_accepts_urls() -> None:
    for url in ("udpin:0.0.0.0:14550", "udpout:10.0.0.2:14550", "tcp:127.0.0.1:5760",
                "/dev/ttyACM0", "udp:127.0.0.1:14550"):
        check_options(BridgeOptions(url, ("localhost", 1883), types=("ATTITUDE",)))


def test_password_needs_username(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(mqtt_cli.PASSWORD_ENV, "x")
    with pytest.raises(FlightcoreError, match="--username"):
        mqtt_cli.build_options(cli())
    opts = mqtt_cli.build_options(cli("--username", "u", "--tls"))
    assert (opts.username, opts.password, opts.tls) == ("u", "x", True)


def cli(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    mqtt_cli.register(parser.add_subparsers())
    return parser.parse_args(["mqtt", *argv])


def test_cli_options() -> None:
    opts = mqtt_cli.build_options(cli("--broker", "broker.local:1884", "--types",
                                      "attitude, heartbeat", "--rate", "0", "--retry"))
    assert opts.broker == ("broker.local", 1884) and opts.types == ("ATTITUDE", "HEARTBEAT")
    assert opts.rate_hz == 0.0 and opts.retry and not opts.commands
    assert opts.mavlink_url == "udpin:127.0.0.1:14550" and opts.prefix == "flightcore"
    assert mqtt_cli.parse_broker("mqtt.example") == ("mqtt.example", 1883)
    opts = mqtt_cli.build_options(cli("--rate-for", "attitude=50,SYS_STATUS=0",
                                      "--rate-for", "GLOBAL_POSITION_INT=2"))
    assert opts.rate_for == {"ATTITUDE": 50.0, "SYS_STATUS": 0.0, "GLOBAL_POSITION_INT": 2.0}


@pytest.mark.parametrize("argv", [("--broker", "host:x"), ("--broker", ":1883"),
                                  ("--broker", "h:70000"), ("--queue", "0"),
                                  ("--types", ","), ("--link-timeout", "0"),
                                  ("--connect", "nonsense"), ("--cafile", "/no/such.pem"),
                                  ("--rate-for", "ATTITUDE"), ("--rate-for", "ATTITUDE=x"),
                                  ("--rate-for", "ATTITUDE=-1"), ("--rate-for", "ATITUDE=5"),
                                  ("--rate-for", "=5")])
def test_cli_errors(argv: tuple[str, ...]) -> None:
    with pytest.raises(FlightcoreError):
        mqtt_cli.build_options(cli(*argv))
