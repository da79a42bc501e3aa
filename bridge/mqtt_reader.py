"""The MAVLink side of ``bridge.mqtt``: one thread reading any pymavlink connection URL.

The reader never waits for MQTT: it decodes, applies the type filter and the per-topic rate
limit, and puts ``Sample``s into two bounded drop-oldest queues: *events* (HEARTBEAT, STATUSTEXT,
COMMAND_ACK, ...: never rate limited, so state changes are not thinned out) and *telemetry*.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from typing import Any

from bridge.mqtt_queue import DropOldestQueue, RateLimiter

log = logging.getLogger("flightcore.mqtt")

UDP_RCVBUF = 4 << 20
MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE = 18, 8, 4
EVENT_TYPES = frozenset({"HEARTBEAT", "STATUSTEXT", "COMMAND_ACK", "MISSION_ACK",
                         "MISSION_ITEM_REACHED", "PARAM_VALUE", "HOME_POSITION",
                         "AUTOPILOT_VERSION", "EVENT"})


@dataclass(frozen=True, slots=True)
class Sample:
    """One decoded message with its receive times."""

    name: str
    msg: Any
    t: float             # receive time [unix s]
    mono: float          # receive time [time.monotonic s]
    publish: bool        # False: only for the derived status (type filtered out)


@dataclass(slots=True)
class ReaderStats:
    """MAVLink-side counters."""

    received: int = 0
    bad_data: int = 0
    unknown: int = 0
    filtered: int = 0
    rate_limited: int = 0
    by_type: dict[str, int] = field(default_factory=dict)


def open_connection(url: str, *, source_system: int, source_component: int,
                    baud: int) -> Any:
    """A pymavlink connection for ``url`` (MAVLink 2 dialect); raises OSError/ValueError."""
    import os
    os.environ.setdefault("MAVLINK20", "1")
    import socket

    from pymavlink import mavutil
    conn = mavutil.mavlink_connection(url, source_system=source_system,
                                      source_component=source_component, baud=baud,
                                      autoreconnect=True, dialect="ardupilotmega")
    port = getattr(conn, "port", None)
    if isinstance(port, socket.socket) and port.type == socket.SOCK_DGRAM:
        try:   # ride out bursts while the publisher holds the GIL (capped by net.core.rmem_max)
            port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF)
        except OSError as exc:
            log.debug("SO_RCVBUF: %s", exc)
    return conn


class MavlinkReader:
    """Reads ``conn`` in a daemon thread until ``stop()``.

    Parameters
    ----------
    conn : pymavlink mavfile
        An open connection (``open_connection``).
    events, telemetry : DropOldestQueue[Sample]
        Where samples go (see the module doc).
    types : collection of str or None
        Publish only these message names (None: all). HEARTBEATs are always read for status.
    limiter : RateLimiter
        Per (sysid, name) limit for telemetry types.
    on_error : callable
        Called with the exception if reading fails for good (the thread then ends).
    heartbeat : bool
        Send a 1 Hz HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) so that a vehicle on ``udpout:``
        learns where to send; off by default (a passive tap sends nothing unless commanded).
    """

    def __init__(self, conn: Any, events: DropOldestQueue[Sample],
                 telemetry: DropOldestQueue[Sample], *, types: Collection[str] | None,
                 limiter: RateLimiter, on_error: Callable[[BaseException], None],
                 heartbeat: bool = False) -> None:
        self.conn = conn
        self.events = events
        self.telemetry = telemetry
        self.types = frozenset(types) if types is not None else None
        self.limiter = limiter
        self.on_error = on_error
        self.heartbeat = heartbeat
        self.heartbeats_sent = 0
        self.stats = ReaderStats()
        self.send_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mqtt-mavlink-reader",
                                        daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Ask the thread to end and wait for it (bounded), then close the connection."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        try:
            self.conn.close()
        except Exception as exc:   # a half-open serial port may refuse, we are leaving anyway
            log.debug("closing the MAVLink connection: %s", exc)

    def send_command_long(self, target_system: int, target_component: int, command: int,
                          params: tuple[float, ...]) -> None:
        """Send one COMMAND_LONG (thread-safe with respect to other senders)."""
        with self.send_lock:
            self.conn.mav.command_long_send(target_system, target_component, command, 0,
                                            *params)

    def _run(self) -> None:
        next_hb = time.monotonic()
        try:
            while not self._stop.is_set():
                if self.heartbeat and time.monotonic() >= next_hb:
                    next_hb += 1.0
                    with self.send_lock:
                        self.conn.mav.heartbeat_send(MAV_TYPE_ONBOARD_CONTROLLER,
                                                     MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE)
                    self.heartbeats_sent += 1
                msg = self.conn.recv_match(blocking=True, timeout=0.2)
                if msg is not None:
                    self._handle(msg)
        except Exception as exc:
            if not self._stop.is_set():
                self.on_error(exc)

    def _handle(self, msg: Any) -> None:
        name = msg.get_type()
        st = self.stats
        if name == "BAD_DATA":
            st.bad_data += 1
            return
        if name.startswith("UNKNOWN_"):
            st.unknown += 1
            return
        st.received += 1
        st.by_type[name] = st.by_type.get(name, 0) + 1
        wanted = self.types is None or name in self.types
        if not wanted and name != "HEARTBEAT":
            st.filtered += 1
            return
        now = time.monotonic()
        t = float(getattr(msg, "_timestamp", 0.0) or time.time())
        if name in EVENT_TYPES:
            self.events.put(Sample(name, msg, t, now, wanted))
        elif self.limiter.allow((msg.get_srcSystem(), name), now, name):
            self.telemetry.put(Sample(name, msg, t, now, True))
        else:
            st.rate_limited += 1
