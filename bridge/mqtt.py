"""MAVLink -> MQTT telemetry publisher, decoupled from the vehicle (any pymavlink URL).

Topics (``prefix`` defaults to ``flightcore``):

``<prefix>/<sysid>/<MSG_NAME>``
    every decoded message as flat JSON (``bridge.mqtt_codec``); HEARTBEAT retained; telemetry
    types limited to ``rate_hz`` per topic, events (HEARTBEAT, STATUSTEXT, COMMAND_ACK, ...) not.
``<prefix>/<sysid>/status``
    retained JSON derived from the autopilot's HEARTBEAT (online/state, armed, mode,
    system_status, ...), republished on every heartbeat; ``state: "lost"`` after ``link_timeout_s``
    without one; ``state: "offline"`` when the bridge stops, and as the broker-held last will of
    the primary vehicle when the bridge dies.
``<prefix>/<sysid>/cmd`` (only with ``commands=True``)
    ``{"cmd": "arm"|"disarm"|"land"|"rtl"|"hold"}`` forwarded as COMMAND_LONG; the outcome goes
    to ``<prefix>/<sysid>/cmd/result`` (``bridge.mqtt_commands``).

The MAVLink reader is a thread feeding bounded drop-oldest queues (``bridge.mqtt_reader``); the
MQTT side is asyncio (``aiomqtt``). A broker that cannot be reached is one ``MqttBridgeError``,
or, with ``retry``, reconnection with exponential backoff while the reader keeps reading.

The last will needs the vehicle's sysid before connecting: with ``sysid=None`` the bridge checks
the broker once, then waits for the first autopilot HEARTBEAT, then connects for good.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
import uuid
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from typing import Any

from bridge.mqtt_codec import (
    LinkState,
    VehicleStatus,
    encode,
    is_autopilot_heartbeat,
    message_fields,
    offline_payload,
)
from bridge.mqtt_commands import CommandRejectedError, parse_request, result_payload, to_mavlink
from bridge.mqtt_queue import DropOldestQueue, RateLimiter
from bridge.mqtt_reader import MavlinkReader, ReaderStats, Sample, open_connection
from flightcore.errors import FlightcoreError

log = logging.getLogger("flightcore.mqtt")

NETWORK_SCHEMES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:", "mcast:")
PUBLISH_CHUNK = 8      # concurrent publishes (aiomqtt checks pending calls linearly, warns > 10)
LOG_SUFFIXES = (".tlog", ".bin", ".log", ".px4log", ".ulg")


@dataclass(frozen=True, slots=True)
class Outgoing:
    """One MQTT publication; ``counts`` is 1 for a MAVLink message, 0 for a derived status."""

    topic: str
    payload: bytes
    qos: int
    retain: bool
    counts: int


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


def check_options(opts: BridgeOptions) -> None:
    """Raise MqttBridgeError on options a user got wrong (before opening anything)."""
    url = opts.mavlink_url
    if not url:
        raise MqttBridgeError("--connect needs a MAVLink URL such as udpin:127.0.0.1:14550")
    if url.lower().endswith(LOG_SUFFIXES):
        raise MqttBridgeError(f"{url}: replaying log files is not supported, give a live link")
    if not (url.startswith(NETWORK_SCHEMES) or url.startswith(("/dev/", "COM"))):
        raise MqttBridgeError(f"{url}: unknown MAVLink URL (use udpin:HOST:PORT, udpout:, "
                              "tcp:, tcpin: or a serial device like /dev/ttyUSB0)")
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


class Backoff:
    """Exponential reconnect delays: initial, 2x, 4x, ... capped at ``maximum`` [s]."""

    def __init__(self, initial: float, maximum: float) -> None:
        self.initial, self.maximum = initial, maximum
        self.current = initial

    def next(self) -> float:
        d = self.current
        self.current = min(self.current * 2.0, self.maximum)
        return d

    def reset(self) -> None:
        self.current = self.initial


class MqttBridge:
    """One MAVLink connection published to one broker; ``await run()`` until stopped.

    Parameters
    ----------
    opts : BridgeOptions
        See there.
    on_ready : callable or None
        Called once with the ready line when the first session starts publishing.
    """

    def __init__(self, opts: BridgeOptions,
                 on_ready: Callable[[str], None] | None = None) -> None:
        check_options(opts)
        self.opts = opts
        self.on_ready = on_ready
        self.stats = BridgeStats()
        self.vehicles: dict[int, VehicleStatus] = {}
        self.primary: int | None = opts.sysid
        self.ready_line = ""
        self._stop: asyncio.Event | None = None
        self._wake: asyncio.Event | None = None
        self._reader_error: BaseException | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._events: DropOldestQueue[Sample] = DropOldestQueue(max(16, opts.queue_size // 4))
        self._telemetry: DropOldestQueue[Sample] = DropOldestQueue(opts.queue_size)
        self._reader: MavlinkReader | None = None

    # ----------------------------------------------------------------- topics
    def topic(self, sysid: int, name: str) -> str:
        return f"{self.opts.prefix}/{sysid}/{name}"

    # ----------------------------------------------------------------- control
    def request_stop(self) -> None:
        """Stop soon (safe from a signal handler on the loop, or from another thread)."""
        loop, stop = self._loop, self._stop
        if loop is None or stop is None:
            return
        if loop.is_closed():
            return
        with contextlib.suppress(RuntimeError):
            loop.call_soon_threadsafe(stop.set)

    def _wakeup(self) -> None:
        loop, wake = self._loop, self._wake
        if loop is not None and wake is not None:
            with contextlib.suppress(RuntimeError):     # loop closed while the reader ends
                loop.call_soon_threadsafe(wake.set)

    def _on_reader_error(self, exc: BaseException) -> None:
        self._reader_error = exc
        self.request_stop()

    # ----------------------------------------------------------------- run
    async def run(self) -> BridgeStats:
        """Open the MAVLink link, publish until stopped, publish ``offline``; return counters.

        Raises
        ------
        MqttBridgeError
            Broker unreachable or lost (without ``retry``), MAVLink link failure, bad options.
        """
        import aiomqtt  # noqa: F401  (fail early with ImportError if the extra is missing)

        opts = self.opts
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        self._wake = asyncio.Event()
        self._events.on_ready = self._telemetry.on_ready = self._wakeup
        t0 = time.monotonic()
        try:
            conn = open_connection(opts.mavlink_url, source_system=opts.source_system,
                                   source_component=opts.source_component, baud=opts.baud)
        except Exception as exc:  # pymavlink raises OSError, SerialException, ValueError, ...
            raise MqttBridgeError(f"cannot open MAVLink {opts.mavlink_url}: {exc}") from None
        self._reader = MavlinkReader(conn, self._events, self._telemetry, types=opts.types,
                                     limiter=RateLimiter(opts.rate_hz, opts.rate_for),
                                     on_error=self._on_reader_error,
                                     heartbeat=opts.sends_heartbeat)
        self.stats.reader = self._reader.stats
        self._reader.start()
        timer = (self._loop.call_later(opts.duration_s, self._stop.set)
                 if opts.duration_s is not None else None)
        try:
            await self._main()
        finally:
            if timer is not None:
                timer.cancel()
            self._reader.stop()
            self.stats.wall_s = time.monotonic() - t0
            self.stats.queue_dropped = self._events.dropped + self._telemetry.dropped
            self.stats.left_in_queue = len(self._events) + len(self._telemetry)
            self.stats.vehicles = sorted(self.vehicles)
        if self._reader_error is not None:
            raise MqttBridgeError(f"MAVLink link {opts.mavlink_url} failed: "
                                  f"{self._reader_error}")
        return self.stats

    async def _main(self) -> None:
        assert self._stop is not None
        if self.primary is None:
            await self._connect_loop(probe=True)
            if self._stop.is_set():
                return
            log.info("waiting for an autopilot HEARTBEAT on %s", self.opts.mavlink_url)
            self.primary = await self._wait_primary()
            if self.primary is None:
                return
        await self._connect_loop(probe=False)

    async def _wait_primary(self) -> int | None:
        """The sysid of the first autopilot HEARTBEAT (peeked, the samples stay queued)."""
        assert self._stop is not None
        while not self._stop.is_set():
            for sample in self._events.snapshot():
                if sample.name == "HEARTBEAT" and is_autopilot_heartbeat(sample.msg):
                    return int(sample.msg.get_srcSystem())
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stop.wait(), 0.05)
        return None

    def _client(self, *, with_will: bool) -> Any:
        import aiomqtt
        host, port = self.opts.broker
        will = None
        if with_will and self.primary is not None:
            will = aiomqtt.Will(self.topic(self.primary, "status"),
                                encode(offline_payload(self.primary, "bridge connection lost")),
                                qos=1, retain=True)
        cid = self.opts.client_id or f"flightcore-mqtt-{uuid.uuid4().hex[:12]}"
        tls_context = None
        if self.opts.tls or self.opts.cafile:
            import ssl
            try:
                tls_context = ssl.create_default_context(cafile=self.opts.cafile)
            except (OSError, ssl.SSLError) as exc:
                raise MqttBridgeError(f"--cafile {self.opts.cafile}: {exc}") from None
        return aiomqtt.Client(host, port, identifier=cid, will=will,
                              username=self.opts.username, password=self.opts.password,
                              tls_context=tls_context, keepalive=self.opts.keepalive_s,
                              timeout=10.0)

    async def _connect_loop(self, *, probe: bool) -> None:
        """Connect (with backoff under ``retry``) and run sessions until stopped.

        ``probe``: connect once and disconnect (a broker check before the sysid is known).
        """
        import aiomqtt
        assert self._stop is not None
        host, port = self.opts.broker
        backoff = Backoff(self.opts.backoff_initial_s, self.opts.backoff_max_s)
        while not self._stop.is_set():
            connected = False
            try:
                async with self._client(with_will=not probe) as client:
                    connected = True
                    backoff.reset()
                    if probe:
                        return
                    self.stats.connects += 1
                    log.info("connected to MQTT broker %s:%d", host, port)
                    await self._session(client)
                    return
            except aiomqtt.MqttError as exc:
                what = (f"lost the MQTT broker {host}:{port}: {exc}" if connected else
                        f"cannot connect to the MQTT broker {host}:{port}: {exc}")
                refused = _connack_refusal(exc) if not connected else None
                if not connected:
                    self.stats.connect_failures += 1
                if refused is not None:      # the broker answered "no": retrying cannot help
                    raise MqttBridgeError(f"{what} ({refused})") from None
                if not self.opts.retry:
                    raise MqttBridgeError(what + ("" if connected else
                                                  " (is it running? --retry keeps trying)")
                                          ) from None
                delay = backoff.next()
                log.warning("%s; retrying in %.1f s", what, delay)
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._stop.wait(), delay)

    async def _session(self, client: Any) -> None:
        """Publish until stop (then ``offline`` for every vehicle); MqttError propagates."""
        assert self._stop is not None
        for status in self.vehicles.values():       # state may have changed while away
            await self._publish_status(client, status)
        if self.ready_line == "":
            self.ready_line = (f"flightcore mqtt: ready mavlink={self.opts.mavlink_url} "
                               f"broker={self.opts.broker[0]}:{self.opts.broker[1]} "
                               f"prefix={self.opts.prefix} sysid={self.primary}")
            if self.on_ready is not None:
                self.on_ready(self.ready_line)
        tasks = [asyncio.create_task(self._publish_loop(client), name="mqtt-publish"),
                 asyncio.create_task(self._watchdog(client), name="mqtt-watchdog")]
        watch = self._command_loop(client) if self.opts.commands else self._watch_broker(client)
        tasks.append(asyncio.create_task(watch, name="mqtt-incoming"))
        stopper = asyncio.create_task(self._stop.wait(), name="mqtt-stop")
        try:
            done, _ = await asyncio.wait([*tasks, stopper], return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in (*tasks, stopper):
                task.cancel()
            await asyncio.gather(*tasks, stopper, return_exceptions=True)
        for task in tasks:
            if task in done and task.exception() is not None:
                raise task.exception()  # type: ignore[misc]
        import aiomqtt
        gone = set(self.vehicles) | ({self.primary} if self.primary is not None else set())
        for sysid in sorted(gone):
            try:
                payload = encode(offline_payload(sysid, "bridge stopped", time.time()))
                await client.publish(self.topic(sysid, "status"), payload, qos=1, retain=True,
                                     timeout=2.0)
            except aiomqtt.MqttError as exc:
                log.warning("could not publish offline for sysid %d: %s", sysid, exc)

    async def _publish_status(self, client: Any, status: VehicleStatus) -> None:
        await client.publish(self.topic(status.sysid, "status"),
                             encode(status.payload(time.time())), qos=1, retain=True)
        self.stats.status_published += 1

    async def _publish_loop(self, client: Any) -> None:
        """Publish queued samples in batches, ``PUBLISH_CHUNK`` publications handed to paho at
        once (order kept, one socket flush for several messages) and awaited together."""
        assert self._wake is not None
        wake = self._wake
        while True:
            wake.clear()
            batch = self._events.drain() + self._telemetry.drain(256)
            if not batch:
                await wake.wait()
                continue
            out: list[Outgoing] = []
            for sample in batch:
                self._prepare(sample, out)
            pending = sum(o.counts for o in out)       # drained, not yet confirmed
            try:
                for i in range(0, len(out), PUBLISH_CHUNK):
                    chunk = out[i:i + PUBLISH_CHUNK]
                    results = await asyncio.gather(
                        *(client.publish(o.topic, o.payload, qos=o.qos, retain=o.retain)
                          for o in chunk), return_exceptions=True)
                    errors = [r for r in results if isinstance(r, BaseException)]
                    for o, r in zip(chunk, results, strict=True):
                        if isinstance(r, BaseException):
                            continue
                        pending -= o.counts
                        self.stats.published += o.counts
                        self.stats.status_published += 1 - o.counts
                    if errors:
                        raise errors[0]
            finally:     # broker lost, or the session cancelled (stop, other task failed)
                self.stats.unconfirmed += pending
            if len(self._telemetry):
                wake.set()      # more left than one batch: go round without sleeping

    def _prepare(self, sample: Sample, out: list[Outgoing]) -> None:
        """Append the publications for one sample (its status first for an autopilot beat)."""
        msg = sample.msg
        sysid = int(msg.get_srcSystem())
        if sample.name == "HEARTBEAT" and is_autopilot_heartbeat(msg):
            status = VehicleStatus.from_heartbeat(msg, sample.t)
            if sysid not in self.vehicles:
                log.info("vehicle sysid %d: %s %s, %s", sysid, status.autopilot,
                         status.vehicle_type, status.mode)
            self.vehicles[sysid] = status
            out.append(Outgoing(self.topic(sysid, "status"),
                                encode(status.payload(time.time())), 1, True, 0))
        if not sample.publish:
            self.stats.filtered_heartbeats += 1
            return
        try:
            payload = encode(message_fields(msg, sample.t))
        except (ValueError, TypeError) as exc:     # cannot happen for pymavlink values
            self.stats.encode_errors += 1
            log.warning("%s from %d not encodable: %s", sample.name, sysid, exc)
            return
        out.append(Outgoing(self.topic(sysid, sample.name), payload, 0,
                            sample.name == "HEARTBEAT", 1))

    async def _watchdog(self, client: Any) -> None:
        """Mark vehicles ``lost`` when their autopilot heartbeats stop."""
        timeout = self.opts.link_timeout_s
        while True:
            await asyncio.sleep(min(0.5, timeout / 4))
            now = time.time()
            for sysid, status in list(self.vehicles.items()):
                if status.online and now - status.last_heartbeat > timeout:
                    log.warning("vehicle sysid %d: no HEARTBEAT for %.1f s", sysid, timeout)
                    lost = status.with_state(LinkState.LOST)
                    self.vehicles[sysid] = lost
                    await self._publish_status(client, lost)

    @staticmethod
    async def _watch_broker(client: Any) -> None:
        """Without subscriptions nothing arrives; the iteration raises MqttError when the broker
        goes away, so a silent MAVLink side still notices (and reconnects under ``retry``)."""
        async for _ in client.messages:
            pass

    async def _command_loop(self, client: Any) -> None:
        """Forward whitelisted commands from ``<prefix>/+/cmd``; everything else is rejected."""
        topic = f"{self.opts.prefix}/+/cmd"
        await client.subscribe(topic, qos=1)
        log.warning("commands enabled: anyone who may publish on %s can arm, land, RTL, hold "
                    "(restrict it with broker ACLs)", topic)
        async for message in client.messages:
            parts = str(message.topic).split("/")
            try:
                sysid = int(parts[-2])
            except ValueError:
                continue
            payload = message.payload if isinstance(message.payload, bytes) else \
                str(message.payload).encode()
            req = None
            try:
                req = parse_request(payload, retained=bool(message.retain))
                vehicle = self.vehicles.get(sysid)
                if vehicle is None:
                    raise CommandRejectedError(f"no vehicle with sysid {sysid} seen on MAVLink")
                cmd = to_mavlink(req, vehicle)
            except CommandRejectedError as exc:
                self.stats.commands_rejected += 1
                log.warning("command on %s rejected: %s", message.topic, exc)
                await client.publish(self.topic(sysid, "cmd/result"),
                                     encode(result_payload(time.time(), sysid, req, False,
                                                           str(exc))), qos=1)
                continue
            assert self._reader is not None
            self._reader.send_command_long(sysid, vehicle.compid, cmd.command, cmd.params)
            self.stats.commands_forwarded += 1
            log.info("command %s forwarded to sysid %d (MAV_CMD %d)", cmd.name, sysid,
                     cmd.command)
            await client.publish(self.topic(sysid, "cmd/result"),
                                 encode(result_payload(time.time(), sysid, req, True)), qos=1)


def _connack_refusal(exc: BaseException) -> str | None:
    """A hint when the broker refused the CONNECT (credentials, ACL, client id), else None."""
    rc = getattr(exc, "rc", None)
    code = getattr(rc, "value", rc)
    if not isinstance(code, int):
        return None
    if code in (4, 5, 134, 135):      # MQTT 3.1.1 bad credentials / not authorised, MQTT 5 too
        return "check --username and $FLIGHTCORE_MQTT_PASSWORD"
    if code in (2, 133):
        return "client identifier rejected"
    if code in (1, 132):
        return "protocol version not supported by the broker"
    return None


def run_bridge(opts: BridgeOptions,
               on_ready: Callable[[str], None] | None = None) -> BridgeStats:
    """Run ``MqttBridge(opts, on_ready)`` on a fresh event loop; SIGINT/SIGTERM stop it cleanly."""
    import signal

    bridge = MqttBridge(opts, on_ready)

    async def main() -> BridgeStats:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, bridge.request_stop)
        return await bridge.run()

    return asyncio.run(main())
