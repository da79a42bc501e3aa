"""The hand-off between the MAVLink reader thread and the MQTT publisher (for ``bridge.mqtt``).

``DropOldestQueue``: bounded, thread-safe, ``put`` never blocks (a full queue drops its oldest
item and counts it), and the consumer is woken through a callback only when the queue goes from
empty to non-empty (one ``call_soon_threadsafe`` per batch, not per message).

``RateLimiter``: at most ``rate_hz`` messages per topic on average, without drift (a 100 Hz
stream limited to 10 Hz passes every 10th message, not every 11th); two passed messages are
never closer than half the interval.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Hashable, Mapping
from typing import Generic, TypeVar

T = TypeVar("T")


class DropOldestQueue(Generic[T]):
    """Bounded FIFO shared by one producer thread and one consumer.

    Parameters
    ----------
    maxsize : int
        Capacity (>= 1); a put on a full queue drops the oldest item.
    on_ready : callable or None
        Called (from the producer's thread) when an item lands in an empty queue.
    """

    def __init__(self, maxsize: int, on_ready: Callable[[], None] | None = None) -> None:
        if maxsize < 1:
            raise ValueError(f"queue size must be >= 1, got {maxsize}")
        self.maxsize = maxsize
        self.on_ready = on_ready
        self.dropped = 0
        self.put_count = 0
        self._items: deque[T] = deque()
        self._lock = threading.Lock()

    def put(self, item: T) -> bool:
        """Append ``item``; returns True when the oldest item was dropped to make room."""
        with self._lock:
            was_empty = not self._items
            dropped = len(self._items) >= self.maxsize
            if dropped:
                self._items.popleft()
                self.dropped += 1
            self._items.append(item)
            self.put_count += 1
        if was_empty and self.on_ready is not None:
            self.on_ready()
        return dropped

    def drain(self, limit: int | None = None) -> list[T]:
        """Take up to ``limit`` items (all when None), oldest first."""
        with self._lock:
            if limit is None or limit >= len(self._items):
                out = list(self._items)
                self._items.clear()
            else:
                out = [self._items.popleft() for _ in range(limit)]
        return out

    def snapshot(self) -> list[T]:
        """A copy of the queued items (left in place), oldest first."""
        with self._lock:
            return list(self._items)

    def __len__(self) -> int:
        return len(self._items)


def _interval(rate_hz: float) -> float:
    return 1.0 / rate_hz if rate_hz > 0 else 0.0


class RateLimiter:
    """Per-key average rate limit; a rate ``<= 0`` disables it.

    Parameters
    ----------
    rate_hz : float
        Maximum average rate per key [Hz].
    overrides : mapping of str to float, optional
        Other rates for some kinds (message names) [Hz]; 0 = unlimited.
    """

    def __init__(self, rate_hz: float, overrides: Mapping[str, float] | None = None) -> None:
        self.interval = _interval(rate_hz)
        self.intervals = {k: _interval(v) for k, v in (overrides or {}).items()}
        self._next: dict[Hashable, float] = {}
        self.limited = 0

    def allow(self, key: Hashable, now: float, kind: str | None = None) -> bool:
        """True if a message for ``key`` (of ``kind``, for overrides) at monotonic time ``now``
        [s] may pass."""
        interval = self.intervals.get(kind, self.interval) if kind is not None \
            else self.interval
        if interval == 0.0:
            return True
        nxt = self._next.get(key)
        if nxt is None:
            self._next[key] = now + interval
            return True
        if now >= nxt - 1e-9:
            # keep the schedule (no drift from jitter), but after a pause start afresh
            self._next[key] = max(nxt + interval, now + 0.5 * interval)
            return True
        self.limited += 1
        return False
