"""The tests' port picker (tests/ports.py): ports no other test process takes meanwhile."""

from __future__ import annotations

import socket

from tests import ports


def test_ports_are_distinct_and_below_the_ephemeral_range() -> None:
    got = ports.distinct_free_ports(64)
    assert len(set(got)) == 64
    assert all(ports.LOWEST <= p < ports._ephemeral_start() for p in got), got


def test_a_port_shared_by_a_reuseaddr_listener_is_not_handed_out() -> None:
    """pymavlink's udpin binds with SO_REUSEADDR: a second such listener would share its
    port silently, so the picker checks without it and skips the port."""
    block = ports._block()
    with block.lock:
        start = block.next
        taken = block.low + start
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as listener:
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind((ports.LOCALHOST, taken))
        with block.lock:
            block.next = start
        assert ports.free_port() != taken
