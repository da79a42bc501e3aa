"""Start and stop ``flightcore sitl`` for real-client tests and benchmarks (no pytest inside).

The vehicle runs as a subprocess (``python -m tools.cli sitl ...``) on ports picked free on
127.0.0.1, with explicit ``--gcs-port/--gcs-remote/--api-port/--api-remote`` and ``--sysid``.
``SitlVehicle.start()`` waits for its ``flightcore sitl: ready ...`` line; ``stop()`` sends SIGINT
and collects its output and ``--stats-json``. Every wait is bounded.

Also small helpers shared by the interop tests and bench/bench_interop.py: tool discovery for
MAVSDK / MAVProxy, and a bounded pymavlink receive.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tests.conftest import STARTUP_S
from tests.ports import distinct_free_ports

REPO = Path(__file__).resolve().parents[2]
VENV_BIN = Path(sys.executable).parent
READY_RE = re.compile(r"flightcore sitl: ready sysid=(\d+) gcs=(\S+)->(\S+) api=(\S+)->(\S+)")
LOCALHOST = "127.0.0.1"
BIND_ATTEMPTS = 3            # vehicle starts on fresh ports after "cannot bind the links"


def mavsdk_available() -> bool:
    """True when the native MAVSDK 4 binding (``mavsdk.asyncio``) imports."""
    try:
        return importlib.util.find_spec("mavsdk.asyncio") is not None
    except (ImportError, ValueError):
        return False


def mavproxy_path() -> Path | None:
    """The ``mavproxy.py`` script next to this interpreter (or on PATH), if any."""
    cand = VENV_BIN / "mavproxy.py"
    if cand.is_file():
        return cand
    import shutil
    found = shutil.which("mavproxy.py")
    return Path(found) if found else None


@dataclass(frozen=True, slots=True)
class SitlPorts:
    """The UDP ports of one vehicle: it binds ``gcs``/``api`` and sends to the ``*_remote`` ones."""

    gcs: int
    gcs_remote: int
    api: int
    api_remote: int
    sysid: int = 1

    @classmethod
    def pick(cls, sysid: int = 1) -> SitlPorts:
        g, gr, a, ar = distinct_free_ports(4)
        return cls(g, gr, a, ar, sysid)

    def args(self) -> list[str]:
        return ["--sysid", str(self.sysid),
                "--gcs-port", str(self.gcs), "--gcs-remote", f"{LOCALHOST}:{self.gcs_remote}",
                "--api-port", str(self.api), "--api-remote", f"{LOCALHOST}:{self.api_remote}"]


def in_realtime_thread(fn: Any, *args: Any, timeout_s: float = 300.0) -> Any:
    """``fn(*args)`` on a new thread at the clients' SCHED_FIFO priority (where permitted), as
    ``flightcore fly --realtime`` runs: for a client flown from the test process itself, whose
    own threads must stay at normal priority. Returns its result or raises its exception."""
    from concurrent.futures import ThreadPoolExecutor

    from bridge.realtime import RT_PRIORITY_CLIENT, set_fifo

    def run() -> Any:
        set_fifo(RT_PRIORITY_CLIENT, inherit=True)       # as fly --realtime
        return fn(*args)
    with ThreadPoolExecutor(1) as pool:
        return pool.submit(run).result(timeout_s)


class SitlError(RuntimeError):
    """The vehicle did not start, or died; the message carries its output."""


@dataclass
class SitlVehicle:
    """One ``flightcore sitl`` subprocess.

    Parameters
    ----------
    ports : SitlPorts
        Ports and sysid (``SitlPorts.pick()`` for free ones).
    extra_args : sequence of str
        More CLI arguments (``--controller``, ``--speed``, ``--home``, ...).
    stats_json : bool
        Pass ``--stats-json`` to a temporary file, read back by ``stop()``.
    tlog : Path or None
        Pass ``--log`` with this path.
    realtime : bool
        Pass ``--realtime`` (SCHED_FIFO loop where permitted): for tests that bound tracking
        error in wall time, so a busy machine cannot starve the simulation.
    """

    ports: SitlPorts = field(default_factory=SitlPorts.pick)
    extra_args: Sequence[str] = ()
    stats_json: bool = True
    tlog: Path | None = None
    realtime: bool = False
    proc: subprocess.Popen[str] | None = field(default=None, init=False)
    started_at: float = field(default=0.0, init=False)     # time.monotonic() at spawn [s]
    ready_at: float = field(default=0.0, init=False)       # time.monotonic() at ready line [s]
    ready_line: str = field(default="", init=False)
    stats: dict[str, Any] | None = field(default=None, init=False)
    returncode: int | None = field(default=None, init=False)
    _out: list[str] = field(default_factory=list, init=False)
    _err: list[str] = field(default_factory=list, init=False)
    _ready: threading.Event = field(default_factory=threading.Event, init=False)
    _tmpdir: tempfile.TemporaryDirectory[str] | None = field(default=None, init=False)
    _threads: list[threading.Thread] = field(default_factory=list, init=False)

    @property
    def stats_path(self) -> Path | None:
        return Path(self._tmpdir.name) / "stats.json" if self._tmpdir else None

    @property
    def pid(self) -> int:
        if self.proc is None:
            raise SitlError("vehicle not started")
        return self.proc.pid

    def command(self) -> list[str]:
        cmd = [sys.executable, "-m", "tools.cli", "sitl", *self.ports.args(), *self.extra_args]
        if self.stats_path is not None:
            cmd += ["--stats-json", str(self.stats_path)]
        if self.tlog is not None:
            cmd += ["--log", str(self.tlog)]
        if self.realtime:
            cmd.append("--realtime")
        return cmd

    def start(self, timeout_s: float = STARTUP_S) -> SitlVehicle:
        """Spawn the vehicle and wait (at most ``timeout_s``) for its ready line.

        A port picked free can be taken by another process before the vehicle binds it (the
        suite runs several test processes at once): when the vehicle reports "cannot bind the
        links" it is started again on fresh ``gcs``/``api`` ports (the ports it binds; the
        remote ports belong to the test's clients), up to BIND_ATTEMPTS times."""
        for attempt in range(BIND_ATTEMPTS):
            try:
                return self._start_once(timeout_s)
            except SitlError as exc:
                if "cannot bind the links" not in str(exc) or attempt == BIND_ATTEMPTS - 1:
                    raise
                g, a = distinct_free_ports(2)
                self.ports = SitlPorts(g, self.ports.gcs_remote, a, self.ports.api_remote,
                                       self.ports.sysid)
                self._out.clear()
                self._err.clear()
                self._threads.clear()
        raise AssertionError("unreachable")

    def _start_once(self, timeout_s: float) -> SitlVehicle:
        if self.stats_json:
            self._tmpdir = tempfile.TemporaryDirectory(prefix="fc-sitl-")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.started_at = time.monotonic()
        self.proc = subprocess.Popen(self.command(), cwd=REPO, env=env, text=True,
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, bufsize=1)
        for stream, sink in ((self.proc.stdout, self._out), (self.proc.stderr, self._err)):
            t = threading.Thread(target=self._drain, args=(stream, sink), daemon=True)
            t.start()
            self._threads.append(t)
        deadline = time.monotonic() + timeout_s
        while not self._ready.wait(0.05):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                what = (f"exited with code {self.proc.returncode}"
                        if self.proc.poll() is not None else f"not ready after {timeout_s} s")
                self.kill()
                for t in self._threads:             # all its output, for the message
                    t.join(2.0)
                raise SitlError(f"flightcore sitl {what}\n{self.output()}")
        return self

    def _drain(self, stream: Any, sink: list[str]) -> None:
        for line in stream:
            sink.append(line)
            if not self._ready.is_set() and READY_RE.search(line):
                self.ready_at = time.monotonic()
                self.ready_line = line.strip()
                self._ready.set()
        stream.close()

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def check_alive(self) -> None:
        """Raise SitlError with the vehicle's output if it has died."""
        if self.proc is not None and self.proc.poll() is not None:
            raise SitlError(f"flightcore sitl died (code {self.proc.returncode})\n"
                            f"{self.output()}")

    def output(self) -> str:
        """Everything the vehicle printed so far (stdout then stderr), for failure messages."""
        return ("--- sitl stdout ---\n" + "".join(self._out[-200:])
                + "--- sitl stderr ---\n" + "".join(self._err[-200:]))

    def stop(self, timeout_s: float = 15.0) -> int:
        """SIGINT, wait for a clean exit (kill after ``timeout_s``); read --stats-json."""
        if self.proc is None:
            return 0
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.kill()
        for t in self._threads:
            t.join(2.0)
        self.returncode = self.proc.returncode
        path = self.stats_path
        if path is not None and path.is_file():
            with contextlib.suppress(ValueError, OSError):
                self.stats = json.loads(path.read_text())
        if self._tmpdir is not None:
            self._tmpdir.cleanup()
            self._tmpdir = None
        return int(self.returncode or 0)

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(5.0)

    def cpu_seconds(self) -> float:
        """User + system CPU time of the vehicle process so far [s] (Linux /proc)."""
        fields = Path(f"/proc/{self.pid}/stat").read_text().rsplit(")", 1)[1].split()
        ticks = int(fields[11]) + int(fields[12])      # utime, stime (fields 14, 15)
        return ticks / os.sysconf("SC_CLK_TCK")

    def __enter__(self) -> SitlVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


@contextlib.contextmanager
def running_vehicle(timeout_s: float = STARTUP_S, **kwargs: Any) -> Iterator[SitlVehicle]:
    """``with running_vehicle(extra_args=[...]) as v:`` start, yield, always stop."""
    v = SitlVehicle(**kwargs)
    v.start(timeout_s)
    try:
        yield v
    finally:
        v.stop()


def recv_match(conn: Any, types: str | Sequence[str], timeout_s: float,
               cond: Any = None) -> Any:
    """pymavlink ``recv_match`` with a hard deadline; returns the message or None."""
    deadline = time.monotonic() + timeout_s
    wanted = {types} if isinstance(types, str) else set(types)
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        msg = conn.recv_match(type=list(wanted), blocking=True, timeout=min(left, 0.5))
        if msg is not None and (cond is None or cond(msg)):
            return msg


async def until(subscribe: Any, pred: Any, timeout_s: float, what: str) -> Any:
    """First value of the async generator ``subscribe()`` for which ``pred(value)`` holds.

    Raises AssertionError naming ``what`` and the last value seen after ``timeout_s`` [s].
    """
    import asyncio
    last: list[Any] = []
    agen = subscribe()

    async def scan() -> Any:
        async for v in agen:
            last[:] = [v]
            if pred(v):
                return v
        raise AssertionError(f"{what}: stream ended")

    try:
        return await asyncio.wait_for(scan(), timeout_s)
    except TimeoutError:
        seen = last[0] if last else "nothing"
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what}; "
                             f"last value: {seen!r}") from None
    finally:
        await agen.aclose()


def ned_offset_to_latlon(lat_deg: float, lon_deg: float, north_m: float,
                         east_m: float) -> tuple[float, float]:
    """Latitude/longitude [deg] ``north_m``/``east_m`` [m] from (lat, lon) (flat earth)."""
    import math
    r = 6378137.0
    return (lat_deg + math.degrees(north_m / r),
            lon_deg + math.degrees(east_m / (r * math.cos(math.radians(lat_deg)))))
