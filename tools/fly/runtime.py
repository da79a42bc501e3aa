"""Run-time helpers of a flight: phase timing, the setpoint streamer thread, the progress bar."""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from enum import Enum
from types import FrameType
from typing import Any, TextIO

from tools.fly.link import Link
from tools.fly.plan import Setpoint


class Phase(Enum):
    """Flight phases in order."""

    CONNECT = "connect"
    HEALTH = "health"
    ARM = "arm"
    TAKEOFF = "takeoff"
    OFFBOARD = "offboard"
    TRACK = "track"
    DESCEND = "descend"
    UPLOAD = "upload"
    MISSION = "mission"
    HOLD = "hold"
    LAND = "land"


class PhaseClock:
    """Wall time [s] spent in each phase; ``current`` is the phase being run."""

    def __init__(self, log: Callable[[str], None]) -> None:
        self.times: dict[Phase, float] = {}
        self.current: Phase | None = None
        self._log = log

    @contextmanager
    def run(self, phase: Phase, what: str) -> Iterator[None]:
        self.current = phase
        self._log(f"fly: {phase.value}: {what}")
        t0 = time.monotonic()
        try:
            yield
        finally:
            self.times[phase] = self.times.get(phase, 0.0) + time.monotonic() - t0


class InterruptLatch:
    """Ctrl-C (SIGINT, and SIGTERM where the CLI maps it to Ctrl-C) as a latched state.

    CPython runs a Python signal handler in the main thread at its next bytecode boundary, even
    inside a finalizer (``__del__``, a weakref or GC callback run by the collector); a
    KeyboardInterrupt raised there is printed as "Exception ignored" and lost. So the handler
    installed here counts the signal before raising, and the flight loops call ``check()``: a
    lost KeyboardInterrupt is raised again at the next check (at most one poll period later).
    """

    def __init__(self) -> None:
        self.received = 0
        self.handled = 0
        self._old: dict[int, Any] = {}

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        self.received += 1
        old = self._old.get(signum)
        if callable(old):
            old(signum, frame)
        raise KeyboardInterrupt

    @contextmanager
    def installed(self) -> Iterator[InterruptLatch]:
        """Install the handlers while the block runs (main thread only; else a no-op)."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        sigs = [signal.SIGINT]
        if callable(signal.getsignal(signal.SIGTERM)):     # the CLI maps SIGTERM to Ctrl-C
            sigs.append(signal.SIGTERM)
        self._old = {s: signal.signal(s, self._on_signal) for s in sigs}
        try:
            yield self
        finally:
            for s, h in self._old.items():
                signal.signal(s, h)
            self._old = {}

    def acknowledge(self) -> None:
        """The KeyboardInterrupt of every signal so far has been caught and acted on."""
        self.handled = self.received

    def check(self) -> None:
        """Raise KeyboardInterrupt for a signal whose exception was lost."""
        if self.received > self.handled:
            self.handled = self.received
            raise KeyboardInterrupt


SetpointFn = Callable[[float], Setpoint]   # monotonic time [s] -> setpoint


class Streamer:
    """Sends SET_POSITION_TARGET_LOCAL_NED at ``rate_hz`` from a background thread.

    ``source`` maps the monotonic clock [s] to a setpoint and can be swapped while running.
    Subclasses send something else for the same setpoints by overriding ``emit``.
    """

    def __init__(self, link: Link, rate_hz: float) -> None:
        self.link = link
        self.period_s = 1.0 / rate_hz
        self.sent = 0
        self.late = 0
        self.error: BaseException | None = None
        self.last: Setpoint | None = None
        self._source: SetpointFn | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._boot = time.monotonic()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self, source: SetpointFn) -> None:
        self._source = source
        if self.running:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="fly-setpoints", daemon=True)
        self._thread.start()

    def set_source(self, source: SetpointFn) -> None:
        self._source = source

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def boot_ms(self, now: float) -> int:
        """Our time since the streamer was made [ms] (the setpoints' time_boot_ms)."""
        return int((now - self._boot) * 1000)

    def emit(self, now: float, sp: Setpoint) -> bool:
        """Send setpoint ``sp`` for monotonic time ``now`` [s]; True when something was sent."""
        self.link.send_setpoint(self.boot_ms(now), sp.pos_ned_m, sp.vel_ned_m_s,
                                sp.acc_ned_m_s2, sp.yaw_rad, sp.yaw_rate_rad_s)
        return True

    def _run(self) -> None:
        nxt = time.monotonic()
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                src = self._source
                if src is not None:
                    sp = src(now)
                    if self.emit(now, sp):
                        self.sent += 1
                    self.last = sp
                nxt += self.period_s
                delay = nxt - time.monotonic()
                if delay < -5 * self.period_s:      # fell far behind: do not burst
                    self.late += 1
                    nxt = time.monotonic()
                elif delay > 0:
                    self._stop.wait(delay)
        except BaseException as exc:  # reported by the main thread
            self.error = exc


class Progress:
    """One-line progress bar with live tracking error on a terminal (silent otherwise)."""

    WIDTH = 28

    def __init__(self, out: TextIO = sys.stderr, enabled: bool | None = None,
                 log: Callable[[str], None] | None = None, log_every_s: float = 5.0) -> None:
        self.out = out
        self.enabled = out.isatty() if enabled is None else enabled
        self._log = log
        self._log_every_s = log_every_s
        self._last = 0.0
        self._last_log = time.monotonic()
        self._shown = False

    def update(self, label: str, t_s: float, total_s: float, err_m: float, max_m: float) -> None:
        now = time.monotonic()
        if not self.enabled:
            if self._log is not None and now - self._last_log >= self._log_every_s:
                self._last_log = now
                self._log(f"fly: {label}: {t_s:5.1f}/{total_s:.1f} s, error {err_m:.2f} m "
                          f"(max {max_m:.2f} m)")
            return
        if now - self._last < 0.1:
            return
        self._last = now
        frac = min(max(t_s / total_s if total_s > 0 else 1.0, 0.0), 1.0)
        n = int(frac * self.WIDTH)
        bar = "#" * n + "." * (self.WIDTH - n)
        self.out.write(f"\r{label} [{bar}] {frac * 100:3.0f}% {t_s:5.1f}/{total_s:.1f} s  "
                       f"err {err_m:5.2f} m  max {max_m:5.2f} m ")
        self.out.flush()
        self._shown = True

    def finish(self) -> None:
        if self._shown:
            self.out.write("\n")
            self.out.flush()
            self._shown = False
