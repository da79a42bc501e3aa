"""``flightcore fleet monitor``: a live table of every vehicle on an MQTT broker."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import threading
import time
from typing import Any

from flightcore.errors import FlightcoreError

REFRESH_S = 1.0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("fleet", help="watch many vehicles at once (MQTT)")
    sub = p.add_subparsers(dest="fleet_command", metavar="SUBCOMMAND", required=True)
    m = sub.add_parser(
        "monitor", help="live table of every vehicle publishing on an MQTT broker",
        description="Subscribe to <prefix>/# and show one row per vehicle (mode, armed, "
                    "position, speed, battery, link age, message rate, last STATUSTEXT), "
                    "refreshed in place; --json prints one JSON line per second instead.")
    m.add_argument("--broker", default="127.0.0.1:1883", metavar="HOST:PORT",
                   help="MQTT broker (default %(default)s)")
    m.add_argument("--prefix", default="flightcore", help="topic prefix (default %(default)s)")
    m.add_argument("--username", default=None,
                   help="MQTT user name; the password is read from $FLIGHTCORE_MQTT_PASSWORD")
    m.add_argument("--json", action="store_true", help="one JSON line per second on stdout")
    m.add_argument("--duration", type=float, default=None, metavar="S",
                   help="exit after S seconds")
    m.set_defaults(func=_monitor)


class Subscriber:
    """A paho client (its own network thread) feeding a ``FleetView`` under a lock."""

    def __init__(self, broker: tuple[str, int], prefix: str, username: str | None,
                 password: str | None) -> None:
        import paho.mqtt.client as mqtt

        from tools.fleet.monitor import FleetView
        self.view = FleetView(prefix)
        self.lock = threading.Lock()
        self.connected = False
        self.broker = broker
        self.topic = f"{prefix}/#"
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2,
                                  client_id=f"flightcore-fleet-{os.getpid()}")
        if username:
            self.client.username_pw_set(username, password)
        self.client.on_connect = self._on_connect
        self.client.on_disconnect = self._on_disconnect
        self.client.on_message = self._on_message
        self.client.reconnect_delay_set(0.5, 5)

    def _on_connect(self, client: Any, userdata: Any, flags: Any, reason: Any,
                    props: Any = None) -> None:
        if not getattr(reason, "is_failure", False):
            self.connected = True
            client.subscribe(self.topic, qos=0)

    def _on_disconnect(self, *args: Any) -> None:
        self.connected = False

    def _on_message(self, client: Any, userdata: Any, msg: Any) -> None:
        with self.lock:
            self.view.update(msg.topic, msg.payload, time.monotonic(), bool(msg.retain))

    def start(self) -> None:
        host, port = self.broker
        try:
            self.client.connect(host, port, keepalive=10)
        except OSError as exc:
            raise FlightcoreError(f"cannot connect to the MQTT broker {host}:{port}: "
                                  f"{exc.strerror or exc}") from None
        self.client.loop_start()

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            self.client.disconnect()
        self.client.loop_stop()

    def rows(self) -> list[Any]:
        with self.lock:
            return self.view.rows(time.monotonic())


def _monitor(args: argparse.Namespace) -> int:
    from tools.mqtt_cli import PASSWORD_ENV, parse_broker

    if args.duration is not None and not args.duration > 0:
        raise FlightcoreError("--duration must be > 0")
    prefix = args.prefix
    if not prefix or prefix.startswith("/") or prefix.endswith("/") or \
            any(c in prefix for c in "#+\0"):
        raise FlightcoreError(f"bad topic prefix {prefix!r}")
    try:
        import paho.mqtt.client  # noqa: F401
    except ImportError:
        raise FlightcoreError("paho-mqtt is not installed (pip install 'flightcore[mqtt]')") \
            from None
    sub = Subscriber(parse_broker(args.broker), prefix, args.username,
                     os.environ.get(PASSWORD_ENV) or None)
    sub.start()
    end = time.monotonic() + args.duration if args.duration is not None else float("inf")
    try:
        if args.json:
            _json_loop(sub, end)
        elif sys.stdout.isatty() and _curses_usable():
            _curses_loop(sub, end, args.broker)
        else:
            _text_loop(sub, end)
    except KeyboardInterrupt:
        pass
    finally:
        sub.stop()
    return 0


def _curses_usable() -> bool:
    """A terminal curses can drive (TERM known); else the plain text table."""
    try:
        import curses
        curses.setupterm()
    except Exception:              # ImportError, curses.error (unknown TERM)
        return False
    return True


def _ticks(end: float) -> Any:
    """Yield once per REFRESH_S (on a fixed schedule) until monotonic ``end``."""
    nxt = time.monotonic()
    while True:
        nxt += REFRESH_S
        time.sleep(max(0.0, min(nxt, end) - time.monotonic()))
        if time.monotonic() >= end:
            return
        yield


def _json_loop(sub: Subscriber, end: float) -> None:
    from tools.fleet.monitor import json_line
    for _ in _ticks(end):
        print(json_line(sub.rows(), time.time()), flush=True)


def _text_loop(sub: Subscriber, end: float) -> None:
    from tools.fleet.monitor import table_lines
    for _ in _ticks(end):
        print("\n".join(table_lines(sub.rows())) + "\n", flush=True)


def _curses_loop(sub: Subscriber, end: float, broker: str) -> None:
    import curses

    from tools.fleet.monitor import table_lines

    def draw(scr: Any) -> None:
        curses.curs_set(0)
        scr.timeout(int(REFRESH_S * 1000))
        while time.monotonic() < end:
            h, w = scr.getmaxyx()
            rows = sub.rows()
            scr.erase()
            head = (f"flightcore fleet monitor  {broker}  {len(rows)} vehicle(s)  "
                    f"{'connected' if sub.connected else 'NOT CONNECTED'}  "
                    f"{time.strftime('%H:%M:%S')}  (q quits)")
            for y, line in enumerate([head, "", *table_lines(rows, w - 1)][:h - 1]):
                with contextlib.suppress(curses.error):
                    scr.addnstr(y, 0, line, w - 1, curses.A_BOLD if y in (0, 2) else 0)
            scr.refresh()
            if scr.getch() in (ord("q"), ord("Q")):
                return

    curses.wrapper(draw)
