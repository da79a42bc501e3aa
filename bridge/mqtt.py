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
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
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
from bridge.mqtt_options import BridgeOptions, BridgeStats, MqttBridgeError, check_options
from bridge.mqtt_queue import DropOldestQueue, RateLimiter
from bridge.mqtt_reader import MavlinkReader, Sample, open_connection

ReaderFactory = Callable[[DropOldestQueue[Sample], DropOldestQueue[Sample], RateLimiter],
                         MavlinkReader]

__all__ = ["BridgeOptions", "BridgeStats", "MqttBridge", "MqttBridgeError", "check_options",
           "run_bridge"]

log = logging.getLogger("flightcore.mqtt")

WAIT_NAG_S = 5.0       # warn once when no vehicle shows up for this long
UNWRITTEN_MAX = 512    # QoS 0 publications handed to paho, not yet written: more waits
UNWRITTEN_POLL_S = 0.005


@dataclass(frozen=True, slots=True)
class Outgoing:
    """One MQTT publication; ``counts`` is 1 for a MAVLink message, 0 for a derived status."""

    topic: str
    payload: bytes
    qos: int
    retain: bool
    counts: int


class Unwritten:
    """QoS 0 publications handed to paho-mqtt, oldest first, until paho has written them to
    the socket (``MQTTMessageInfo.is_published``; paho writes its queue in order)."""

    def __init__(self) -> None:
        self.items: deque[tuple[Any, Outgoing]] = deque()

    def settle(self, stats: BridgeStats) -> None:
        items = self.items
        while items and items[0][0].is_published():
            stats.count_published(items.popleft()[1].counts)


def _nothing() -> None:
    return None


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
    source : callable or None
        Builds the reader from (events, telemetry, limiter) instead of opening
        ``opts.mavlink_url`` (``bridge.mqtt_tap.TapReader``: a vehicle in the same process).
    between_units : callable or None
        Called before each sample is encoded and each publication handed on (a vehicle in
        the same process: ``TickSchedule.between_ticks``, so a batch of samples does not hold
        the GIL through a control tick). None: nothing.
    """

    def __init__(self, opts: BridgeOptions,
                 on_ready: Callable[[str], None] | None = None,
                 source: ReaderFactory | None = None,
                 between_units: Callable[[], None] | None = None) -> None:
        check_options(opts, mavlink=source is None)
        self.opts = opts
        self._between_units = between_units or _nothing
        self.on_ready = on_ready
        self._source = source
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
        limiter = RateLimiter(opts.rate_hz, opts.rate_for)
        if self._source is not None:
            self._reader = self._source(self._events, self._telemetry, limiter)
        else:
            try:
                conn = open_connection(opts.mavlink_url, source_system=opts.source_system,
                                       source_component=opts.source_component, baud=opts.baud)
            except Exception as exc:  # pymavlink: OSError, SerialException, ValueError, ...
                raise MqttBridgeError(f"cannot open MAVLink {opts.mavlink_url}: {exc}") \
                    from None
            self._reader = MavlinkReader(conn, self._events, self._telemetry, types=opts.types,
                                         limiter=limiter, on_error=self._on_reader_error,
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
        nag_at = time.monotonic() + WAIT_NAG_S
        while not self._stop.is_set():
            if time.monotonic() > nag_at:
                nag_at = float("inf")
                log.warning("no autopilot HEARTBEAT on %s after %.0f s, still waiting (is the "
                            "vehicle sending there? --heartbeat for a link that waits for us)",
                            self.opts.mavlink_url, WAIT_NAG_S)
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
                    hint = ("" if connected else " (check the host name)"
                            if "[Errno -" in str(exc) else      # socket.gaierror: DNS
                            " (is it running? --retry keeps trying)")
                    raise MqttBridgeError(what + hint) from None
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
        """Publish queued samples in order. QoS 0 telemetry goes straight to aiomqtt's paho
        client and is counted once paho has written it (``Unwritten``); aiomqtt's awaited
        ``publish`` (two tasks, an event and a timer per message) is kept for QoS 1 (the
        status) and for a client without one. Drained but not written when the session ends:
        ``unconfirmed``."""
        assert self._wake is not None
        wake = self._wake
        paho = getattr(client, "_client", None)     # aiomqtt 2.x: its paho-mqtt Client
        unwritten = Unwritten()
        pending = 0                                  # drained, not yet handed to paho
        try:
            while True:
                unwritten.settle(self.stats)
                wake.clear()
                batch = self._events.drain() + self._telemetry.drain(256)
                if not batch:
                    if unwritten.items:
                        await asyncio.sleep(0)       # paho writes in the next round: count it
                        unwritten.settle(self.stats)
                    await wake.wait()
                    continue
                out: list[Outgoing] = []
                pause = self._between_units
                for sample in batch:
                    pause()
                    self._prepare(sample, out)
                pending = sum(o.counts for o in out)
                for o in out:
                    pause()
                    while len(unwritten.items) >= UNWRITTEN_MAX:   # the socket is behind
                        await asyncio.sleep(UNWRITTEN_POLL_S)      # (drained samples wait)
                        unwritten.settle(self.stats)
                    if o.qos == 0 and paho is not None:
                        info = paho.publish(o.topic, o.payload, 0, o.retain)
                        if info.rc != 0:
                            import aiomqtt
                            raise aiomqtt.MqttCodeError(info.rc, "Could not publish message")
                        unwritten.items.append((info, o))
                    else:
                        await client.publish(o.topic, o.payload, qos=o.qos, retain=o.retain)
                        self.stats.count_published(o.counts)
                    pending -= o.counts
                if len(self._telemetry):
                    wake.set()      # more left than one batch: go round without sleeping
        finally:     # broker lost, or the session cancelled (stop, other task failed)
            unwritten.settle(self.stats)
            self.stats.unconfirmed += pending + sum(o.counts for _, o in unwritten.items)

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
        only = self.opts.commands_for
        topic = f"{self.opts.prefix}/{'+' if only is None else only}/cmd"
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
                assert self._reader is not None
                try:
                    self._reader.send_command_long(sysid, vehicle.compid, cmd.command,
                                                   cmd.params)
                except (OSError, RuntimeError) as exc:
                    raise CommandRejectedError(f"not sent: {exc}") from None
            except CommandRejectedError as exc:
                self.stats.commands_rejected += 1
                log.warning("command on %s rejected: %s", message.topic, exc)
                await client.publish(self.topic(sysid, "cmd/result"),
                                     encode(result_payload(time.time(), sysid, req, False,
                                                           str(exc))), qos=1)
                continue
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
