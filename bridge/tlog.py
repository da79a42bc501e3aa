"""Telemetry log writer in the MAVProxy/QGroundControl format.

Each record is a big-endian uint64 of microseconds since the Unix epoch followed by the raw
MAVLink packet. The file is flushed at least once a second and on close.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path

from flightcore.errors import FlightcoreError

FLUSH_EVERY_S = 0.5


class TlogWriter:
    """Append-only tlog; ``write`` is called from the I/O thread only."""

    def __init__(self, path: str | Path) -> None:
        try:
            self.f = open(path, "wb")       # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise FlightcoreError(f"cannot write tlog {path}: {exc.strerror}") from None
        self.last_flush = time.monotonic()
        self.records = 0

    def write(self, packet: bytes, t_unix_s: float | None = None) -> None:
        us = int((time.time() if t_unix_s is None else t_unix_s) * 1e6)
        self.f.write(struct.pack(">Q", us))
        self.f.write(packet)
        self.records += 1

    def maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self.last_flush >= FLUSH_EVERY_S:
            self.f.flush()
            self.last_flush = now

    def close(self) -> None:
        if not self.f.closed:
            self.f.flush()
            self.f.close()
