"""``flightcore sitl --count N``: N vehicles in P supervised processes (P = CPUs by default).

Each process is a fleet host (``bridge.fleet_host``): one control loop stepping its K vehicles
and one I/O thread serving their links, so the machine runs about one real-time loop per core
however many vehicles there are (one process per vehicle, 20 loops at 500 Hz on 2 cores, held
the CPU but not the timing). ``--processes N`` gives the old layout, one vehicle per process.
A failsafe or a crash of one vehicle (plant reset, handler bug) stays in that vehicle; a
process that dies takes its K vehicles with it and the others keep flying. The supervisor
starts the processes, forwards their output (ready lines as they are, the rest prefixed with
the sysids), reports a process that exits on its own (and restarts it with ``--restart K``),
and on Ctrl-C/SIGTERM stops all of them and prints each vehicle's loop health from their
``--stats-json``.

Vehicle k (0..N-1) gets what ``--instance k`` would give it, or the explicitly given sysid and
ports plus k; its home is ``k * spacing`` metres east of ``--home``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from flightcore.errors import FlightcoreError

MAX_COUNT = 100
STOP_WAIT_S = 15.0           # per child, after SIGINT, before SIGKILL
TAIL_LINES = 20
PR_SET_PDEATHSIG = 1
SUPERVISOR_ENV = "FLIGHTCORE_SUPERVISOR_PID"
PASS_VALUES = ("bind", "speed", "controller", "attitude_hz", "position_hz", "spin_us",
               "scenario", "signing_key", "mqtt", "mqtt_rate", "mqtt_queue", "duration",
               "watchdog_ms")
PASS_FLAGS = ("realtime", "commands")


@dataclass(frozen=True, slots=True)
class VehiclePlan:
    """The command line of vehicle ``index``."""

    index: int
    sysid: int
    argv: tuple[str, ...]
    stats_path: Path


def _offset_remote(text: str | None, k: int) -> str | None:
    if text is None:
        return None
    host, _, port = text.rpartition(":")
    try:
        return f"{host}:{int(port) + k}"
    except ValueError:
        raise FlightcoreError(f"expected HOST:PORT, got {text!r}") from None


def vehicle_argv(args: argparse.Namespace, k: int, stats_path: Path) -> tuple[int, list[str]]:
    """(sysid, ``sitl`` arguments) of vehicle ``k`` of the group described by ``args``."""
    from bridge.geo import Geo, to_geo
    from tools.sitl_setup import API_BIND, API_REMOTE, GCS_BIND, GCS_REMOTE

    n = args.instance + k
    sysid = (1 + n) if args.sysid is None else args.sysid + k
    gcs_port = (GCS_BIND + n) if args.gcs_port is None else args.gcs_port + k
    api_port = (API_BIND + n) if args.api_port is None else args.api_port + k
    gcs_remote = _offset_remote(args.gcs_remote, k) or f"127.0.0.1:{GCS_REMOTE + n}"
    api_remote = _offset_remote(args.api_remote, k) or f"127.0.0.1:{API_REMOTE + n}"
    home = to_geo(Geo(*args.home), (0.0, k * args.spacing, 0.0))
    out = ["sitl", "--instance", str(n), "--sysid", str(sysid), "--gcs-port", str(gcs_port),
           "--gcs-remote", gcs_remote, "--api-port", str(api_port), "--api-remote", api_remote,
           "--home", f"{home.lat_deg:.9f}", f"{home.lon_deg:.9f}", f"{home.alt_m:.3f}",
           "--stats-json", str(stats_path)]
    for name in PASS_VALUES:
        value = getattr(args, name)
        if value is not None:
            out += [f"--{name.replace('_', '-')}", str(value)]
    out += [f"--{name}" for name in PASS_FLAGS if getattr(args, name)]
    if args.log:
        p = Path(args.log)
        out += ["--log", str(p.with_name(f"{p.stem}_{sysid}{p.suffix or '.tlog'}"))]
    return sysid, out


def plan_group(args: argparse.Namespace, workdir: Path) -> list[VehiclePlan]:
    """Every vehicle's command line; FlightcoreError on bad values (checked like one vehicle)."""
    from tools.sitl_setup import build_mqtt, build_options

    count = args.count
    if not 1 <= count <= MAX_COUNT:
        raise FlightcoreError(f"--count must be in 1..{MAX_COUNT}, got {count}")
    if not (math.isfinite(args.spacing) and 0.0 <= args.spacing <= 1000.0):
        raise FlightcoreError(f"--spacing must be in 0..1000 m, got {args.spacing}")
    if args.restart < 0:
        raise FlightcoreError("--restart must be >= 0")
    from tools.cli import build_parser
    parser = build_parser()
    plans = []
    for k in range(count):
        stats = workdir / f"vehicle_{k}.json"
        sysid, argv = vehicle_argv(args, k, stats)
        child = parser.parse_args(argv)
        build_options(child)                        # bad ports/sysids fail here, not later
        build_mqtt(child, sysid)
        plans.append(VehiclePlan(k, sysid, tuple(argv), stats))
    sysids = [p.sysid for p in plans]
    if len(set(sysids)) != len(sysids):
        raise FlightcoreError("two vehicles would share a sysid")
    return plans


def die_with_supervisor() -> None:
    """In a vehicle started by the group (Linux): SIGTERM when the supervisor dies, so no
    vehicle is orphaned. Called early by ``flightcore sitl``; a no-op outside a group."""
    parent = os.environ.get(SUPERVISOR_ENV)
    if not parent:
        return
    with contextlib.suppress(Exception):
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if str(os.getppid()) != parent:      # it died before the line above took effect
        os.kill(os.getpid(), signal.SIGTERM)


@dataclass(frozen=True, slots=True)
class HostPlan:
    """The command line of one process and the vehicles it runs."""

    index: int
    vehicles: tuple[VehiclePlan, ...]
    argv: tuple[str, ...]
    stats_path: Path

    @property
    def sysid(self) -> str:
        """The sysids it runs, for messages ("3" or "3,4,5")."""
        return ",".join(str(v.sysid) for v in self.vehicles)


def host_argv(args: argparse.Namespace, start: int, count: int, stats_path: Path
              ) -> list[str]:
    """``sitl`` arguments of the process running vehicles ``start .. start+count-1`` of the
    group: the group's own options (each vehicle's are derived from them as ``vehicle_argv``
    derives them) and ``--members START:COUNT``."""
    out = ["sitl", "--members", f"{start}:{count}", "--instance", str(args.instance),
           "--home", *(f"{x!r}" for x in args.home), "--spacing", repr(args.spacing),
           "--stats-json", str(stats_path)]
    for name in ("sysid", "gcs_port", "api_port", "gcs_remote", "api_remote", "log",
                 *PASS_VALUES):
        value = getattr(args, name)
        if value is not None:
            out += [f"--{name.replace('_', '-')}", str(value)]
    out += [f"--{name}" for name in PASS_FLAGS if getattr(args, name)]
    return out


def plan_hosts(args: argparse.Namespace, plans: list[VehiclePlan], workdir: Path
               ) -> list[HostPlan]:
    """The vehicles split into ``--processes`` consecutive blocks (sizes differ by at most
    one; default: one process per CPU, at most one per vehicle)."""
    procs = args.processes if args.processes is not None else (os.cpu_count() or 1)
    if procs < 1:
        raise FlightcoreError(f"--processes must be >= 1, got {procs}")
    procs = min(procs, len(plans))
    hosts = []
    start = 0
    for p in range(procs):
        n = len(plans) // procs + (p < len(plans) % procs)
        stats = workdir / f"host_{p}.json"
        hosts.append(HostPlan(p, tuple(plans[start:start + n]),
                              tuple(host_argv(args, start, n, stats)), stats))
        start += n
    return hosts


@dataclass
class Member:
    """One supervised process (its vehicles)."""

    plan: HostPlan
    proc: subprocess.Popen[str] | None = None
    ready_count: int = 0
    restarts: int = 0
    exits: list[int] = field(default_factory=list)
    tail: deque[str] = field(default_factory=lambda: deque(maxlen=TAIL_LINES))
    reader: threading.Thread | None = None


class SitlGroup:
    """Starts, watches and stops the vehicles of ``plans``.

    Parameters
    ----------
    plans : list of HostPlan
        One per process.
    restart : int
        Restarts allowed per vehicle that exits on its own.
    out : text stream
        Where forwarded output and reports go.
    """

    def __init__(self, plans: list[HostPlan], restart: int = 0,
                 out: TextIO = sys.stdout) -> None:
        self.members = [Member(p) for p in plans]
        self.restart = restart
        self.out = out
        self.stop = threading.Event()
        self._print_lock = threading.Lock()
        self.announced = False

    def say(self, line: str) -> None:
        with self._print_lock, contextlib.suppress(BrokenPipeError, ValueError):
            self.out.write(line + "\n")
            self.out.flush()

    def _spawn(self, m: Member) -> None:
        cmd = [sys.executable, "-m", "tools.cli", *m.plan.argv]
        with contextlib.suppress(FileNotFoundError):
            m.plan.stats_path.unlink()
        m.ready_count = 0
        env = {**os.environ, SUPERVISOR_ENV: str(os.getpid())}
        m.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True, bufsize=1,
                                  start_new_session=True, env=env)
        m.reader = threading.Thread(target=self._forward, args=(m, m.proc),
                                    name=f"fleet-out-{m.plan.sysid}", daemon=True)
        m.reader.start()

    def _forward(self, m: Member, proc: subprocess.Popen[str]) -> None:
        assert proc.stdout is not None
        for raw in proc.stdout:
            line = raw.rstrip("\n")
            m.tail.append(line)
            if line.startswith("flightcore sitl: ready "):
                m.ready_count += 1
                self.say(line)
            else:
                self.say(f"[sysid {m.plan.sysid}] {line}")

    def start(self) -> None:
        for m in self.members:
            self._spawn(m)

    def watch(self, duration_s: float | None) -> None:
        """Until stopped (or ``duration_s``): report exits, restart if allowed."""
        end = math.inf if duration_s is None else time.monotonic() + duration_s
        while not self.stop.is_set() and time.monotonic() < end:
            if not self.announced and all(m.ready_count >= len(m.plan.vehicles)
                                          for m in self.members):
                self.announced = True
                ids = ",".join(m.plan.sysid for m in self.members)
                count = sum(len(m.plan.vehicles) for m in self.members)
                self.say(f"flightcore sitl: fleet ready count={count} sysids={ids} "
                         f"processes={len(self.members)}")
            for m in self.members:
                self._check(m, duration_s is not None)
            if duration_s is not None and all(m.proc is None for m in self.members):
                return
            self.stop.wait(0.2)

    def _check(self, m: Member, timed: bool) -> None:
        if m.proc is None:
            return
        code = m.proc.poll()
        if code is None:
            return
        if m.reader is not None:
            m.reader.join(2.0)
        m.exits.append(code)
        m.proc = None
        if timed and code == 0:             # --duration ran out: a normal end
            return
        self.say(f"flightcore sitl: vehicle sysid {m.plan.sysid} exited on its own with code "
                 f"{code} (process {m.plan.index}); the others keep running")
        for line in list(m.tail)[-5:]:
            self.say(f"  [sysid {m.plan.sysid}] {line}")
        if m.restarts < self.restart:
            m.restarts += 1
            self.say(f"flightcore sitl: restarting sysid {m.plan.sysid} "
                     f"({m.restarts}/{self.restart})")
            self._spawn(m)

    def signal_all(self, sig: int) -> None:
        """Send ``sig`` to every running vehicle (SIGUSR1: restart their loop-health record,
        e.g. once all have booted)."""
        for m in self.members:
            if m.proc is not None:
                with contextlib.suppress(ProcessLookupError):
                    m.proc.send_signal(sig)

    def shutdown(self) -> list[dict[str, Any]]:
        """SIGINT to every running process, bounded waits, then every vehicle's record."""
        self._stop_all()
        return [r for m in self.members for r in self.records(m)]

    def _stop_all(self) -> None:
        live = [m for m in self.members if m.proc is not None]
        for m in live:
            with contextlib.suppress(ProcessLookupError):
                assert m.proc is not None
                m.proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + STOP_WAIT_S
        for m in live:
            assert m.proc is not None
            try:
                m.proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                m.proc.kill()
                m.proc.wait(5.0)
                self.say(f"flightcore sitl: sysid {m.plan.sysid} did not stop, killed")
            m.exits.append(m.proc.returncode)
            if m.reader is not None:
                m.reader.join(2.0)
            m.proc = None

    @staticmethod
    def records(m: Member) -> list[dict[str, Any]]:
        """One record per vehicle of process ``m`` (stats None if it wrote none)."""
        by_sysid: dict[int, Any] = {}
        with contextlib.suppress(OSError, ValueError, TypeError, KeyError):
            doc = json.loads(m.plan.stats_path.read_text())
            by_sysid = {int(v["sysid"]): v for v in doc["vehicles"]}
        return [{"sysid": v.sysid, "index": v.index, "process": m.plan.index,
                 "exits": m.exits, "restarts": m.restarts, "stats": by_sysid.get(v.sysid)}
                for v in m.plan.vehicles]


def health_table(records: list[dict[str, Any]]) -> list[str]:
    """One line per vehicle: loop rate, misses, jitter, CPU, MQTT counters."""
    lines = ["sysid  loop_hz  ticks    misses  freezes  jit_p99_us  jit_max_us  cpu_%  "
             "mqtt_pub  mqtt_drop  exit"]
    for r in records:
        s = r["stats"]
        exits = ",".join(str(c) for c in r["exits"]) or "-"
        if s is None:
            lines.append(f"{r['sysid']:>5}  (no loop health: the process died before writing "
                         f"it)  exit {exits}")
            continue
        mq = s.get("mqtt") or {}
        lines.append(f"{r['sysid']:>5}  {s['rate_hz']:7.1f}  {s['ticks']:>7}  "
                     f"{s['deadline_misses']:>6}  {s['stalls']:>7}  {s['jitter_p99_us']:>10.0f}"
                     f"  {s['jitter_max_us']:>10.0f}  {s['cpu_percent']:5.1f}  "
                     f"{mq.get('published', '-'):>8}  {mq.get('queue_dropped', '-'):>9}  "
                     f"{exits}")
    return lines


def run_group(args: argparse.Namespace) -> int:
    """The ``--count`` form of ``flightcore sitl``."""
    keep = args.stats_json
    with tempfile.TemporaryDirectory(prefix="flightcore-fleet-") as tmp:
        plans = plan_hosts(args, plan_group(args, Path(tmp)), Path(tmp))
        group = SitlGroup(plans, restart=args.restart)

        def on_signal(signum: int, frame: Any) -> None:
            group.stop.set()

        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        old[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, lambda *_: group.signal_all(
            signal.SIGUSR1))
        try:
            group.start()
            group.watch(args.duration)
        finally:
            records = group.shutdown()
            for s, h in old.items():
                signal.signal(s, h)
        group.say("flightcore sitl: fleet loop health")
        for line in health_table(records):
            group.say(f"flightcore sitl: {line}")
        if keep:
            try:
                Path(keep).write_text(json.dumps({"vehicles": records}, indent=2,
                                                 default=str))
            except OSError as exc:
                print(f"flightcore sitl: cannot write {keep}: {exc}", file=sys.stderr)
                return 1
    failed = [r for r in records if any(c not in (0, -signal.SIGINT) for c in r["exits"])]
    return 1 if failed else 0

