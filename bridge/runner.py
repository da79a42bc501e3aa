"""Real-time runner: a deadline-scheduled control thread and a socket I/O thread.

The control thread wakes at the attitude rate (x ``speed``) on absolute deadlines (no drift),
drains the bounded inbox (latest setpoint wins), ticks the vehicle and hands its outbox to the
I/O thread; it never touches a socket. The I/O thread parses datagrams, writes the tlog and
sends the telemetry streams from the latest vehicle snapshot.
"""

from __future__ import annotations

import contextlib
import gc
import math
import os
import select
import signal
import socket
import struct
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mav

from bridge.cpu_probe import CpuProbe, make_probe
from bridge.design_pool import DesignPool, TickSchedule
from bridge.geo import Geo
from bridge.health import HealthMonitor, HealthReport
from bridge.link import Addr, Link
from bridge.realtime import (
    RT_OVERRUN_S,
    RT_PRIORITY_CONTROL,
    RT_PRIORITY_IO,
    RT_PRIORITY_WATCHDOG,
    OverrunGuard,
    lock_memory,
    next_on_grid,
    set_fifo,
    set_normal,
)
from bridge.streams import BUILDERS, LinkKind
from bridge.tlog import TlogWriter
from bridge.vehicle import TICK_PHASES, Out, StreamAction, Vehicle, VehicleSetup
from bridge.watchdog import GcRecorder, Watchdog
from flightcore.errors import FlightcoreError

try:
    import resource
except ImportError:                  # not on this platform: no context-switch counts
    resource = None  # type: ignore[assignment]

INBOX_MAX = 512
SETPOINT_BURST_MAX = 16        # setpoints kept between two ticks (oldest dropped, counted)
SETPOINT_TYPES = frozenset({"SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET",
                            "SET_POSITION_TARGET_GLOBAL_INT"})
# Once flying, a thread waiting for the GIL makes its holder drop it after one control period
# (CPython's switch interval; default 5 ms). At 0.5 ms the I/O thread, woken by a datagram
# in the middle of a tick that ran long, made the tick drop the GIL and wait to get it back
# (a wake-up of a sleeping thread; on a VM a vCPU the host must run again): 850 and 46 of 60000
# wake-ups blocked in two 2-minute bench loops, 14 and 24 with one period. The other threads
# do not hold the GIL at a deadline (TickSchedule.between_ticks), so the loop does not wait
# for this interval either.
SWITCH_INTERVAL_PERIODS = 1.0
SWITCH_INTERVAL_MAX_S = 0.005  # CPython's default
GC_YOUNG = 700                 # collect the young generation after this many allocations
GC_OLDER = 10                  # (CPython's default thresholds, run by the I/O thread instead)
# a late wake-up's time [us] in runner.stats()["miss_phases_us"]: the inbox, the flying
# tick's parts (Vehicle.phase_s; 0 in a rest tick), and the rest (a rest tick, bookkeeping)
MISS_PHASES = ("inbox", *TICK_PHASES, "other")
STALL_S = 0.5                  # further behind than this: a freeze; vehicle time pauses
# (shorter delays are caught up tick by tick, keeping vehicle time locked to wall time so
# TIMESYNC offsets stay valid; longer ones would otherwise look like a setpoint loss)


@dataclass(frozen=True, slots=True)
class RunnerOptions:
    """Everything ``flightcore sitl`` configures."""

    setup: VehicleSetup
    gcs_bind: Addr
    gcs_remote: Addr
    api_bind: Addr
    api_remote: Addr
    speed: float = 1.0
    log_path: str | None = None
    duration_s: float | None = None
    spin_us: float = 0.0       # busy-wait this long before a deadline (0 = sleep only)
    realtime: bool = False     # try SCHED_FIFO for the control and I/O threads (Linux)
    signing_key: bytes | None = None   # MAVLink 2 signing on both links when set
    watchdog_ms: float = 0.0   # dump every thread's stack when a tick is this late (0 = off)


class Runner:
    """Owns the links, the threads and the vehicle of one ``flightcore sitl``."""

    def __init__(self, opts: RunnerOptions, designs: DesignPool | None = None,
                 sched: TickSchedule | None = None) -> None:
        self.opts = opts
        self.designs = designs or DesignPool()
        # the control loop's schedule (a fleet host shares one among its vehicles)
        self.sched = sched or TickSchedule()
        self.cpu_share = 1             # vehicles sharing this process's CPU time (fleet host)
        self.vehicle = Vehicle(opts.setup, designer=self._designer)
        s = opts.setup
        self.links = [Link("gcs", LinkKind.GCS, opts.gcs_bind, opts.gcs_remote, s.sysid,
                           s.compid),
                      Link("api", LinkKind.API, opts.api_bind, opts.api_remote, s.sysid,
                           s.compid)]
        if opts.signing_key is not None:
            for i, link in enumerate(self.links):
                link.enable_signing(opts.signing_key, i)
        self.tlog: TlogWriter | None = None
        self.tlog_error: str | None = None
        if opts.log_path:
            try:
                self.tlog = TlogWriter(opts.log_path)
            except FlightcoreError as exc:      # the vehicle flies without its log
                self.tlog_error = str(exc)
                print(f"flightcore sitl: {exc}; running without a telemetry log",
                      file=sys.stderr, flush=True)
        self.inbox: deque[tuple[Any, int] | Callable[[], None]] = deque()
        # setpoints since the last tick, oldest first: each is validated and counted by the
        # vehicle, the last valid one wins (a single latest-wins slot let a malformed setpoint
        # displace a good one, and dropped whichever was displaced uncounted)
        self.setpoints: list[deque[tuple[Any, int, float]]] = [deque(), deque()]  # per link
        self.outq: deque[Out | StreamAction] = deque()
        self.stop = threading.Event()
        self.wake_r, self.wake_w = socket.socketpair()
        self.wake_r.setblocking(False)
        self.wake_w.setblocking(False)
        cfg = s.controller
        self.health = HealthMonitor(cfg.attitude_hz, cfg.position_hz)
        self.nvcsw_end = -1            # the control thread's voluntary switches at its last end
        self.dropped = 0
        self.errors = 0                     # handler exceptions survived (bugs; should be 0)
        self.pending_latency: float | None = None
        self.threads: list[threading.Thread] = []
        # every outgoing message, after it was sent: ``tap(msg, link)`` on the I/O thread
        # (streams, answers, STATUSTEXT; msg is packed, so msg.get_msgbuf() is the wire bytes)
        self.on_send: list[Callable[[Any, Link], None]] = []
        self.t_start = 0.0
        self.cpu_start = 0.0
        self.wall_s = 0.0
        self.boot_s = math.nan              # start to controller ready [s]
        self.rt_control = False
        self.reanchor = False
        self.clock_ref = (time.perf_counter(), 0.0)
        self.rt_io = False
        self.io_tid: int | None = None      # the I/O thread's native id, once it runs
        self.overrun = OverrunGuard()       # the loop gives the CPU back when it cannot keep up
        self.rt_left = ""                   # why it did ("" while it has not)
        self.memory = "not locked"          # real time: "locked", or why not (lock_memory)
        self.cpu_s = 0.0
        self.gc_rec = GcRecorder()
        self.watchdog = (Watchdog(opts.watchdog_ms * 1e-3, self.gc_rec,
                                  RT_PRIORITY_WATCHDOG if opts.realtime else 0)
                         if opts.watchdog_ms > 0 else None)
        # with the watchdog, every wake-up times a fixed unit of compiled work at its start
        # and end: how fast the CPU ran around a late tick (bridge.cpu_probe)
        self.probe: CpuProbe | None = make_probe() if self.watchdog is not None else None
        self.ready_line = (
            f"flightcore sitl: ready sysid={s.sysid} "
            f"gcs={_fmt(self.links[0].bind_addr)}->{_fmt(opts.gcs_remote)} "
            f"api={_fmt(self.links[1].bind_addr)}->{_fmt(opts.api_remote)}")

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Start I/O (heartbeats at once), the controller design and the control loop."""
        self.t_start = time.perf_counter()
        self.cpu_start = time.process_time()
        self.gc_rec.install()
        if self.watchdog is not None:
            self.watchdog.start()
        io = threading.Thread(target=self._io_loop, name="sitl-io", daemon=True)
        io.start()
        self.threads.append(io)
        design = threading.Thread(target=self._design_initial, name="sitl-design", daemon=True)
        design.start()
        ctl = threading.Thread(target=self._control_loop, name="sitl-control", daemon=True)
        ctl.start()
        self.threads.append(ctl)

    def wait(self) -> None:
        """Block until stopped (signal, --duration or ``request_stop``).

        One wait without periodic wake-ups: a main thread that woke (and took the GIL) at a
        normal priority could be preempted while holding it and stall the control loop.
        """
        self.stop.wait(self.opts.duration_s)
        self.stop.set()

    def request_stop(self) -> None:
        self.stop.set()
        with contextlib.suppress(OSError):
            self.wake_w.send(b"x")

    def shutdown(self) -> HealthReport:
        """Stop threads, flush the tlog, close sockets; returns the loop health."""
        self.request_stop()
        for th in self.threads:
            th.join(timeout=5.0)
        if self.watchdog is not None:
            self.watchdog.close()
        self.gc_rec.remove()
        self.designs.shutdown()
        self.wall_s = time.perf_counter() - self.t_start
        self.cpu_s = (time.process_time() - self.cpu_start) / self.cpu_share
        self._flush_outq()
        if self.tlog is not None:
            self.tlog.close()
        for link in self.links:
            link.close()
        self.wake_r.close()
        self.wake_w.close()
        return self.report()

    def report(self) -> HealthReport:
        wall = self.wall_s or (time.perf_counter() - self.t_start)
        cpu = self.cpu_s or (time.process_time() - self.cpu_start) / self.cpu_share
        return self.health.report(wall, cpu, self.opts.speed)

    def stats(self) -> dict[str, Any]:
        out: dict[str, Any] = self.report().to_json()
        out["vehicle"] = dict(self.vehicle.stats)
        early = sum(ln.stats["rx_setpoint_not_for_us"] for ln in self.links)
        if early:                       # setpoints for other systems, dropped on receipt
            out["vehicle"]["not_for_us"] = out["vehicle"].get("not_for_us", 0) + early
        out["links"] = {ln.name: dict(ln.stats) for ln in self.links}
        if self.opts.signing_key is not None:
            out["signing"] = {ln.name: ln.signing_stats() for ln in self.links}
        out["inbox_dropped"] = self.dropped
        out["io_waits_for_tick"] = self.sched.io_waits
        if self.opts.log_path:
            out["tlog"] = (self.tlog.stats() if self.tlog is not None
                           else {"path": self.opts.log_path, "error": self.tlog_error})
        out["handler_errors"] = self.errors
        out["boot_s"] = self.boot_s
        out["realtime"] = {"control": self.rt_control, "io": self.rt_io,
                           "left": self.rt_left, "memory": self.memory}
        out["gc"] = self.gc_rec.to_json()
        h = self.health
        ends = (t + d for t, d in zip(h.miss_at, h.miss_late, strict=True))
        out["miss_windows"] = list(zip(h.miss_at, ends, h.miss_cpu, h.miss_on, h.miss_work,
                                       h.miss_blocked, h.miss_preempted, h.miss_probe_start,
                                       h.miss_probe_end, h.miss_faults, h.miss_waits_before,
                                       strict=True))
        out["cpu_probe"] = h.probe_summary()
        out["miss_phases_us"] = [dict(zip(MISS_PHASES, (round(x * 1e6) for x in p),
                                          strict=True)) if p else {} for p in h.miss_phases]
        if self.watchdog is not None:
            out["watchdog"] = self.watchdog.to_json()
        return out

    # ------------------------------------------------------------------ design
    def _design_initial(self) -> None:
        from bridge.control import make_cascade
        s = self.opts.setup
        cascade = make_cascade(s.controller, s.airframe, s.engine)
        self.inbox.append(lambda: self._attach(cascade))
        with contextlib.suppress(Exception):      # the design process, started now (not at
            self._design(s.controller, s.airframe)   # the first parameter change in flight)
        self._pool_threads_realtime()

    def _pool_threads_realtime(self) -> None:
        """The design pool's helper threads in this process take the GIL to pass calls and
        results: with --realtime they run real time like the loop (a normal-priority thread
        preempted while holding the GIL stalls the loop until it runs again)."""
        if not self.opts.realtime:
            return
        for th in threading.enumerate():
            helper = type(th).__name__ == "_ExecutorManagerThread" or \
                th.name == "QueueFeederThread"
            if helper and th.native_id is not None:
                set_fifo(RT_PRIORITY_IO, th.native_id)

    def _attach(self, cascade: Any) -> None:
        """Control thread: the vehicle gets its cascade; loop health is measured from here."""
        self.vehicle.attach_cascade(cascade)
        sys.setswitchinterval(switch_interval_s(self.sched.period_s))
        gc.collect()
        gc.freeze()            # start-up objects (numpy, scipy, control) leave the GC's scans
        gc.disable()           # from now on the I/O thread collects, between ticks (_gc_step)
        self.gc_rec.reset()
        if self.watchdog is not None:
            self.watchdog.reset()
        self.boot_s = time.perf_counter() - self.t_start
        self.reanchor = True       # the loop restarts its deadlines and its health record

    def _designer(self, cascade: Any, config: Any, done: Callable[[Exception | None], None]
                  ) -> None:
        """Redesign the gains for a parameter change in the design process (no GIL shared
        with the loop); the new gains are swapped in on the control thread, between ticks.

        The waiting thread keeps the control thread's real-time policy (threads inherit it):
        it only submits and unpickles, and a normal-priority thread that holds the GIL when
        the scheduler preempts it stalls the loop until it runs again (under load, tens of ms).
        The design itself ran in such a thread before: with a parameter change every 0.5 s in
        flight, p99 lateness 11 ms and 82 ms stalls (as a real-time thread it also took a CPU
        from the loop and tripped the kernel's real-time throttling).
        """
        def job() -> None:
            err: Exception | None = None
            gains = None
            try:
                gains = self._design(config, cascade.model)
            except Exception as exc:            # ConfigError or python-control failure
                err = exc

            def finish() -> None:
                if gains is not None:
                    cascade.gains = gains
                done(err)
            self.inbox.append(finish)
        threading.Thread(target=job, name="sitl-redesign", daemon=True).start()

    def _design(self, config: Any, model: Any) -> Any:
        """``flightcore.design.design`` in the design process (see ``DesignPool``)."""
        return self.designs.design(config, model)

    # ------------------------------------------------------------------ control thread
    def _realtime(self, priority: int) -> bool:
        """SCHED_FIFO for the calling thread when allowed (else the normal scheduler)."""
        return self.opts.realtime and not set_fifo(priority)

    def leave_realtime(self, lateness_s: float) -> None:
        """Control thread: the loop overran (``OverrunGuard``); give the CPU back."""
        self.rt_left = leave_realtime("flightcore sitl", lateness_s, self.io_tid)
        self.rt_control = self.rt_io = False

    def _control_loop(self) -> None:
        self.rt_control = self._realtime(RT_PRIORITY_CONTROL)
        if self.rt_control:
            self.memory = lock_memory() or "locked"
        v = self.vehicle
        period = self.sched.period_s = 1.0 / (v.config.attitude_hz * self.opts.speed)
        spin = self.opts.spin_us * 1e-6
        health = self.health
        wd = self.watchdog
        if wd is not None:
            wd.control_tid = threading.get_native_id()
        t0 = time.perf_counter()
        k = 0
        perf = time.perf_counter
        while not self.stop.is_set():
            deadline = t0 + k * period
            if wd is not None:
                wd.arm(deadline)
            slept = sleep_until(deadline, spin)
            wake = perf()
            if self.reanchor:      # steady state starts now (after design and GC freeze),
                self.reanchor = False      # its deadlines on the period's grid of the clock
                t0, k = next_on_grid(wake, period), 0
                self.restart_health(t0)
                continue
            lateness = wake - deadline
            if self.overrun.overran(slept, wake) and self.rt_control:
                self.leave_realtime(lateness)
            if wd is not None:
                wd.woke = deadline
                if lateness > wd.bound_s:
                    wd.woke_late(deadline, lateness)
            if lateness > STALL_S:
                # The process (or the whole machine: cgroup throttling, VM steal) was frozen.
                # Vehicle time pauses with it instead of jumping ahead, so a host freeze does
                # not look like a setpoint loss to the offboard failsafe. Counted, not hidden.
                health.stall(lateness)
                shift = math.ceil(lateness / period) * period   # (whole periods: on the grid)
                t0 += shift
                deadline += shift          # (the jitter record keeps the true lateness)
            batch = self.step(deadline, wake, lateness, period, True)
            k += batch
            if wd is not None:
                wd.tick_done(deadline)
            self.sched.ticked(t0 + k * period)

    def restart_health(self, now: float) -> None:
        """Control thread: the loop-health record starts again at ``now`` (steady state)."""
        self.health.reset()
        self.t_start = now
        self.cpu_start = time.process_time()

    def step(self, deadline: float, wake: float, lateness: float, period: float,
             may_batch: bool) -> int:
        """Control thread: one wake-up of this vehicle (``wake``, ``lateness`` after its
        ``deadline``): inbox, tick(s), outbox to the I/O thread, loop health. Returns the
        number of periods ticked (disarmed at rest with nothing to do and ``may_batch``: a
        position period of ticks at once, the plant is not stepped then, so idle costs little
        CPU)."""
        v = self.vehicle
        perf = time.perf_counter
        health = self.health
        cpu0 = time.thread_time()
        ru0 = thread_rusage()
        # voluntary switches since the last wake-up ended: the sleep is one; more means the
        # thread waited again after it (for the GIL as it woke, or a lock after the tick)
        waits = (ru0.ru_nvcsw - self.nvcsw_end) if ru0 is not None and self.nvcsw_end >= 0 \
            else -1
        probe = self.probe
        probe_a = probe() if probe is not None else 0.0
        self.clock_ref = (deadline, v.t)      # wall <-> vehicle time, for TIMESYNC
        self._drain_inbox(v, deadline)
        drained = perf()
        batch = 1
        if may_batch and v.at_rest() and not self.inbox and not any(self.setpoints) \
                and not v.outbox:
            batch = max(1, v.rates.position_every // v.rates.attitude_every)
        if batch > 1:
            self._guard(v.tick_rest, batch)
        else:
            self._guard(v.tick, perf)
        end = perf()
        ru1 = thread_rusage() if ru0 is not None else None
        self.nvcsw_end = ru1.ru_nvcsw if ru1 is not None else -1
        if v.sp_used and self.pending_latency is not None:
            health.setpoint_latency(wake - self.pending_latency,
                                    v.actuation_time - self.pending_latency)
            self.pending_latency = None
        if v.outbox:
            self.outq.extend(v.outbox)
            v.outbox.clear()
            with contextlib.suppress(OSError):
                self.wake_w.send(b"x")
        missed = end > deadline + batch * period
        phases = None
        # in the wake-up up to its end: blocked, preempted, faults; and the waits before it
        switches = (-1, -1, -1, waits)
        if ru0 is not None and ru1 is not None:
            switches = (ru1.ru_nvcsw - ru0.ru_nvcsw, ru1.ru_nivcsw - ru0.ru_nivcsw,
                        ru1.ru_minflt + ru1.ru_majflt - ru0.ru_minflt - ru0.ru_majflt, waits)
        if missed:      # where the wake-up's time went: inbox, the tick's parts, the rest
            ph = v.phase_s
            phases = (drained - wake, *ph, end - drained - sum(ph))
        health.tick(lateness, end - wake, missed, batch, deadline, time.thread_time() - cpu0,
                    phases, switches, (probe_a, probe()) if probe is not None else None)
        return batch

    def _drain_inbox(self, v: Vehicle, tick_wall: float) -> None:
        sps = [self.setpoints[0].popleft() for _ in range(len(self.setpoints[0]))]
        if self.setpoints[1]:
            sps += [self.setpoints[1].popleft() for _ in range(len(self.setpoints[1]))]
            sps.sort(key=lambda item: item[2])          # both links, in order of arrival
        for msg, link, arrival in sps:
            self._guard(v.handle, msg, link, (tick_wall - arrival) * self.opts.speed)
            # latest setpoint wins: time the one the position step actually uses (timing the
            # first unused arrival made setpoints streamed before OFFBOARD count as ~0.5 s)
            self.pending_latency = arrival
        inbox = self.inbox
        while inbox:
            item = inbox.popleft()
            if callable(item):
                self._guard(item)
            else:
                self._guard(v.handle, item[0], item[1])

    def _guard(self, fn: Callable[..., None], *args: Any) -> None:
        """Run a handler; a bug in one must not stop the loop (counted, first one printed)."""
        try:
            fn(*args)
        except Exception:                         # the loop must survive a handler bug
            self.errors += 1
            if self.errors == 1:
                import traceback
                traceback.print_exc(file=sys.stderr)

    # ------------------------------------------------------------------ I/O thread
    def _io_loop(self) -> None:
        self.io_tid = threading.get_native_id()
        self.rt_io = self._realtime(RT_PRIORITY_IO)
        links = self.links
        socks: list[Any] = [*links, self.wake_r]
        while not self.stop.is_set():
            try:
                readable, _, _ = select.select(socks, [], [], self.io_timeout())
            except (OSError, ValueError):
                break
            for r in readable:
                if r is self.wake_r:
                    self.drain_wake()
                    continue
                self._receive(r, links.index(r))
            self.io_service()
            self._gc_step()

    def io_timeout(self) -> float:
        """How long the I/O thread may wait for a datagram before a stream is due [s]."""
        nxt = min(ln.streams.next_due() for ln in self.links)
        return min(0.05, max(0.0, (nxt - self.sim_time(time.perf_counter())) / self.opts.speed))

    def drain_wake(self) -> None:
        try:
            while self.wake_r.recv(4096):
                pass
        except (BlockingIOError, OSError):
            pass

    def io_service(self) -> None:
        """I/O thread: the outbox, then every stream that is due, then the tlog flush.

        Streams run on the vehicle clock mapped from wall time (not on snapshot times, which
        advance in steps: idle ticks come in batches) and send the latest snapshot."""
        self.between_ticks()
        self._flush_outq()
        snap = self.vehicle.snapshot
        now_sim = self.sim_time(time.perf_counter())
        for link in self.links:
            for mid in link.streams.due(now_sim):
                if mid == mav.MAVLINK_MSG_ID_HOME_POSITION and not snap.ready:
                    continue                     # no home before initialisation
                self.between_ticks()
                try:
                    self._send(link, BUILDERS[mid](snap))
                except (ValueError, OverflowError, TypeError, struct.error):
                    self.errors += 1              # a value a field cannot carry
        if self.tlog is not None:
            self.tlog.maybe_flush()

    def between_ticks(self) -> None:
        """Other work (I/O, MQTT) runs between control ticks (``TickSchedule.between_ticks``).
        Each unit of I/O work between two calls is bounded (one datagram read and parsed,
        one stream message, the outbox)."""
        self.sched.between_ticks(self.stop)

    def _gc_step(self) -> None:
        """The cyclic collector, run here between ticks instead of wherever an allocation
        crosses a threshold (which could be inside a control tick); CPython's thresholds."""
        if gc.isenabled():
            return                               # still starting up: automatic collection
        young, gen1, gen2 = gc.get_count()
        if young < GC_YOUNG:
            return
        self.between_ticks()
        gen = (2 if gen2 >= GC_OLDER else 1) if gen1 >= GC_OLDER else 0
        gc.collect(gen)

    def _receive(self, link: Link, index: int) -> None:
        try:
            msgs = link.recv(before_each=self.between_ticks)
        except OSError:
            link.stats["rx_error"] += 1
            return
        now = time.perf_counter()
        for msg in msgs:
            if self.tlog is not None and msg.get_type() != "BAD_DATA":
                self.tlog.write(bytes(msg.get_msgbuf()))
            arrival = getattr(msg, "fc_arrival", now)     # kernel receive stamp (link.py)
            if msg.get_type() == "TIMESYNC" and msg.tc1 == 0:
                self._timesync(link, msg, arrival)
                continue
            if msg.get_type() in SETPOINT_TYPES:
                if msg.target_system not in (0, self.opts.setup.sysid):
                    link.stats["rx_setpoint_not_for_us"] += 1     # not worth a control tick
                    continue
                queue = self.setpoints[index]
                if len(queue) >= SETPOINT_BURST_MAX:    # per link: a flood on one link does
                    queue.popleft()                     # not displace the other's setpoints
                    self.dropped += 1
                queue.append((msg, index, arrival))
                continue
            if len(self.inbox) >= INBOX_MAX:
                self.dropped += 1
                continue
            self.inbox.append((msg, index))

    def sim_time(self, wall: float) -> float:
        """Vehicle time [s] at perf_counter ``wall`` (from the last tick's deadline)."""
        ref_wall, ref_sim = self.clock_ref
        return ref_sim + (wall - ref_wall) * self.opts.speed

    def _timesync(self, link: Link, msg: Any, arrival: float) -> None:
        """TIMESYNC answered here, at once, with the vehicle clock at arrival [ns]."""
        tc1 = int(self.sim_time(arrival) * 1e9)
        self._send(link, mav.MAVLink_timesync_message(tc1, msg.ts1))

    def _flush_outq(self) -> None:
        q = self.outq
        while q:
            item = q.popleft()
            if isinstance(item, StreamAction):
                self._stream_action(item)
                continue
            targets = self.links if item.link is None else [self.links[item.link]]
            for link in targets:
                try:
                    self._send(link, item.msg)
                except (ValueError, OverflowError, TypeError, struct.error):
                    self.errors += 1              # a value a field cannot carry: not fatal

    def _stream_action(self, act: StreamAction) -> None:
        link = self.links[act.link]
        if act.query:
            self._send(link, link.streams.interval_msg(act.msgid))
        elif act.interval_us is None:
            self._send(link, BUILDERS[act.msgid](self.vehicle.snapshot))
        else:
            link.streams.set_interval(act.msgid, act.interval_us)

    def _send(self, link: Link, msg: Any) -> None:
        buf = link.send(msg)
        if self.tlog is not None:
            self.tlog.write(buf)
        for tap in self.on_send:
            try:
                tap(msg, link)
            except Exception:                     # a tap's bug must not stop the I/O loop
                self.errors += 1


def switch_interval_s(period_s: float) -> float:
    """The GIL switch interval for a control period [s] (``SWITCH_INTERVAL_PERIODS``)."""
    if not period_s > 0 or math.isinf(period_s):
        return SWITCH_INTERVAL_MAX_S
    return min(SWITCH_INTERVAL_MAX_S, SWITCH_INTERVAL_PERIODS * period_s)


def thread_rusage() -> Any:
    """The calling thread's ``getrusage`` (context switches, page faults), None where there
    is none."""
    who = getattr(resource, "RUSAGE_THREAD", None) if resource is not None else None
    return resource.getrusage(who) if who is not None else None


# the signals ``flightcore sitl`` handles (stop, stop, restart the loop-health record)
HANDLED_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1)


@contextlib.contextmanager
def signals_to_main_thread() -> Iterator[None]:
    """Threads started inside this block never take ``HANDLED_SIGNALS``: the calling (main)
    thread blocks them while the block starts its threads (a new thread inherits its
    creator's mask, and those threads' own threads theirs) and unblocks them afterwards, so
    the kernel hands a SIGINT sent to the process to the main thread, the only one that runs
    Python's handlers. The main thread waits without periodic wake-ups (``Runner.wait``); a
    signal the kernel gave another thread only tripped the handler's flag and left it asleep:
    right after start-up, beside a loaded suite, 7 of 60 vehicles did not stop on SIGINT.
    A signal sent while they are blocked waits and is handled as the block ends."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, HANDLED_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def sleep_until(deadline: float, spin_s: float = 0.0) -> bool:
    """Sleep until perf_counter ``deadline``, busy-waiting its last ``spin_s`` seconds.
    Returns whether it waited at all (False: the deadline had passed)."""
    perf = time.perf_counter
    now = perf()
    if now >= deadline:
        return False
    if deadline - now > spin_s:
        time.sleep(deadline - now - spin_s)
    while perf() < deadline:
        pass
    return True


def leave_realtime(who: str, lateness_s: float, io_tid: int | None) -> str:
    """Control thread, rule 2 of ``bridge.realtime``: the loop has overrun its period for
    ``RT_OVERRUN_S``; it and the I/O thread ``io_tid`` run at the normal policy from now on,
    so the machine (and the vehicle's own clients) are not starved. Returns the reason."""
    set_normal()
    if io_tid is not None:
        set_normal(io_tid)
    reason = (f"the control loop had not slept for {RT_OVERRUN_S:g} s ({lateness_s * 1e3:.1f} "
              "ms behind): it cannot keep its period, normal priority from now on")
    print(f"{who}: leaving SCHED_FIFO: {reason}", file=sys.stderr, flush=True)
    return reason


def _fmt(addr: Addr) -> str:
    return f"{addr[0]}:{addr[1]}"


def parse_addr(text: str) -> Addr:
    """``HOST:PORT`` to an address tuple (ValueError if malformed)."""
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    p = int(port)
    if not 0 < p < 65536:
        raise ValueError(f"port out of range in {text!r}")
    return (host, p)


def cpu_count() -> int:
    return os.cpu_count() or 1


def default_home() -> Geo:
    from bridge.vehicle import ZURICH
    return ZURICH


def is_finite_home(home: Geo) -> bool:
    return all(math.isfinite(x) for x in home)
