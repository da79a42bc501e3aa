"""``flightcore sitl --mqtt``: one vehicle's telemetry published from inside its own process.

``VehicleMqtt`` runs the ordinary ``MqttBridge`` (``bridge.mqtt``: topics, schema, retained
status and last will, rate limits, bounded queues with counted drops, reconnect with backoff)
on its own asyncio loop in a daemon thread, fed by a ``TapReader`` (``bridge.mqtt_tap``) with
every message the runner sends on the GCS link. The control thread never waits for it: the
runner's I/O thread calls ``on_send`` (a rate-limit check and a bounded queue append), the
MQTT thread does the JSON and the socket work. Reconnecting is always on: the vehicle keeps
flying while the broker is away, what does not fit in the queues is dropped and counted.
"""

from __future__ import annotations

import asyncio
import logging
import selectors
import threading
import uuid
from collections.abc import Callable, Coroutine
from dataclasses import dataclass, replace
from typing import Any
from urllib.parse import unquote, urlsplit

from bridge.mqtt import MqttBridge
from bridge.mqtt_options import BridgeOptions, MqttBridgeError
from bridge.mqtt_queue import DropOldestQueue, RateLimiter
from bridge.mqtt_reader import Sample
from bridge.mqtt_tap import TapReader
from bridge.realtime import set_fifo
from bridge.streams import LinkKind

log = logging.getLogger("flightcore.mqtt")

DEFAULT_PORT = 1883
DEFAULT_PREFIX = "flightcore"
GCS_LINK = 0                 # index of the GCS link: commands from MQTT arrive "on" it
INBOX_MAX = 512              # as the runner's own receive bound


@dataclass(frozen=True, slots=True)
class MqttUrl:
    """``mqtt://[USER@]HOST[:PORT][/PREFIX]`` split up (the password comes from elsewhere)."""

    host: str
    port: int = DEFAULT_PORT
    username: str | None = None
    prefix: str = DEFAULT_PREFIX

    def __str__(self) -> str:
        user = f"{self.username}@" if self.username else ""
        return f"mqtt://{user}{self.host}:{self.port}/{self.prefix}"


def parse_mqtt_url(text: str) -> MqttUrl:
    """Parse ``mqtt://[USER@]HOST[:PORT][/PREFIX]``.

    Raises
    ------
    MqttBridgeError
        Not an ``mqtt://`` URL, no host, a bad port, a password in the URL (use the
        environment), or a prefix with wildcards.
    """
    parts = urlsplit(text)
    if "#" in text or "+" in parts.path:
        raise MqttBridgeError(f"--mqtt {text!r}: no MQTT wildcards in the prefix")
    if parts.scheme != "mqtt":
        raise MqttBridgeError(f"--mqtt {text!r}: expected mqtt://[USER@]HOST:PORT[/PREFIX]")
    if parts.password is not None:
        raise MqttBridgeError("--mqtt: no password in the URL (set $FLIGHTCORE_MQTT_PASSWORD)")
    try:
        port = parts.port or DEFAULT_PORT
    except ValueError:
        raise MqttBridgeError(f"--mqtt {text!r}: bad port") from None
    host = parts.hostname
    if not host:
        raise MqttBridgeError(f"--mqtt {text!r}: no host")
    prefix = parts.path.strip("/") or DEFAULT_PREFIX
    if any(c in prefix for c in "#+\0") or "//" in prefix:
        raise MqttBridgeError(f"--mqtt {text!r}: bad topic prefix {prefix!r}")
    if parts.query or parts.fragment:
        raise MqttBridgeError(f"--mqtt {text!r}: no query or fragment expected")
    return MqttUrl(host, port, unquote(parts.username) if parts.username else None, prefix)


def vehicle_options(url: MqttUrl, sysid: int, *, commands: bool = False,
                    password: str | None = None, **more: Any) -> BridgeOptions:
    """``BridgeOptions`` for vehicle ``sysid`` published to ``url`` (always reconnecting)."""
    opts = BridgeOptions(f"sitl:sysid={sysid}", (url.host, url.port), prefix=url.prefix,
                         retry=True, commands=commands, sysid=sysid, commands_for=sysid,
                         username=url.username,
                         password=password,
                         client_id=f"flightcore-sitl-{sysid}-{uuid.uuid4().hex[:8]}")
    return replace(opts, **more) if more else opts


class VehicleMqtt:
    """The MQTT publisher of one in-process vehicle.

    Parameters
    ----------
    opts : BridgeOptions
        What to publish where (``vehicle_options``).
    inbox : object with ``append`` and ``__len__``, or None
        The vehicle's receiver (the runner's inbox of ``(msg, link)``); commands from MQTT go
        there as if they had arrived on the GCS link. None: no commands.
    rt_priority : int
        SCHED_FIFO priority of the MQTT thread (0: the normal scheduler). With real-time
        control loops in the process it should be real time too, below them: the thread takes
        the GIL, and a normal-priority thread preempted by other programs while it holds the
        GIL stalls the loop until it runs again (tens of ms on a loaded machine).
    between_ticks : callable or None
        Called by the MQTT thread before each round of its event loop's callbacks and before
        each sample it encodes and publishes (``TickSchedule.between_ticks``: waits while a
        control tick is due or running), so JSON encoding and publishing hold the GIL only
        between control ticks. None: no wait.
    """

    def __init__(self, opts: BridgeOptions, inbox: Any | None = None,
                 rt_priority: int = 0,
                 between_ticks: Callable[[], None] | None = None) -> None:
        self.opts = opts
        self.inbox = inbox
        self.rt_priority = rt_priority
        self.between_ticks = between_ticks
        self.tap: TapReader | None = None
        self.early = 0                       # sent before the publisher was up (not queued)
        self.error: BaseException | None = None
        self.bridge = MqttBridge(opts, source=self._make_tap, between_units=between_ticks)
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sitl-mqtt", daemon=True)

    # -- called by the bridge (MQTT thread) ------------------------------------------------
    def _make_tap(self, events: DropOldestQueue[Sample], telemetry: DropOldestQueue[Sample],
                  limiter: RateLimiter) -> TapReader:
        tap = TapReader(events, telemetry, types=self.opts.types, limiter=limiter,
                        inject=self._inject if self.inbox is not None else None,
                        source_system=self.opts.source_system,
                        source_component=self.opts.source_component)
        self.tap = tap
        return tap

    def _inject(self, msg: Any) -> bool:
        inbox = self.inbox
        if inbox is None or len(inbox) >= INBOX_MAX:
            return False
        inbox.append((msg, GCS_LINK))        # deque.append: atomic, the control thread drains
        return True

    # -- called by the runner (its I/O thread) ---------------------------------------------
    def on_send(self, msg: Any, link: Any) -> None:
        """``Runner.on_send`` tap: publishes what was sent on the GCS link. Never blocks."""
        if link.kind is not LinkKind.GCS:
            return
        tap = self.tap
        if tap is None:
            self.early += 1
            return
        tap.feed(msg)

    # -- lifecycle -------------------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    async def _main(self) -> None:
        task = asyncio.create_task(self.bridge.run())
        await asyncio.sleep(0)          # run() has set up its loop and stop event by now
        if self._stopping.is_set():     # stop() came before that: it could not reach it
            self.bridge.request_stop()
        await task

    async def guarded(self) -> None:
        """Publish until stopped; an error is kept in ``error`` (the vehicle flies on)."""
        try:
            await self._main()
        except MqttBridgeError as exc:          # e.g. credentials refused: say so, keep flying
            self.error = exc
            log.error("MQTT publisher stopped: %s", exc)
        except Exception as exc:                 # never take the vehicle down with it
            self.error = exc
            log.exception("MQTT publisher failed")

    def _run(self) -> None:
        _realtime(self.rt_priority)
        run_between_ticks(self.guarded(), self.between_ticks)

    def request_stop(self) -> None:
        self._stopping.set()
        self.bridge.request_stop()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Publish ``offline`` and stop (bounded wait)."""
        self.request_stop()
        if self._thread.is_alive():
            self._thread.join(timeout_s)

    def stats(self) -> dict[str, Any]:
        out = self.bridge.stats.as_dict()
        tap = self.tap
        out["before_start"] = self.early
        out["commands_injected"] = tap.injected if tap else 0
        out["commands_refused"] = tap.inject_refused if tap else 0
        out["broker"] = f"{self.opts.broker[0]}:{self.opts.broker[1]}"
        out["error"] = str(self.error) if self.error else None
        return out



class MqttGroup:
    """The publishers of several in-process vehicles on one asyncio loop in one thread (a
    fleet host): one thread taking the GIL beside the shared control loop instead of one per
    vehicle, one event loop's overhead instead of K. Each publisher keeps its own broker
    connection, queues, counters and errors; ``start``/``stop`` replace theirs."""

    def __init__(self, publishers: list[VehicleMqtt], rt_priority: int = 0,
                 between_ticks: Callable[[], None] | None = None) -> None:
        self.publishers = publishers
        self.rt_priority = rt_priority
        self.between_ticks = between_ticks        # as VehicleMqtt's (the host's schedule)
        self._thread = threading.Thread(target=self._run, name="sitl-mqtt", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        _realtime(self.rt_priority)

        async def everyone() -> None:
            await asyncio.gather(*(p.guarded() for p in self.publishers))
        run_between_ticks(everyone(), self.between_ticks)

    def stop(self, timeout_s: float = 10.0) -> None:
        """Every publisher publishes ``offline`` and stops (bounded wait)."""
        for p in self.publishers:
            p.request_stop()
        if self._thread.is_alive():
            self._thread.join(timeout_s)


class BetweenTicksSelector(selectors.DefaultSelector):
    """The event loop's selector, calling ``between_ticks`` after every wait for sockets and
    timers, i.e. before each round of ready callbacks takes the GIL (one round: a few
    publishes, a socket read; bounded like the I/O thread's units of work)."""

    def __init__(self, between_ticks: Callable[[], None]) -> None:
        super().__init__()
        self._between_ticks = between_ticks

    def select(self, timeout: float | None = None) -> list[tuple[Any, int]]:
        ready = super().select(timeout)
        self._between_ticks()
        return ready


def run_between_ticks(main: Coroutine[Any, Any, None],
                      between_ticks: Callable[[], None] | None) -> None:
    """``asyncio.run(main)``, on an event loop whose rounds start between control ticks
    (``BetweenTicksSelector``) when ``between_ticks`` is given."""
    if between_ticks is None:
        asyncio.run(main)
        return
    guard = between_ticks

    def loop_factory() -> asyncio.AbstractEventLoop:
        return asyncio.SelectorEventLoop(BetweenTicksSelector(guard))
    with asyncio.Runner(loop_factory=loop_factory) as runner:
        runner.run(main)


def _realtime(priority: int) -> None:
    """SCHED_FIFO ``priority`` for the calling thread (0: leave it alone)."""
    if priority > 0 and set_fifo(priority):
        log.warning("MQTT thread: no real-time priority (normal scheduler)")
