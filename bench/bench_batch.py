"""Batch throughput: N vehicles (RK4 1 kHz plant + the full default cascade) on all cores.

Each vehicle flies the paper helix with its own plant mass and inertia (uniform +-10 %), so no
two vehicles are the same. Prints vehicle-steps per second (plant ticks simulated per wall
second, summed over vehicles) of the compiled batch kernel for N = 1 .. 100 k, beside the
baseline measured in the same run: the plain-Python reference loop on one vehicle. Target at
N = 10 k: >= 5 M vehicle-steps/s on 2 cores. Also the same N = 10 k batch on one thread (the
parallel scaling), the time to pack the batch (Python side), and the throughput per CPU-second
of the process (what other load on a shared machine cannot inflate; times the thread count it
is what free cores would give). ``--json``: one JSON object.
Each N runs about ``BUDGET`` vehicle-steps (shorter flights for larger N).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import replace

import numpy as np

from flightcore.config import load_controller
from flightcore.params import load_vehicle
from sitl.plant import SafetyLimits
from sitl.runner import run
from sitl.scenario import load_scenario

SIZES = (1, 10, 100, 1_000, 10_000, 100_000)
BUDGET = 20_000_000            # vehicle-steps per size
TARGET_N, TARGET_STEPS_S = 10_000, 5e6


def flights(n: int, duration_s: float, seed: int = 0) -> list:
    base = replace(load_scenario("paper-nominal"), duration_s=duration_s)
    rng = np.random.default_rng(seed)
    factors = rng.uniform(0.9, 1.1, size=(n, 2))
    return [replace(base, uncertainty=(("inertia", float(b)), ("mass", float(a))))
            for a, b in factors]


def measure(n: int, cfg, vehicle, threads: int | None = None) -> dict:
    import numba

    from sitl.fast import engine as fe

    steps = max(200, min(50_000, BUDGET // n))
    scs = flights(n, steps / 1000.0)
    t0 = time.perf_counter()
    p = fe.pack(scs, cfg, vehicle, limits=SafetyLimits())
    pack_s = time.perf_counter() - t0
    old = numba.get_num_threads()
    if threads:
        numba.set_num_threads(threads)
    try:
        cpu0 = time.process_time()
        wall = fe.fly(p)
        cpu = time.process_time() - cpu0
    finally:
        numba.set_num_threads(old)
    done = int(sum(int(k) + 1 for k in p.vs[:, fe.lay.VS_K_END]))
    ok = int(sum(fe.status_of(p, i).value == "ok" for i in range(n)))
    return {"n": n, "steps_per_vehicle": steps, "wall_s": wall, "pack_s": pack_s,
            "vehicle_steps_per_s": done / wall, "vehicle_steps_per_cpu_s": done / cpu,
            "cpu_over_wall": cpu / wall, "ok": ok,
            "bytes_per_vehicle": p.bytes_per_vehicle(), "threads": threads or old}


def main(argv: list[str] | None = None) -> None:
    as_json = "--json" in (argv or [])
    import numba

    from sitl.fast import engine as fe

    vehicle, cfg = load_vehicle(), load_controller("default")
    fe.warm(parallel=True)
    measure(100, cfg, vehicle)                               # first touch of every path
    ref_sc = replace(load_scenario("paper-nominal"), duration_s=5.0)
    ref = max(run(ref_sc, cfg, vehicle).metrics.realtime_factor for _ in range(2)) * 1000.0
    rows = [measure(n, cfg, vehicle) for n in SIZES]
    one_thread = measure(TARGET_N, cfg, vehicle, threads=1)
    at = next(r for r in rows if r["n"] == TARGET_N)
    load = os.getloadavg()[0]
    out = {"vehicle_steps_per_s": at["vehicle_steps_per_s"], "n": TARGET_N,
           "target_vehicle_steps_per_s": TARGET_STEPS_S,
           "reference_vehicle_steps_per_s": ref,
           "over_reference": at["vehicle_steps_per_s"] / ref,
           "vehicle_steps_per_cpu_s": at["vehicle_steps_per_cpu_s"],
           "one_thread_vehicle_steps_per_s": one_thread["vehicle_steps_per_s"],
           "parallel_speedup": at["vehicle_steps_per_s"] / one_thread["vehicle_steps_per_s"],
           "threads": numba.get_num_threads(), "cpus": os.cpu_count(), "load_avg_1m": load,
           "scaling": rows}
    if as_json:
        print(json.dumps(out))
        return
    print(f"baseline, same run: plain-Python reference, 1 vehicle: {ref / 1e3:8.1f} k "
          f"vehicle-steps/s")
    print(f"{'N':>7} {'steps/veh':>9} {'wall[s]':>8} {'pack[s]':>8} {'M veh-steps/s':>13} "
          f"{'x reference':>11} {'M per CPU-s':>11} {'CPU/wall':>8} {'B/vehicle':>9}")
    for r in rows:
        print(f"{r['n']:>7} {r['steps_per_vehicle']:>9} {r['wall_s']:>8.2f} {r['pack_s']:>8.2f} "
              f"{r['vehicle_steps_per_s'] / 1e6:>13.2f} {r['vehicle_steps_per_s'] / ref:>11.0f} "
              f"{r['vehicle_steps_per_cpu_s'] / 1e6:>11.2f} {r['cpu_over_wall']:>8.2f} "
              f"{r['bytes_per_vehicle']:>9}")
    print(f"N = {TARGET_N}: {at['vehicle_steps_per_s'] / 1e6:.2f} M vehicle-steps/s on "
          f"{out['threads']} threads (target >= {TARGET_STEPS_S / 1e6:.0f} M); one thread "
          f"{one_thread['vehicle_steps_per_s'] / 1e6:.2f} M (x{out['parallel_speedup']:.2f}); "
          f"load average now {load:.2f} on {os.cpu_count()} CPUs")
    print(f"  per CPU-second (what other load cannot inflate): "
          f"{at['vehicle_steps_per_cpu_s'] / 1e6:.2f} M, i.e. "
          f"{at['vehicle_steps_per_cpu_s'] * out['threads'] / 1e6:.2f} M on {out['threads']} "
          f"free cores")
    if not math.isfinite(at["vehicle_steps_per_s"]):
        sys.exit(1)


if __name__ == "__main__":
    main(sys.argv[1:])
