"""Sweep throughput: N paper-helix flights (50 s each) on a LocalCluster of 1, then 2 workers.

The flights are the shipped ``paper-pm10`` spec's (mass and inertias x U(0.9, 1.1)) with the
``default`` controller. Each cluster is started and warmed up (imports, gain design) before its
timed sweep; the 1-worker sweep is the baseline the 2-worker one is compared with (same run,
same flights, same results). Prints wall time, flights/s, simulated seconds per wall second and
the 1 -> 2 workers speed-up, with the machine's load average (the ratio is what to compare).

``python -m bench sweep [--flights N] [--engine E] [--chunk-size K] [--json]``
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import time
from dataclasses import replace

from sitl.sweep.campaign import run_sweep
from sitl.sweep.spec import load_spec


def sweep_on(n_workers: int, spec, engine: str) -> dict[str, float]:
    """Start a LocalCluster of ``n_workers`` one-thread processes, warm it up, time ``spec``."""
    from distributed import LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        start_s = time.perf_counter() - t0
        warm = replace(spec, vehicles=n_workers, chunk_size=1, seed=spec.seed + 1,
                       scenarios=tuple(replace(s, duration_s=1.0) for s in spec.scenarios))
        run_sweep(warm, workers=0, scheduler=cluster.scheduler_address, engine=engine)
        run = run_sweep(spec, workers=0, scheduler=cluster.scheduler_address, engine=engine)
    flights = len(run.results)
    sim_s = sum(r.metrics.sim_time_s for r in run.results)
    return {"workers": n_workers, "wall_s": run.wall_s, "flights": flights,
            "flights_per_s": flights / run.wall_s, "sim_s_per_wall_s": sim_s / run.wall_s,
            "cluster_start_s": start_s,
            "ok": sum(r.metrics.exit_status == "ok" for r in run.results)}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench sweep", description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=1000, help="paper-helix flights (50 s each)")
    ap.add_argument("--engine", choices=("fast", "reference"), default="fast",
                    help="simulation engine")
    ap.add_argument("--chunk-size", type=int, default=10, help="flights per task")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv or [])
    spec = replace(load_spec("paper-pm10"), controllers=("default",), vehicles=args.flights,
                   chunk_size=args.chunk_size)
    load_before = os.getloadavg()
    one = sweep_on(1, spec, args.engine)
    two = sweep_on(2, spec, args.engine)
    out = {"flights": args.flights, "flight_s": spec.scenarios[0].duration_s,
           "engine": args.engine, "chunk_size": args.chunk_size, "cpu_count": os.cpu_count(),
           "one_worker": one, "two_workers": two,
           "speedup_1_to_2_workers": one["wall_s"] / two["wall_s"],
           "load_avg_before": load_before, "load_avg_after": os.getloadavg()}
    if args.json:
        print(json.dumps(out))
        return
    print(f"{args.flights} paper-helix flights x {out['flight_s']:.0f} s (paper-pm10 spread, "
          f"default controller, {args.engine} engine, {args.chunk_size} flights per task), "
          f"LocalCluster, one thread per worker:")
    for r in (one, two):
        print(f"  {r['workers']} worker(s): {r['wall_s']:8.1f} s wall, "
              f"{r['flights_per_s']:7.2f} flights/s, {r['sim_s_per_wall_s']:7.1f} simulated s "
              f"per wall s (cluster start {r['cluster_start_s']:.1f} s, not counted)")
    print(f"  speed-up 1 -> 2 workers: {out['speedup_1_to_2_workers']:.2f}x "
          f"(ideal 2 on {os.cpu_count()} cores); load average before "
          f"{load_before[0]:.2f}, after {out['load_avg_after'][0]:.2f}")


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
