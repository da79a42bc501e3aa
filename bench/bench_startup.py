"""Vehicle start-up with and without the LQR cache (``flightcore.lqr_cache``), in the same run.

``.venv/bin/python -m bench startup [--json] [--rounds N]`` starts ``flightcore sitl`` N times
(default 4) with a fresh cache directory (the first start designs and fills it, the others hit
it) and N times with ``FLIGHTCORE_CACHE_DIR=off`` (every start imports python-control), and
prints, per start, the wall time from spawn to the first HOME_POSITION (sent once the controller
design is done) and the vehicle process's CPU time by then; then the median ratios
cache-hit / no-cache. Real processes on loopback UDP, about a minute.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from typing import Any


def _start(cache_dir: str) -> tuple[float, float]:
    """(spawn -> first HOME_POSITION [s], vehicle CPU time by then [s]) of one start."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    from tests.integration.sitl_harness import SitlVehicle

    old = os.environ.get("FLIGHTCORE_CACHE_DIR")
    os.environ["FLIGHTCORE_CACHE_DIR"] = cache_dir          # inherited by the vehicle
    try:
        v = SitlVehicle(stats_json=False).start()
    finally:
        if old is None:
            del os.environ["FLIGHTCORE_CACHE_DIR"]
        else:
            os.environ["FLIGHTCORE_CACHE_DIR"] = old
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{v.ports.gcs_remote}")
    try:
        if conn.recv_match(type="HOME_POSITION", blocking=True, timeout=120) is None:
            raise RuntimeError(f"no HOME_POSITION within 120 s\n{v.output()}")
        return time.monotonic() - v.started_at, v.cpu_seconds()
    finally:
        conn.close()
        v.stop()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench startup")
    ap.add_argument("--json", action="store_true", help="one JSON document on stdout")
    ap.add_argument("--rounds", type=int, default=4, help="starts per kind (default 4)")
    args = ap.parse_args(argv or [])
    out = sys.stderr if args.json else sys.stdout
    with tempfile.TemporaryDirectory(prefix="fc-bench-cache-") as cache:
        cached = [_start(cache) for _ in range(args.rounds)]
    off = [_start("off") for _ in range(args.rounds)]
    hits = cached[1:] or cached
    doc: dict[str, Any] = {
        "first_start_fills_cache": {"ready_s": cached[0][0], "cpu_s": cached[0][1]},
        "cache_hit": [{"ready_s": t, "cpu_s": c} for t, c in hits],
        "no_cache": [{"ready_s": t, "cpu_s": c} for t, c in off],
        "ready_ratio": statistics.median(t for t, _ in hits) / statistics.median(
            t for t, _ in off),
        "cpu_ratio": statistics.median(c for _, c in hits) / statistics.median(
            c for _, c in off),
        "loadavg_1m": os.getloadavg()[0],
    }
    for name, rows in (("cache hit", hits), ("no cache", off)):
        print(f"  {name:9}: " + ", ".join(f"{t:.2f} s / {c:.2f} CPU s" for t, c in rows),
              file=out)
    print(f"  spawn -> design done: cache hit / no cache = {doc['ready_ratio']:.2f}x wall, "
          f"{doc['cpu_ratio']:.2f}x CPU (medians; load {doc['loadavg_1m']:.1f})", file=out)
    if args.json:
        print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main(sys.argv[1:])
