"""Several vehicles in one process: one control thread and one I/O thread for all of them.

A fleet of one process per vehicle runs one 500 Hz control loop per process: on a 2-core
machine 20 such loops fit in CPU but not in timing (each wake-up waits behind the others in the
run queue). ``FleetHost`` runs K ``Runner`` vehicles in one process instead, so the machine
carries a few control loops (one per process, about one process per core) however many
vehicles there are:

- one control thread wakes at the attitude rate on absolute deadlines and steps every vehicle
  that is due in turn (``Runner.step``: inbox, tick, outbox, loop health). The compiled engine
  runs each vehicle's plant and cascade; the per-vehicle Python logic (commander, navigator,
  offboard, failsafe) runs at the position rate as before.
- disarmed vehicles at rest tick a position period at once (as a single runner does), and
  vehicle k does so on wake-ups k, k + B, k + 2B, ... (B = attitude/position ratio): their
  position steps are spread over the position period instead of landing on one wake-up. Armed
  vehicles start ticking on their own phase too, so their position steps are spread the same
  way.
- at rest (disarmed, landed, rotors stopped) the per-vehicle Python logic of the position
  step (land detector, auto-disarm, failsafe flags, navigator) runs at REST_POSITION_HZ instead
  of the position rate, phased across vehicles: nothing moves, commands act on receipt (a
  handled message makes the next snapshot fresh), and an armed vehicle runs every step at
  full rate. That Python logic, not the compiled plant/cascade, is what an idle vehicle costs
  (profiled: the position step and snapshot are ~3/4 of the control thread's time).
- one I/O thread serves every vehicle's links, outbox, streams and tlog between ticks.

Each vehicle keeps its own links, sysid, ports, parameters, failsafes and loop-health record;
a vehicle's lateness is measured when its own tick starts (the vehicles before it in the
wake-up count against it), so the loop bound holds per vehicle, not only for the loop. CPU
time is the process's, shared equally among its vehicles. A bug raised in one vehicle's tick
is caught and counted there (``Runner._guard``); a crash of the process stops its K vehicles
only (the supervisor reports and restarts it).
"""

from __future__ import annotations

import math
import select
import sys
import threading
import time
from typing import Any

from bridge.design_pool import DesignPool, TickSchedule
from bridge.health import HealthReport
from bridge.realtime import (
    RT_PRIORITY_CONTROL,
    RT_PRIORITY_IO,
    OverrunGuard,
    lock_memory,
    next_on_grid,
)
from bridge.runner import (
    STALL_S,
    Runner,
    RunnerOptions,
    leave_realtime,
    sleep_until,
)

REST_POSITION_HZ = 20.0    # the position-rate logic of a vehicle disarmed at rest [Hz]


class FleetHost:
    """The vehicles of ``options`` (one ``RunnerOptions`` each) on two shared threads.

    Parameters
    ----------
    options : list of RunnerOptions
        One per vehicle, built as for a single ``flightcore sitl`` (own ports and sysid). They
        must share the attitude rate and speed (one control loop).
    """

    def __init__(self, options: list[RunnerOptions]) -> None:
        if not options:
            raise ValueError("a fleet host needs at least one vehicle")
        hz = {(o.setup.controller.attitude_hz, o.speed) for o in options}
        if len(hz) != 1:
            raise ValueError("the vehicles of one host must share attitude rate and speed")
        self.designs = DesignPool()
        self.sched = TickSchedule()
        self.runners: list[Runner] = []
        try:
            for o in options:
                self.runners.append(Runner(o, designs=self.designs, sched=self.sched))
        except OSError:
            for r in self.runners:
                r.shutdown()
            raise
        # one control thread, so one stall watchdog (--watchdog-ms): the first vehicle's,
        # reported in its stats for the whole host
        self.watchdog = self.runners[0].watchdog
        for r in self.runners[1:]:
            r.watchdog = None
        v0 = self.runners[0].vehicle
        self.spread = max(1, v0.rates.position_every // v0.rates.attitude_every)
        for i, r in enumerate(self.runners):
            r.cpu_share = len(options)
            # at rest, the position-rate logic at REST_POSITION_HZ, phased across vehicles
            every = max(1, round(v0.config.position_hz / REST_POSITION_HZ))
            r.vehicle.set_rest_rate(every, (i // self.spread) % every)
        self.opts = options[0]
        self.stop = threading.Event()
        self.reanchor = False            # SIGUSR1: every vehicle's record starts again
        self.threads: list[threading.Thread] = []
        self.rt_control = False
        self.rt_io = False
        self.io_tid: int | None = None
        self.overrun = OverrunGuard()       # rule 2 of bridge.realtime, as Runner
        self.rt_left = ""
        self.memory = "not locked"

    @property
    def ready_lines(self) -> list[str]:
        return [r.ready_line for r in self.runners]

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        now = time.perf_counter()
        cpu = time.process_time()
        for r in self.runners:
            r.t_start, r.cpu_start = now, cpu
            r.gc_rec.install()
        if self.watchdog is not None:
            self.watchdog.start()
        io = threading.Thread(target=self._io_loop, name="fleet-io", daemon=True)
        io.start()
        self.threads.append(io)
        # the controller designs one after the other (each holds the GIL for ~0.1 s)
        threading.Thread(target=self._design_all, name="fleet-design", daemon=True).start()
        ctl = threading.Thread(target=self._control_loop, name="fleet-control", daemon=True)
        ctl.start()
        self.threads.append(ctl)

    def _design_all(self) -> None:
        for r in self.runners:
            if self.stop.is_set():
                return
            r._design_initial()

    def wait(self) -> None:
        self.stop.wait(self.opts.duration_s)
        self.stop.set()

    def request_stop(self) -> None:
        self.stop.set()
        for r in self.runners:
            r.request_stop()

    def shutdown(self) -> list[HealthReport]:
        """Stop both threads, then every vehicle (tlog flushed, sockets closed)."""
        self.request_stop()
        for th in self.threads:
            th.join(timeout=5.0)
        return [r.shutdown() for r in self.runners]

    def stats(self) -> list[dict[str, Any]]:
        out = []
        for r in self.runners:
            s = r.stats()
            s["sysid"] = r.opts.setup.sysid
            s["realtime"] = {"control": self.rt_control, "io": self.rt_io,
                             "left": self.rt_left, "memory": self.memory}
            s["host_vehicles"] = len(self.runners)
            out.append(s)
        return out

    # ------------------------------------------------------------------ control thread
    def _control_loop(self) -> None:
        self.rt_control = self.runners[0]._realtime(RT_PRIORITY_CONTROL)
        if self.rt_control:
            self.memory = lock_memory() or "locked"
        runners = self.runners
        v0 = runners[0].vehicle
        period = self.sched.period_s = 1.0 / (v0.config.attitude_hz * self.opts.speed)
        spin = self.opts.spin_us * 1e-6
        spread = self.spread
        # vehicle i first ticks on wake-up i mod spread (its phase), then whenever due
        due = [i % spread for i in range(len(runners))]
        wd = self.watchdog
        if wd is not None:
            wd.control_tid = threading.get_native_id()
        perf = time.perf_counter
        t0 = next_on_grid(perf(), period)    # deadlines on the clock's period grid (Runner's)
        k = 0
        while not self.stop.is_set():
            deadline = t0 + k * period
            if wd is not None:
                wd.arm(deadline)
            slept = sleep_until(deadline, spin)
            wake = perf()
            if self.reanchor:
                self.reanchor = False
                for r in runners:
                    r.restart_health(wake)
            lateness = wake - deadline
            if self.overrun.overran(slept, wake) and self.rt_control:
                self.rt_left = leave_realtime("flightcore sitl (fleet host)", lateness,
                                              self.io_tid)
                self.rt_control = self.rt_io = False
            if wd is not None:
                wd.woke = deadline
                if lateness > wd.bound_s:
                    wd.woke_late(deadline, lateness)
            if lateness > STALL_S:         # frozen: vehicle time pauses (as Runner does)
                for r in runners:
                    r.health.stall(lateness)
                shift = math.ceil(lateness / period) * period    # (whole periods: on the grid)
                t0 += shift
                deadline += shift
            for i, r in enumerate(runners):
                if due[i] > k:
                    continue
                if r.reanchor:             # its controller is up: its steady state starts
                    r.reanchor = False
                    r.restart_health(perf())
                start = perf()
                batch = r.step(deadline, start, start - deadline, period,
                               (k - i) % spread == 0)
                due[i] = k + batch
            if wd is not None:
                wd.tick_done(deadline)
            k += 1
            self.sched.ticked(t0 + k * period)

    # ------------------------------------------------------------------ I/O thread
    def _io_loop(self) -> None:
        self.io_tid = threading.get_native_id()
        self.rt_io = self.runners[0]._realtime(RT_PRIORITY_IO)
        owner: dict[Any, tuple[Runner, int]] = {}
        for r in self.runners:
            for i, link in enumerate(r.links):
                owner[link] = (r, i)
            owner[r.wake_r] = (r, -1)
        socks = list(owner)
        while not self.stop.is_set():
            timeout = min(r.io_timeout() for r in self.runners)
            try:
                readable, _, _ = select.select(socks, [], [], timeout)
            except (OSError, ValueError):
                break
            for sock in readable:
                r, index = owner[sock]
                if index < 0:
                    r.drain_wake()
                    continue
                _guarded(r, r._receive, sock, index)
            for r in self.runners:
                _guarded(r, r.io_service)
            self.runners[0]._gc_step()


def _guarded(r: Runner, fn: Any, *args: Any) -> None:
    """One vehicle's I/O; a bug in it is counted there and does not stop the others' I/O."""
    try:
        fn(*args)
    except Exception:                   # the shared I/O thread must survive one vehicle's bug
        r.errors += 1
        if r.errors == 1:
            import traceback
            traceback.print_exc(file=sys.stderr)
