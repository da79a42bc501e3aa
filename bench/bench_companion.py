"""Companion mode against ``flightcore sitl``: the paper helix (the demo's 20 s) flown by
``flightcore companion`` (our position loop here, SET_ATTITUDE_TARGET to the autopilot) and by
``flightcore fly`` (position setpoints, the vehicle's own position loop), in the same run.

``.venv/bin/python -m bench companion [--json]`` (about 3 minutes, real time). Each flight gets a
fresh vehicle on free loopback UDP ports and runs as the real CLI (``--json``). Prints the
tracking RMSE of each flight (3-D, LOCAL_POSITION_NED against the trajectory at the same
instant), the ratios companion/fly at a 50 Hz and a 100 Hz outer loop (targets <= 3x and
<= 1.5x), the companion's estimate-to-setpoint latency p50/p99 and the load average.

Environment: ``BENCH_HELIX_S`` (default 20), ``BENCH_ROUNDS`` (default 1: flights per kind).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

HELIX_S = float(os.environ.get("BENCH_HELIX_S", "20"))
ROUNDS = int(os.environ.get("BENCH_ROUNDS", "1"))
COMMON = ["paper-helix", "--duration", f"{HELIX_S:g}", "--json", "--no-progress", "--no-log",
          "--descent-speed", "3", "--takeoff-alt", "2"]


def _flight(kind: str, rate_hz: float) -> dict[str, Any]:
    """One flight of ``kind`` ("fly" | "companion") against a fresh vehicle; its JSON."""
    from tests.integration.sitl_harness import REPO, SitlError, SitlVehicle
    for attempt in range(3):             # free ports can be taken by others before the bind
        v = SitlVehicle(stats_json=False)
        try:
            v.start()
            break
        except SitlError:
            if attempt == 2:
                raise
    try:
        url = f"udpin:127.0.0.1:{v.ports.api_remote}"
        # the safety bounds are not what is measured here: a loaded machine stalls for 0.5 s
        link = ["--connect", url] if kind == "fly" else ["--autopilot", url,
                                                         "--estimate-timeout", "1.5",
                                                         "--max-error", "50"]
        cmd = [sys.executable, "-m", "tools.cli", kind, *COMMON, *link, "--rate", f"{rate_hz:g}"]
        load0 = os.getloadavg()[0]
        proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
        try:
            doc = json.loads(proc.stdout)
        except ValueError:
            doc = {"ok": False, "reason": f"no JSON (exit {proc.returncode}): "
                                          f"{proc.stderr[-500:]}"}
        doc["load"] = max(load0, os.getloadavg()[0])
        return doc
    finally:
        v.stop()


def _rmse(docs: list[dict[str, Any]]) -> float:
    vals = [d["rmse_m"] for d in docs if d.get("ok") and d.get("rmse_m") is not None]
    return statistics.median(vals) if vals else float("nan")


def main(argv: list[str] | None = None) -> None:
    as_json = "--json" in (argv or [])
    runs: dict[str, list[dict[str, Any]]] = {"fly_50": [], "companion_50": [],
                                             "companion_100": []}
    t0 = time.monotonic()
    for _ in range(ROUNDS):
        runs["fly_50"].append(_flight("fly", 50.0))
        runs["companion_50"].append(_flight("companion", 50.0))
        runs["companion_100"].append(_flight("companion", 100.0))
    base = _rmse(runs["fly_50"])
    out: dict[str, Any] = {"helix_s": HELIX_S, "rounds": ROUNDS, "fly_rmse_m": base,
                           "fly_rmse_each_m": [d.get("rmse_m") for d in runs["fly_50"]],
                           "wall_s": time.monotonic() - t0,
                           "load_avg_1min": os.getloadavg()[0],
                           "load_during": max(d["load"] for r in runs.values() for d in r)}
    for key, target in (("companion_50", 3.0), ("companion_100", 1.5)):
        rm = _rmse(runs[key])
        lat50 = [d["latency_p50_ms"] for d in runs[key] if d.get("latency_p50_ms") is not None]
        lat99 = [d["latency_p99_ms"] for d in runs[key] if d.get("latency_p99_ms") is not None]
        out[key] = {"rmse_m": rm, "ratio": rm / base, "target_ratio": target,
                    "rmse_each_m": [d.get("rmse_m") for d in runs[key]],
                    "latency_p50_ms": statistics.median(lat50) if lat50 else None,
                    "latency_p99_ms": statistics.median(lat99) if lat99 else None,
                    "hover_source": runs[key][0].get("hover_source"),
                    "ok": all(d.get("ok") for d in runs[key]),
                    "reasons": [d.get("reason") for d in runs[key] if not d.get("ok")]}
    if as_json:
        print(json.dumps(out, indent=2))
        return
    print(f"paper helix {HELIX_S:g} s, {ROUNDS} flight(s) each, load average during "
          f"{out['load_during']:.1f} (now {out['load_avg_1min']:.1f})")
    print(f"  flightcore fly @50 Hz setpoints      RMSE {base * 1000:7.2f} mm (baseline)")
    for key, label in (("companion_50", "companion @50 Hz outer loop "),
                       ("companion_100", "companion @100 Hz outer loop")):
        r = out[key]
        print(f"  {label}         RMSE {r['rmse_m'] * 1000:7.2f} mm  ratio {r['ratio']:.2f}x "
              f"(target <= {r['target_ratio']:g}x)  latency p50 {r['latency_p50_ms']:.1f} ms "
              f"p99 {r['latency_p99_ms']:.1f} ms")
