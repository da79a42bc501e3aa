"""``flightcore fly TRAJ --fleet N``: the same trajectory on N vehicles at once.

Vehicle k (0..N-1) is flown by its own ``flightcore fly`` process (the commander of
``tools.fly``, unchanged: arming, health checks, OFFBOARD streaming, landing, Ctrl-C and
link-loss recovery) on the ``--connect`` port + k, i.e. on ``flightcore sitl --count N``'s
``--instance k`` ports, targeting sysid ``--sysid + k`` when given. Each vehicle flies the
trajectory relative to its own takeoff point, so the formation is the homes' layout (k x
``--spacing`` m east for ``sitl --count``). Ctrl-C (or SIGTERM) reaches every commander, and
each holds and lands its vehicle. The result is one row per vehicle: ok, RMSE and max error.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flightcore.errors import ConfigError

MAX_FLEET = 100
STOP_WAIT_S = 90.0         # a commander interrupted mid-flight still lands: give it time
PASS_VALUES = ("rate", "duration", "speed_scale", "ramp", "yaw", "takeoff_alt",
               "descent_speed", "timeout", "health_timeout", "link_loss", "link_wait",
               "source_sysid", "compid")


@dataclass(frozen=True, slots=True)
class Sortie:
    """One vehicle's flight: which link, which sysid, its command line."""

    index: int
    url: str
    sysid: int | None
    offset_east_m: float
    argv: tuple[str, ...]


def fleet_argv(args: argparse.Namespace, endpoint: Any, k: int) -> Sortie:
    """The ``fly`` command line of vehicle ``k``."""
    if endpoint.port == 0:
        raise ConfigError("--fleet needs a UDP or TCP --connect URL (ports are offset by k)")
    port = endpoint.port + k
    if not port < 65536:
        raise ConfigError(f"--fleet {args.fleet}: port {port} out of range")
    url = f"{endpoint.transport.value}:{endpoint.host}:{port}"
    sysid = None if args.sysid is None else args.sysid + k
    if sysid is not None and sysid > 255:
        raise ConfigError(f"--fleet {args.fleet}: sysid {sysid} out of range")
    argv = ["fly", args.trajectory, "--connect", url, "--json", "--no-progress"]
    if sysid is not None:
        argv += ["--sysid", str(sysid)]
    for name in PASS_VALUES:
        value = getattr(args, name)
        if value is not None:
            argv += [f"--{name.replace('_', '-')}", str(value)]
    if args.mission:
        argv.append("--mission")
    if args.no_log:
        argv.append("--no-log")
    else:
        base = Path(args.log) if args.log else (
            Path("out") / "flights" / time.strftime("fleet_%Y%m%d_%H%M%S.tlog"))
        argv += ["--log", str(base.with_name(f"{base.stem}_{k}{base.suffix or '.tlog'}"))]
    return Sortie(k, url, sysid, k * args.spacing, tuple(argv))


class FleetFlight:
    """Runs every ``Sortie`` as a ``flightcore fly`` process; ``run()`` returns the rows."""

    def __init__(self, sorties: list[Sortie], err: Any = sys.stderr) -> None:
        self.sorties = sorties
        self.err = err
        self.procs: list[subprocess.Popen[str]] = []
        self._lock = threading.Lock()

    def _say(self, line: str) -> None:
        with self._lock, contextlib.suppress(BrokenPipeError, ValueError):
            self.err.write(line + "\n")
            self.err.flush()

    def _forward(self, k: int, proc: subprocess.Popen[str]) -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            self._say(f"[vehicle {k}] {line.rstrip()}")

    def run(self) -> list[dict[str, Any]]:
        threads = []
        for s in self.sorties:
            proc = subprocess.Popen([sys.executable, "-m", "tools.cli", *s.argv],
                                    stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True, start_new_session=True)
            self.procs.append(proc)
            th = threading.Thread(target=self._forward, args=(s.index, proc), daemon=True)
            th.start()
            threads.append(th)
        outputs: list[str] = [""] * len(self.procs)

        def collect(i: int) -> None:
            assert self.procs[i].stdout is not None
            outputs[i] = self.procs[i].stdout.read()
        readers = [threading.Thread(target=collect, args=(i,), daemon=True)
                   for i in range(len(self.procs))]
        for r in readers:
            r.start()
        try:
            for p in self.procs:
                p.wait()
        except KeyboardInterrupt:
            self._say("fly: interrupted: every vehicle holds and lands")
            self.interrupt()
        for r in readers:
            r.join(5.0)
        for th in threads:
            th.join(2.0)
        return [self._row(s, p, out) for s, p, out in zip(self.sorties, self.procs, outputs,
                                                          strict=True)]

    def interrupt(self) -> None:
        """SIGINT to every commander (each lands its vehicle), bounded wait, then kill."""
        for p in self.procs:
            with contextlib.suppress(ProcessLookupError):
                p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + STOP_WAIT_S
        for p in self.procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except (subprocess.TimeoutExpired, KeyboardInterrupt):
                p.kill()
                p.wait(5.0)

    @staticmethod
    def _row(s: Sortie, proc: subprocess.Popen[str], out: str) -> dict[str, Any]:
        row: dict[str, Any] = {"vehicle": s.index, "connect": s.url, "sysid": s.sysid,
                               "offset_east_m": s.offset_east_m, "exit": proc.returncode}
        try:
            result = json.loads(out)
        except ValueError:
            result = {"ok": False, "reason": f"no result (exit {proc.returncode})"}
        row.update(result)
        return row


def _num(row: dict[str, Any], key: str) -> str:
    v = row.get(key)
    return f"{v:.3f}" if isinstance(v, int | float) else "-"


def render_rows(rows: list[dict[str, Any]]) -> str:
    """The per-vehicle table."""
    ok = all(r.get("ok") for r in rows)
    lines = [f"fleet flight {'OK' if ok else 'FAILED'}: {len(rows)} vehicles",
             "  vehicle  sysid  east_m  ok     RMSE_m   max_m  samples  reason"]
    for r in rows:
        lines.append(f"  {r['vehicle']:>7}  {r['sysid'] or '-':>5}  {r['offset_east_m']:6.1f}  "
                     f"{'yes' if r.get('ok') else 'NO':<5}  {_num(r, 'rmse_m'):>7}  "
                     f"{_num(r, 'max_error_m'):>6}  {r.get('error_samples', 0):>7}  "
                     f"{r.get('reason', '')}")
    return "\n".join(lines)


def fly_fleet(args: argparse.Namespace, endpoint: Any) -> int:
    """``flightcore fly TRAJ --fleet N``: exit 0 when every vehicle flew and landed."""
    if not 1 <= args.fleet <= MAX_FLEET:
        raise ConfigError(f"--fleet must be 1..{MAX_FLEET}, got {args.fleet}")
    sorties = [fleet_argv(args, endpoint, k) for k in range(args.fleet)]
    rows = FleetFlight(sorties).run()
    if args.json:
        print(json.dumps({"ok": all(r.get("ok") for r in rows), "vehicles": rows}, indent=2))
    else:
        print(render_rows(rows))
    if all(r.get("ok") for r in rows):
        return 0
    return 130 if any(str(r.get("reason", "")).startswith("interrupted") for r in rows) else 1
