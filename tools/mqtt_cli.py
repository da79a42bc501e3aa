"""``flightcore mqtt``: publish a MAVLink link's telemetry to an MQTT broker (``bridge.mqtt``)."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from typing import Any

from flightcore.errors import FlightcoreError

DEFAULT_CONNECT = "udpin:127.0.0.1:14550"
PASSWORD_ENV = "FLIGHTCORE_MQTT_PASSWORD"


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "mqtt", help="publish MAVLink telemetry to MQTT (flightcore/<sysid>/<MSG_NAME>)",
        description="Read MAVLink from any pymavlink URL and publish every message as flat JSON "
                    "to <prefix>/<sysid>/<MSG_NAME>, plus a retained <prefix>/<sysid>/status "
                    "(last will: offline). Commands from MQTT are off unless --commands.")
    p.add_argument("--connect", default=DEFAULT_CONNECT, metavar="URL",
                   help="pymavlink URL: udpin:HOST:PORT (default %(default)s, where "
                        "flightcore sitl's GCS link sends), udpout:, tcp:, tcpin:, /dev/ttyUSB0")
    p.add_argument("--baud", type=int, default=57600, help="serial baud rate")
    p.add_argument("--broker", default="127.0.0.1:1883", metavar="HOST:PORT",
                   help="MQTT broker (default %(default)s)")
    p.add_argument("--username", default=None,
                   help=f"MQTT user name; the password is read from ${PASSWORD_ENV}")
    p.add_argument("--tls", action="store_true", help="TLS to the broker (system CAs)")
    p.add_argument("--cafile", default=None, metavar="PEM",
                   help="CA bundle for the broker certificate (implies --tls)")
    p.add_argument("--prefix", default="flightcore", help="topic prefix (default %(default)s)")
    p.add_argument("--rate", type=float, default=10.0, metavar="HZ",
                   help="max rate per telemetry topic, 0 = no limit (default %(default)s); "
                        "HEARTBEAT, STATUSTEXT, COMMAND_ACK and other events are never limited")
    p.add_argument("--rate-for", action="append", default=[], metavar="MSG=HZ[,MSG=HZ]",
                   help="per-message limits overriding --rate, e.g. ATTITUDE=50,SYS_STATUS=1 "
                        "(0 = no limit; repeatable)")
    p.add_argument("--types", default=None, metavar="MSG,...",
                   help="publish only these messages (status is derived regardless)")
    p.add_argument("--heartbeat", action=argparse.BooleanOptionalAction, default=None,
                   help="send a 1 Hz HEARTBEAT on the MAVLink side (default: only for udpout:, "
                        "where the vehicle must hear from us before it sends)")
    p.add_argument("--sysid", type=int, default=None,
                   help="vehicle the last will is for (default: first autopilot HEARTBEAT)")
    p.add_argument("--retry", action="store_true",
                   help="keep reconnecting to the broker with backoff instead of failing")
    p.add_argument("--commands", action="store_true",
                   help='accept {"cmd": "arm|disarm|land|rtl|hold"} on <prefix>/<sysid>/cmd '
                        "and forward it as COMMAND_LONG (anyone who can publish there can!)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="exit after S seconds")
    p.add_argument("--queue", type=int, default=1000,
                   help="reader -> publisher queue size; oldest dropped when full")
    p.add_argument("--link-timeout", type=float, default=5.0, metavar="S",
                   help='status becomes "lost" after S s without a HEARTBEAT')
    p.add_argument("--keepalive", type=int, default=10, metavar="S",
                   help="MQTT keepalive; a killed bridge gets its last will at once, a silent "
                        "host or network after ~1.5 S")
    p.add_argument("--stats-json", default=None, metavar="FILE",
                   help="write counters (received, published, dropped, ...) as JSON on exit")
    p.add_argument("-v", "--verbose", action="store_true", help="log every connect/command")
    p.set_defaults(func=run)


def parse_broker(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``HOST``, port 1883) -> (host, port); FlightcoreError when malformed."""
    host, sep, port_s = text.rpartition(":")
    if not sep:
        host, port_s = text, "1883"
    host = host.strip("[]")
    try:
        port = int(port_s)
    except ValueError:
        raise FlightcoreError(f"--broker {text!r}: port must be an integer") from None
    if not host or not 0 < port < 65536:
        raise FlightcoreError(f"--broker {text!r}: expected HOST:PORT")
    return host, port


def build_options(args: argparse.Namespace) -> Any:
    """BridgeOptions from the parsed CLI (FlightcoreError on bad values)."""
    from bridge.mqtt import BridgeOptions, check_options

    types = None
    if args.types:
        types = tuple(t.strip().upper() for t in args.types.split(",") if t.strip())
        if not types:
            raise FlightcoreError("--types is empty")
    rate_for: dict[str, float] = {}
    for item in (i.strip() for chunk in args.rate_for for i in chunk.split(",")):
        if not item:
            continue
        name, sep, hz = item.partition("=")
        try:
            rate_for[name.strip().upper()] = float(hz)
        except ValueError:
            sep = ""
        if not sep or not name.strip():
            raise FlightcoreError(f"--rate-for {item!r}: expected MSG=HZ")
    if args.queue < 1:
        raise FlightcoreError("--queue must be >= 1")
    if not args.link_timeout > 0:
        raise FlightcoreError("--link-timeout must be > 0")
    if args.keepalive < 1:
        raise FlightcoreError("--keepalive must be >= 1")
    password = os.environ.get(PASSWORD_ENV) or None
    if password is not None and not args.username:
        raise FlightcoreError(f"${PASSWORD_ENV} is set but --username is not")
    if args.cafile is not None and not os.path.isfile(args.cafile):
        raise FlightcoreError(f"--cafile {args.cafile}: no such file")
    opts = BridgeOptions(args.connect, parse_broker(args.broker), prefix=args.prefix,
                         rate_hz=args.rate, rate_for=rate_for, types=types, retry=args.retry,
                         commands=args.commands, duration_s=args.duration, sysid=args.sysid,
                         queue_size=args.queue, link_timeout_s=args.link_timeout,
                         keepalive_s=args.keepalive, baud=args.baud, heartbeat=args.heartbeat,
                         username=args.username, password=password, tls=args.tls,
                         cafile=args.cafile)
    check_options(opts)
    return opts


def run(args: argparse.Namespace) -> int:
    from bridge.mqtt import run_bridge

    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="flightcore mqtt: %(message)s", stream=sys.stderr)
    for noisy in ("mqtt", "aiomqtt", "paho"):
        logging.getLogger(noisy).setLevel(logging.ERROR)
    opts = build_options(args)
    try:
        import aiomqtt  # noqa: F401
    except ImportError:
        raise FlightcoreError("aiomqtt is not installed (pip install 'flightcore[mqtt]')") \
            from None
    stats = run_bridge(opts, on_ready=lambda line: print(line, flush=True))
    print(f"flightcore mqtt: {stats.line()}", flush=True)
    if args.stats_json:
        try:
            with open(args.stats_json, "w") as f:
                json.dump(stats.as_dict(), f, indent=2)
        except OSError as exc:
            print(f"flightcore mqtt: cannot write {args.stats_json}: {exc}", file=sys.stderr)
            return 1
    return 0
