"""The reader -> publisher queue under a real producer thread (bounded join)."""

from __future__ import annotations

import threading

from bridge.mqtt_queue import DropOldestQueue


def test_put_never_blocks_under_a_slow_consumer() -> None:
    q: DropOldestQueue[int] = DropOldestQueue(50)
    n = 20000
    t = threading.Thread(target=lambda: [q.put(i) for i in range(n)])
    t.start()
    t.join(30.0)
    assert not t.is_alive()
    assert q.dropped == n - 50 and q.drain() == list(range(n - 50, n))
