"""Options, counters and option checks of the MAVLink -> MQTT bridge (``bridge.mqtt``)."""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from typing import Any

from bridge.mqtt_reader import ReaderStats
from flightcore.errors import FlightcoreError

NETWORK_SCHEMES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:", "mcast:")
LOG_SUFFIXES = (".tlog", ".bin", ".log", ".px4log", ".ulg")


class MqttBridgeError(FlightcoreError):
    """The bridge cannot run (broker unreachable, bad URL, MAVLink link failed)."""


@dataclass(frozen=True, slots=True)
class BridgeOptions:
    """What ``MqttBridge`` connects and publishes.

    Parameters
    ----------
    mavlink_url : str
        pymavlink URL: ``udpin:HOST:PORT``, ``udpout:``, ``tcp:``, ``tcpin:``, or a serial device.
    broker : tuple of (str, int)
        MQTT broker host and port.
    prefix : str
        Topic prefix (no wildcards, no leading/trailing ``/``).
    rate_hz : float
        Per-topic limit for telemetry types [Hz]; 0 publishes everything.
    rate_for : mapping of str to float
        Per message name limits overriding ``rate_hz`` [Hz] (0 = unlimited).
    types : collection of str or None
        Publish only these message names (None: all).
    retry : bool
        Keep reconnecting to the broker with backoff instead of failing.
    commands : bool
        Accept whitelisted commands on ``<prefix>/<sysid>/cmd``.
    duration_s : float or None
        Stop after this much wall time [s].
    sysid : int or None
        Primary vehicle (last will); None: the first autopilot HEARTBEAT's.
    queue_size : int
        Capacity of each reader -> publisher queue.
    link_timeout_s : float
        No autopilot HEARTBEAT for this long publishes ``state: "lost"`` [s].
    keepalive_s : int
        MQTT keepalive; the broker fires the last will ~1.5x this after a silent death [s].
    baud : int
        Serial baud rate.
    source_system, source_component : int
        Our MAVLink identity for the commands we send.
    client_id : str or None
        MQTT client identifier (None: ``flightcore-mqtt-<random>``).
    username, password : str or None
        MQTT credentials (the CLI takes the password from the environment, not argv).
    tls : bool
        TLS to the broker, verified against the system CAs or ``cafile``.
    cafile : str or None
        CA bundle (PEM) for the broker's certificate; implies ``tls``.
    heartbeat : bool or None
        Send our own 1 Hz HEARTBEAT on the MAVLink side; None: only for ``udpout:``/``udpbcast:``
        (where the vehicle must hear from us first).
    backoff_initial_s, backoff_max_s : float
        Reconnect delays under ``retry``: initial, doubling up to the maximum [s].
    commands_for : int or None
        Subscribe to the commands of this sysid only (one publisher per vehicle sharing a
        broker: the others' commands are not ours to reject); None: ``<prefix>/+/cmd``.
    """

    @property
    def sends_heartbeat(self) -> bool:
        if self.heartbeat is not None:
            return self.heartbeat
        return self.mavlink_url.startswith(("udpout:", "udpbcast:"))

    mavlink_url: str
    broker: tuple[str, int]
    prefix: str = "flightcore"
    rate_hz: float = 10.0
    rate_for: Mapping[str, float] = field(default_factory=dict)
    types: Collection[str] | None = None
    retry: bool = False
    commands: bool = False
    duration_s: float | None = None
    sysid: int | None = None
    queue_size: int = 1000
    link_timeout_s: float = 5.0
    keepalive_s: int = 10
    baud: int = 57600
    source_system: int = 254
    source_component: int = 191
    client_id: str | None = None
    username: str | None = None
    password: str | None = None
    tls: bool = False
    cafile: str | None = None
    heartbeat: bool | None = None
    backoff_initial_s: float = 0.5
    backoff_max_s: float = 10.0
    commands_for: int | None = None


@dataclass(slots=True)
class BridgeStats:
    """Counters of one run (``as_dict`` for ``--stats-json``)."""

    reader: ReaderStats = field(default_factory=ReaderStats)
    published: int = 0              # MAVLink messages
    status_published: int = 0
    encode_errors: int = 0
    unconfirmed: int = 0            # handed to the client, session ended before confirmation
    filtered_heartbeats: int = 0    # read for the status only (--types without HEARTBEAT)
    left_in_queue: int = 0          # still queued at exit
    queue_dropped: int = 0
    connects: int = 0
    connect_failures: int = 0
    commands_forwarded: int = 0
    commands_rejected: int = 0
    wall_s: float = 0.0
    vehicles: list[int] = field(default_factory=list)

    def count_published(self, counts: int) -> None:
        """One publication confirmed: a MAVLink message (``counts`` 1) or a status (0)."""
        self.published += counts
        self.status_published += 1 - counts

    def as_dict(self) -> dict[str, Any]:
        r = self.reader
        return {"received": r.received, "published": self.published,
                "status_published": self.status_published,
                "rate_limited": r.rate_limited,
                "filtered": r.filtered + self.filtered_heartbeats,
                "queue_dropped": self.queue_dropped, "left_in_queue": self.left_in_queue,
                "unconfirmed": self.unconfirmed, "bad_data": r.bad_data,
                "unknown": r.unknown, "encode_errors": self.encode_errors,
                "connects": self.connects, "connect_failures": self.connect_failures,
                "commands_forwarded": self.commands_forwarded,
                "commands_rejected": self.commands_rejected, "wall_s": round(self.wall_s, 3),
                "received_per_s": round(r.received / self.wall_s, 1) if self.wall_s else 0.0,
                "published_per_s": round(self.published / self.wall_s, 1) if self.wall_s
                else 0.0,
                "vehicles": self.vehicles, "by_type": dict(sorted(r.by_type.items()))}

    def line(self) -> str:
        d = self.as_dict()
        return (f"received {d['received']} published {d['published']} "
                f"rate_limited {d['rate_limited']} queue_dropped {d['queue_dropped']} "
                f"connects {d['connects']} in {d['wall_s']} s")


def _check_url(url: str) -> None:
    if not url:
        raise MqttBridgeError("--connect needs a MAVLink URL such as udpin:127.0.0.1:14550")
    if url.lower().endswith(LOG_SUFFIXES):
        raise MqttBridgeError(f"{url}: replaying log files is not supported, give a live link")
    if not (url.startswith(NETWORK_SCHEMES) or url.startswith(("/dev/", "COM"))):
        raise MqttBridgeError(f"{url}: unknown MAVLink URL (use udpin:HOST:PORT, udpout:, "
                              "tcp:, tcpin: or a serial device like /dev/ttyUSB0)")


def check_options(opts: BridgeOptions, *, mavlink: bool = True) -> None:
    """Raise MqttBridgeError on options a user got wrong (before opening anything);
    ``mavlink=False``: the messages come from elsewhere (``mavlink_url`` is only a label)."""
    if mavlink:
        _check_url(opts.mavlink_url)
    host, port = opts.broker
    if not host or not 0 < port < 65536:
        raise MqttBridgeError(f"bad broker address {host}:{port}")
    p = opts.prefix
    if not p or p.startswith("/") or p.endswith("/") or any(c in p for c in "#+\0"):
        raise MqttBridgeError(f"bad topic prefix {p!r} (no wildcards, no leading/trailing /)")
    if opts.rate_hz < 0:
        raise MqttBridgeError(f"--rate must be >= 0, got {opts.rate_hz}")
    if opts.duration_s is not None and not opts.duration_s > 0:
        raise MqttBridgeError("--duration must be > 0")
    if opts.sysid is not None and not 1 <= opts.sysid <= 255:
        raise MqttBridgeError(f"--sysid must be in 1..255, got {opts.sysid}")
    if any(not hz >= 0 for hz in opts.rate_for.values()):
        raise MqttBridgeError(f"--rate-for rates must be >= 0: {dict(opts.rate_for)}")
    names = set(opts.types or ()) | set(opts.rate_for)
    if names:
        from pymavlink.dialects.v20 import ardupilotmega as mav
        known = {cls.msgname for cls in mav.mavlink_map.values()}
        bad = sorted(names - known)
        if bad:
            import difflib
            hint = difflib.get_close_matches(bad[0], known, 1)
            raise MqttBridgeError(f"unknown MAVLink message {bad[0]}"
                                  + (f" (did you mean {hint[0]}?)" if hint else ""))
