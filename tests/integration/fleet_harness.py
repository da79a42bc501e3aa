"""Start and stop ``flightcore sitl --count N`` for the fleet tests and ``bench fleet``.

The group runs on four blocks of N consecutive UDP ports picked free on 127.0.0.1 (vehicle k:
base + k, as ``--instance k`` offsets them). ``start()`` waits for the ``fleet ready`` line;
``stop()`` sends SIGINT and reads the group's ``--stats-json`` (each vehicle's loop health and
MQTT counters). Every wait is bounded.
"""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tests.ports import port_blocks

LOCALHOST = "127.0.0.1"


@dataclass
class FleetProc:
    """One ``flightcore sitl --count N`` process (the supervisor and its N vehicles)."""

    count: int
    extra_args: tuple[str, ...] = ()
    sysid: int = 1
    ready_timeout_s: float = 120.0
    bases: tuple[int, ...] = ()
    proc: subprocess.Popen[str] | None = None
    lines: list[str] = field(default_factory=list)
    stats_path: Path | None = None
    _tmp: Any = None
    _reader: threading.Thread | None = None

    @property
    def gcs(self) -> int:
        return self.bases[0]

    @property
    def gcs_remote(self) -> int:
        return self.bases[1]

    @property
    def api(self) -> int:
        return self.bases[2]

    @property
    def api_remote(self) -> int:
        return self.bases[3]

    def command(self) -> list[str]:
        return [sys.executable, "-m", "tools.cli", "sitl", "--count", str(self.count),
                "--sysid", str(self.sysid), "--gcs-port", str(self.gcs),
                "--gcs-remote", f"{LOCALHOST}:{self.gcs_remote}", "--api-port", str(self.api),
                "--api-remote", f"{LOCALHOST}:{self.api_remote}",
                "--stats-json", str(self.stats_path), *self.extra_args]

    def start(self) -> FleetProc:
        if not self.bases:
            self.bases = port_blocks(self.count)
        self._tmp = tempfile.TemporaryDirectory(prefix="fleet-test-")
        self.stats_path = Path(self._tmp.name) / "fleet.json"
        self.proc = subprocess.Popen(self.command(), stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, bufsize=1)
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()
        deadline = time.monotonic() + self.ready_timeout_s
        while not any(ln.startswith("flightcore sitl: fleet ready") for ln in self.lines):
            if self.proc.poll() is not None:
                raise AssertionError(f"fleet exited {self.proc.returncode}:\n{self.output()}")
            if time.monotonic() > deadline:
                self.stop()
                raise AssertionError(f"fleet not ready in {self.ready_timeout_s} s:\n"
                                     f"{self.output()}")
            time.sleep(0.1)
        return self

    def _drain(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def output(self) -> str:
        return "\n".join(self.lines[-80:])

    def pids(self) -> list[int]:
        """The vehicle processes (children of the supervisor)."""
        assert self.proc is not None
        try:
            text = Path(f"/proc/{self.proc.pid}/task/{self.proc.pid}/children").read_text()
        except OSError:
            return []
        return [int(p) for p in text.split()]

    def stop(self, timeout_s: float = 60.0) -> dict[str, Any]:
        """SIGINT, wait, return the group's stats (``{"vehicles": [...]}``)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10.0)
        if self._reader is not None:
            self._reader.join(5.0)
        out: dict[str, Any] = {}
        if self.stats_path is not None:
            with contextlib.suppress(OSError, ValueError):
                out = json.loads(self.stats_path.read_text())
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
        return out

    def __enter__(self) -> FleetProc:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
