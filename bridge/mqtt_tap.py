"""The in-process source of ``bridge.mqtt``: a vehicle's own outgoing messages, no MAVLink hop.

``flightcore sitl --mqtt`` hands every message the vehicle sends on its GCS link to
``TapReader.feed`` (from the runner's I/O thread). The tap sorts it exactly as
``MavlinkReader`` sorts what it reads from a socket (same type filter, same per-topic rate
limit, same two bounded drop-oldest queues), so ``MqttBridge`` publishes the same topics and
schema as ``flightcore mqtt`` on that link would. ``feed`` never blocks: a queue lock held for
an append, and one ``call_soon_threadsafe`` when a queue goes from empty to non-empty.

Commands from MQTT (``--commands``) become real COMMAND_LONG messages, packed and parsed by
pymavlink as if they had arrived on the GCS link, and go into the vehicle's receiver
(``inject``), so they meet the same validation and state machine as any MAVLink command.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Collection
from typing import Any

from bridge.mqtt_queue import DropOldestQueue, RateLimiter
from bridge.mqtt_reader import MavlinkReader, Sample

log = logging.getLogger("flightcore.mqtt")

Inject = Callable[[Any], bool]     # hand a decoded message to the vehicle; False if refused


class TapReader(MavlinkReader):
    """A ``MavlinkReader`` fed by calls instead of a connection (same counters and sorting).

    Parameters
    ----------
    events, telemetry : DropOldestQueue[Sample]
        Where samples go (as for ``MavlinkReader``).
    types : collection of str or None
        Publish only these message names (None: all).
    limiter : RateLimiter
        Per (sysid, name) limit for telemetry types.
    inject : callable or None
        Puts a decoded MAVLink message into the vehicle's receiver; returns False when the
        receiver refused it (full). None: commands cannot be sent (``send_command_long``
        raises RuntimeError).
    source_system, source_component : int
        The MAVLink identity commands from MQTT carry (the vehicle ACKs to it).
    """

    def __init__(self, events: DropOldestQueue[Sample], telemetry: DropOldestQueue[Sample], *,
                 types: Collection[str] | None, limiter: RateLimiter,
                 inject: Inject | None = None, source_system: int = 254,
                 source_component: int = 191) -> None:
        super().__init__(None, events, telemetry, types=types, limiter=limiter,
                         on_error=lambda exc: None)
        self.inject = inject
        self.injected = 0
        self.inject_refused = 0
        self._lock = threading.Lock()
        from pymavlink.dialects.v20 import common as mav
        self._packer = mav.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self._parser = mav.MAVLink(None)
        self._parser.robust_parsing = True
        self._running = False

    def start(self) -> None:
        self._running = True

    def stop(self, timeout_s: float = 2.0) -> None:
        self._running = False

    def feed(self, msg: Any) -> None:
        """One message the vehicle sent (already packed: its header carries sysid/compid)."""
        if self._running:
            self._handle(msg)

    def send_command_long(self, target_system: int, target_component: int, command: int,
                          params: tuple[float, ...]) -> None:
        """Pack a COMMAND_LONG, parse it back (a real decoded message) and inject it.

        Raises
        ------
        RuntimeError
            No receiver to inject into, or the receiver is full (the caller reports it).
        """
        if self.inject is None:
            raise RuntimeError("this tap cannot send commands")
        with self._lock:
            buf = self._packer.command_long_encode(target_system, target_component, command, 0,
                                                   *params).pack(self._packer)
            self._packer.seq = (self._packer.seq + 1) % 256
            msgs = self._parser.parse_buffer(buf) or []
        for m in msgs:
            if m.get_type() == "BAD_DATA" or not self.inject(m):
                self.inject_refused += 1
                raise RuntimeError("the vehicle's receiver did not take the command")
            self.injected += 1
