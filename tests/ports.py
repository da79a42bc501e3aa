"""Free loopback ports for the tests' vehicles and clients, that no other test takes meanwhile.

A port found free by binding port 0 and closing the socket is free only until somebody else
binds it: the kernel hands the same ephemeral range to every program, and pymavlink's ``udpin``
listens with SO_REUSEADDR, so a second listener on that port does not fail, it shares the port.
That happened in a loaded run with 4 test processes: a commander's socket received two
vehicles' streams (their ATTITUDE boot times interleaved) and saw the other vehicle disarmed.

So every test process takes its ports from its own block below the kernel's ephemeral range
(pytest-xdist worker ``gwK``: block K mod ``BLOCKS``), one after another from a random start
(two test sessions at once rarely meet), each checked free for UDP and TCP, and none handed
out twice by one process until its block wraps around.
"""

from __future__ import annotations

import os
import random
import socket
import threading
from pathlib import Path

LOCALHOST = "127.0.0.1"
BLOCKS = 8                  # test processes with disjoint blocks
LOWEST = 20000              # the blocks share [LOWEST, the ephemeral range's start)
EPHEMERAL_DEFAULT = 32768   # Linux's default ip_local_port_range start


def _ephemeral_start() -> int:
    try:
        low = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return EPHEMERAL_DEFAULT
    return low if low >= LOWEST + BLOCKS * 256 else EPHEMERAL_DEFAULT


def _is_free(port: int) -> bool:
    """Nobody has ``port`` on 127.0.0.1, UDP or TCP (bound without SO_REUSEADDR, so a
    pymavlink listener that shares ports is seen too)."""
    for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind((LOCALHOST, port))
            except OSError:
                return False
    return True


class _Block:
    """This process's block of ports, handed out in order from a random start."""

    def __init__(self) -> None:
        worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
        index = int(worker[2:]) if worker[2:].isdigit() else 0
        self.size = (_ephemeral_start() - LOWEST) // BLOCKS
        self.low = LOWEST + (index % BLOCKS) * self.size
        self.next = random.randrange(self.size)
        self.lock = threading.Lock()

    def take(self, n: int) -> int:
        """The first of ``n`` consecutive free ports."""
        with self.lock:
            for _ in range(self.size):
                if self.next + n > self.size:
                    self.next = 0
                base = self.low + self.next
                self.next += n
                if all(_is_free(p) for p in range(base, base + n)):
                    return base
        raise RuntimeError(f"no {n} consecutive free ports in {self.low}..{self.low + self.size}")


_BLOCK: _Block | None = None
_BLOCK_PID = 0


def _block() -> _Block:
    global _BLOCK, _BLOCK_PID
    if _BLOCK is None or os.getpid() != _BLOCK_PID:     # a forked child starts elsewhere
        _BLOCK, _BLOCK_PID = _Block(), os.getpid()
    return _BLOCK


def free_port() -> int:
    """A port on 127.0.0.1 free for UDP and TCP, not handed out before by this process."""
    return _block().take(1)


def distinct_free_ports(n: int) -> tuple[int, ...]:
    """``n`` different free ports (see ``free_port``)."""
    return tuple(free_port() for _ in range(n))


def port_blocks(n: int, blocks: int = 4, gap: int = 10) -> tuple[int, ...]:
    """``blocks`` bases, each starting ``n`` consecutive free ports, ``n + gap`` apart."""
    stride = n + gap
    base = _block().take(blocks * stride)
    return tuple(base + b * stride for b in range(blocks))
