"""``flightcore demo``: start the SITL vehicle, fly the paper helix through ``fly`` over UDP
loopback, stop the vehicle, run the log report on the recorded tlog.

Needs nothing beyond loopback UDP: the vehicle is ``python -m tools.cli sitl`` with four free
ports on 127.0.0.1; the commander listens on the vehicle's API remote port.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from flightcore.errors import FlightcoreError
from tools.fly.commander import Commander, FlightResult, FlyOptions
from tools.fly.plan import TrajectorySpec, YawMode, resolve
from tools.fly.report import render_text
from tools.fly.urls import parse_url

READY_RE = re.compile(r"flightcore sitl: ready")
LOCALHOST = "127.0.0.1"


def _free_ports(n: int) -> list[int]:
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((LOCALHOST, 0))
            socks.append(s)
        return [int(s.getsockname()[1]) for s in socks]
    finally:
        for s in socks:
            s.close()


class VehicleProcess:
    """``flightcore sitl`` as a child process with its output collected."""

    def __init__(self, args: list[str]) -> None:
        self.cmd = [sys.executable, "-m", "tools.cli", "sitl", *args]
        self.lines: list[str] = []
        self.ready = threading.Event()
        self.proc: subprocess.Popen[str] | None = None

    def start(self, timeout_s: float = 30.0) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        repo = Path(__file__).resolve().parents[2]
        self.proc = subprocess.Popen(self.cmd, cwd=repo, env=env, text=True,
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, bufsize=1,
                                     start_new_session=True)   # Ctrl-C goes to us only:
        # the commander lands the vehicle first, then we stop it
        threading.Thread(target=self._drain, daemon=True).start()
        end = time.monotonic() + timeout_s
        while not self.ready.wait(0.05):
            if self.proc.poll() is not None or time.monotonic() > end:
                self.stop()
                tail = "".join(self.lines[-15:])
                raise FlightcoreError(f"the SITL vehicle did not start:\n{tail}")

    def _drain(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)
            if READY_RE.search(line):
                self.ready.set()

    def stop(self, timeout_s: float = 15.0) -> int:
        if self.proc is None:
            return 0
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        return int(self.proc.returncode or 0)


def _log_report(tlog: Path, out_dir: Path) -> list[str]:
    """Run the log report on ``tlog``; returns the lines to print."""
    from tools.logs.reader import read_tlog

    log = read_tlog(tlog)
    try:
        from tools.logs.report import write_report
    except ModuleNotFoundError:
        from tools.logs.summary import render_text as summary_text
        from tools.logs.summary import summarize
        return ["(tools.logs.report not available; log summary instead)",
                summary_text(summarize(log))]
    result: Any = write_report(log, out_dir)
    return [f"report: {result.html}", *result.text_lines()]


def run_demo(duration_s: float = 20.0, out_dir: Path = Path("out/demo"),
             speed_scale: float = 1.0, progress: bool | None = None) -> int:
    """The whole demo; returns the exit code (0 when the flight was OK)."""
    t_start = time.monotonic()
    out_dir.mkdir(parents=True, exist_ok=True)
    shape = resolve(TrajectorySpec("paper-helix", duration_s=duration_s, speed_scale=speed_scale,
                                   ramp_s=2.0))
    print(f"demo: paper helix (x = 5t, y = 5 cos t, climb 1 m/s) shortened to {duration_s:g} s "
          f"of the paper's 50 s, flown over MAVLink/UDP loopback at 50 Hz", flush=True)
    gcs, gcs_remote, api, api_remote = _free_ports(4)
    vehicle = VehicleProcess(["--gcs-port", str(gcs), "--gcs-remote", f"{LOCALHOST}:{gcs_remote}",
                              "--api-port", str(api), "--api-remote", f"{LOCALHOST}:{api_remote}",
                              "--stats-json", str(out_dir / "vehicle_stats.json")])
    tlog = out_dir / "demo.tlog"
    opts = FlyOptions(parse_url(f"udpin:{LOCALHOST}:{api_remote}"), tlog=tlog,
                      heartbeat_timeout_s=20.0, progress=progress, descent_speed_m_s=1.5,
                      descend_to_m=1.0)
    result: FlightResult | None = None
    try:
        vehicle.start()
        print(f"demo: vehicle up in {time.monotonic() - t_start:.1f} s "
              f"(API link 127.0.0.1:{api} -> 127.0.0.1:{api_remote})", flush=True)
        result = Commander(shape, YawMode.HOLD, opts).run()
    finally:
        code = vehicle.stop()
        if code not in (0, 130, -2):
            print(f"demo: vehicle exited with code {code}", flush=True)
    health = [ln.rstrip() for ln in vehicle.lines if not READY_RE.search(ln)]
    if health:
        print("vehicle:", *health[-8:], sep="\n  ")
    print(render_text(result), flush=True)
    if tlog.is_file():
        t_rep = time.monotonic()
        with contextlib.suppress(FlightcoreError):
            for line in _log_report(tlog, out_dir / "report"):
                print(line)
        print(f"demo: log report in {time.monotonic() - t_rep:.1f} s")
    print(f"demo: done in {time.monotonic() - t_start:.1f} s; outputs in {out_dir}/")
    if result.ok:
        return 0
    return 130 if result.reason.startswith("interrupted") else 1
