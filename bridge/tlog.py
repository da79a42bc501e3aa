"""Telemetry log writer in the MAVProxy/QGroundControl format.

Each record is a big-endian uint64 of microseconds since the Unix epoch followed by the raw
MAVLink packet. Records collect in memory and go to the file in one ``os.write`` at least every
``FLUSH_EVERY_S`` (and when ``FLUSH_BYTES`` pile up, and on close): after ``kill -9`` the file
holds everything up to at most ``FLUSH_EVERY_S`` before the kill (the page cache outlives the
process; power loss is another matter). A failing disk (full, read-only, I/O error) never stops
the vehicle: the writer says so once on stderr, cuts the file back to its last whole record,
stops logging and counts what it drops.
"""

from __future__ import annotations

import contextlib
import os
import struct
import sys
import time
from pathlib import Path
from typing import Any, TextIO

from flightcore.errors import FlightcoreError

FLUSH_EVERY_S = 0.25
FLUSH_BYTES = 64 * 1024
_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Append-only tlog; ``write`` / ``maybe_flush`` are called from one thread only.

    Raises FlightcoreError when the file cannot be created; write errors later are reported
    on ``err`` once and end logging (``failed``), never raise.
    """

    def __init__(self, path: str | Path, err: TextIO | None = None) -> None:
        self.path = str(path)
        self.err = err
        try:
            self.fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as exc:
            raise FlightcoreError(f"cannot write tlog {path}: {exc.strerror}") from None
        self.buf = bytearray()
        self.pending = 0          # records in buf
        self.last_flush = time.monotonic()
        self.records = 0          # records handed to write()
        self.written = 0          # bytes on disk (whole records)
        self.dropped = 0          # records lost to a write error
        self.failed: str | None = None
        self.closed = False

    def write(self, packet: bytes, t_unix_s: float | None = None) -> None:
        self.records += 1
        if self.failed is not None:
            self.dropped += 1
            return
        us = int((time.time() if t_unix_s is None else t_unix_s) * 1e6)
        self.buf += _STAMP.pack(us)
        self.buf += packet
        self.pending += 1
        if len(self.buf) >= FLUSH_BYTES:
            self.flush()

    def maybe_flush(self) -> None:
        if self.buf and time.monotonic() - self.last_flush >= FLUSH_EVERY_S:
            self.flush()

    def flush(self) -> None:
        """Write the pending records (whole records only; on error: report, stop logging)."""
        self.last_flush = time.monotonic()
        if not self.buf or self.failed is not None:
            return
        view = memoryview(self.buf)
        done = 0
        try:
            while done < len(view):
                done += os.write(self.fd, view[done:])
        except OSError as exc:
            view.release()
            self._fail(exc)
            return
        view.release()
        self.written += done
        self.buf.clear()
        self.pending = 0

    def _fail(self, exc: OSError) -> None:
        self.failed = exc.strerror or str(exc)
        with contextlib.suppress(OSError):
            os.ftruncate(self.fd, self.written)  # no half record at the end of the file
        self.dropped += self.pending
        self.buf.clear()
        self.pending = 0
        stream: Any = self.err if self.err is not None else sys.stderr
        with contextlib.suppress(OSError, ValueError):
            print(f"flightcore sitl: tlog {self.path}: write failed ({self.failed}); logging "
                  f"stopped, the flight continues ({self.records - self.dropped} records, "
                  f"{self.written} bytes kept)", file=stream, flush=True)

    def stats(self) -> dict[str, Any]:
        return {"path": self.path, "records": self.records, "bytes": self.written,
                "dropped_records": self.dropped, "error": self.failed}

    def close(self) -> None:
        if self.closed:
            return
        self.flush()
        self.closed = True
        with contextlib.suppress(OSError):
            os.close(self.fd)
