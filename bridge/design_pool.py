"""What the control loop shares with the threads around it: the design process and the tick
schedule. One of each per process, so several runners in one process (a fleet host) share the
design process and one control loop's schedule."""

from __future__ import annotations

import contextlib
import math
import os
import signal
import threading
import time
from typing import Any

DESIGN_TIMEOUT_S = 120.0       # a redesign in the design process (normally ~0.1 s)
PARENT_POLL_S = 0.5            # the design process checks this often that its vehicle lives
IO_GUARD_S = 0.0005            # other work stops this long before a control deadline (GIL free)
IO_WAIT_MAX_S = 0.02           # longest another thread waits for a tick that does not come


def _exit_with_parent(parent_pid: int) -> None:
    """Design-process initializer: exit as soon as the vehicle process is gone (a vehicle
    killed with SIGKILL cannot shut its pool down, and the forked worker holds both ends of
    its own queue pipes, so it would never see an end of file and live on as an orphan)."""
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(0)
    threading.Thread(target=watch, name="design-parent-watch", daemon=True).start()


class TickSchedule:
    """The control thread publishes its next deadline and counts finished ticks, so the
    threads that take the GIL for other work (I/O, MQTT) do it only between ticks
    (``between_ticks``)."""

    def __init__(self, wait_max_s: float = IO_WAIT_MAX_S) -> None:
        self.wait_max_s = wait_max_s       # longest wait for a tick that does not come [s]
        self.next_deadline = math.inf      # perf_counter of the next control deadline [s]
        self.period_s = math.inf           # control period [s] (set by the loop)
        self.tick_seq = 0
        self.cond = threading.Condition(threading.Lock())
        self.io_waits = 0

    def ticked(self, next_deadline: float) -> None:
        """Control thread: a tick is done, the next one is due at ``next_deadline``."""
        self.next_deadline = next_deadline
        with self.cond:
            self.tick_seq += 1
            self.cond.notify_all()

    def between_ticks(self, stop: threading.Event | None = None) -> None:
        """Any other thread, before a bounded unit of Python work: while a tick is due within
        ``IO_GUARD_S`` (or is running), wait for it to finish, so the control thread finds the
        GIL free at its deadline instead of waiting up to a switch interval for that work to
        let go. A loop more than a period behind its schedule (starved of CPU, catching up
        tick by tick) is not waited for: that would throttle telemetry and setpoints to one
        unit per tick just when it is late. ``stop`` set: no wait."""
        left = self.next_deadline - time.perf_counter()
        if left >= IO_GUARD_S or left < -self.period_s:
            return
        seq = self.tick_seq
        self.io_waits += 1
        with self.cond:
            self.cond.wait_for(
                lambda: self.tick_seq != seq or (stop is not None and stop.is_set()),
                self.wait_max_s)


class DesignPool:
    """``flightcore.design.design`` in a separate process (python-control/scipy hold the
    GIL for tens of ms per design: in a thread of this process a redesign in flight
    delayed control ticks), or here if that process cannot be had."""

    def __init__(self) -> None:
        self._pool: Any = None
        self._failed = False
        self._stopped = False
        self._lock = threading.Lock()

    def design(self, config: Any, model: Any) -> Any:
        from concurrent.futures import ProcessPoolExecutor
        from concurrent.futures.process import BrokenProcessPool

        from flightcore.design import design
        with self._lock:
            if self._pool is None and not self._failed:
                try:
                    import multiprocessing
                    # forked from the normal-priority design thread at start-up: the worker
                    # has flightcore and scipy imported already (python-control too unless
                    # the start-up design came from flightcore.lqr_cache: then a redesign
                    # with new weights imports it there, never in the vehicle), and the
                    # normal scheduling policy (a process inherits its creator's)
                    self._pool = ProcessPoolExecutor(
                        1, mp_context=multiprocessing.get_context("fork"),
                        initializer=_exit_with_parent, initargs=(os.getpid(),))
                except (OSError, ValueError, ImportError):
                    self._failed = True
            pool = self._pool
        if pool is not None:
            try:
                return pool.submit(design, config, model).result(DESIGN_TIMEOUT_S)
            except (BrokenProcessPool, OSError, RuntimeError):
                pass                              # the process is gone: design here
        if self._stopped:
            raise RuntimeError("the design process was stopped with its vehicle")
        return design(config, model)

    def shutdown(self) -> None:
        """Stop the design process now, a design running in it included: it is for a vehicle
        that is stopping, and the interpreter's exit waits for it (``concurrent.futures``
        joins its worker processes at exit, however long the running item takes: a redesign
        that imports python-control on a loaded machine, or a forked worker that never
        finishes). A design asked for from now on, or waiting on it, raises RuntimeError."""
        with self._lock:
            pool, self._pool = self._pool, None
            self._failed = self._stopped = True
        if pool is None:
            return
        workers = list(getattr(pool, "_processes", None) or {})   # pids (no public API < 3.14)
        pool.shutdown(wait=False, cancel_futures=True)
        for pid in workers:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
