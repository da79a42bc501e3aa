"""How steady this machine's CPUs are: a fixed unit of compiled work, timed over and over on
each CPU at once, and the slow stretches it finds.

One process per CPU, pinned, runs the control thread's CPU-speed probe
(``bridge.cpu_probe``: a dependent multiply-add chain in registers, no memory, no system
call) sized to ~50 us, then sleeps 200 us, for ``--seconds``. Nothing in the guest can make
that unit slower but the CPU itself (interrupts and preemption aside, a few microseconds
each), so a unit ``SLOW_FACTOR`` times its median marks a moment the CPU ran slow (on a VM:
the host). Prints per CPU the unit's median, p99.9 and max, the slow units, their stretches
(slow units less than 2 ms apart) and how long those lasted, and how often a slow unit on
one CPU had one on another within 0.5 ms, against what chance gives: what the loop's floor
(``bench loop``), asleep nearly all the time, sees only in part.

    .venv/bin/python -m bench cpu                     # 20 s
    .venv/bin/python -m bench cpu --seconds 60 --json
"""

from __future__ import annotations

import argparse
import bisect
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
UNIT_S = 50e-6               # the unit's target length on a quiet CPU
SLEEP_S = 200e-6             # between units
SLOW_FACTOR = 3.0
STRETCH_GAP_S = 2e-3         # slow units closer than this are one stretch
COINCIDE_S = 0.5e-3


def _probe_run(cpu: int, seconds: float, out: Path) -> None:
    """One CPU's process: pin, size the unit, time it until ``seconds`` have passed."""
    from bridge.cpu_probe import CpuProbe
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {cpu})
    probe = CpuProbe(1000)
    best = min(probe() for _ in range(200))
    probe = CpuProbe(max(100, int(1000 * UNIT_S / best)))
    perf = time.perf_counter
    rows: list[tuple[float, float]] = []
    end = perf() + seconds
    while True:
        t = perf()
        if t >= end:
            break
        rows.append((t, probe()))
        time.sleep(SLEEP_S)
    out.write_text(json.dumps({"cpu": cpu, "turns": probe.turns, "rows": rows}))


def _stretches(slow: list[float]) -> list[tuple[float, float, int]]:
    """(start, end, units) of runs of slow units less than ``STRETCH_GAP_S`` apart."""
    out: list[tuple[float, float, int]] = []
    for t in slow:
        if out and t - out[-1][1] < STRETCH_GAP_S:
            out[-1] = (out[-1][0], t, out[-1][2] + 1)
        else:
            out.append((t, t, 1))
    return out


def summarize(docs: list[dict[str, Any]], seconds: float) -> dict[str, Any]:
    """Per-CPU figures and the cross-CPU coincidence of slow units."""
    per: dict[str, Any] = {}
    slow_at: dict[int, list[float]] = {}
    for d in docs:
        durs = sorted(w for _, w in d["rows"])
        n = len(durs)
        med = durs[n // 2]
        slow = [t for t, w in d["rows"] if w > SLOW_FACTOR * med]
        st = _stretches(slow)
        lengths = sorted((b - a) * 1e3 for a, b, _ in st)
        slow_at[d["cpu"]] = slow
        per[str(d["cpu"])] = {
            "units": n, "median_us": round(med * 1e6, 1),
            "p999_us": round(durs[int(0.999 * n)] * 1e6, 1), "max_us": round(durs[-1] * 1e6, 1),
            "max_over_median": round(durs[-1] / med, 1), "slow_units": len(slow),
            "stretches": len(st),
            "stretch_ms_p50": round(lengths[len(lengths) // 2], 2) if lengths else 0.0,
            "stretch_ms_max": round(lengths[-1], 2) if lengths else 0.0}
    out: dict[str, Any] = {"seconds": seconds, "slow_factor": SLOW_FACTOR, "cpus": per}
    cpus = sorted(slow_at)
    if len(cpus) >= 2:
        a, b = slow_at[cpus[0]], slow_at[cpus[1]]
        hits = sum(_near(b, t) for t in a)
        out["coincident"] = {"cpus": cpus[:2], "slow_units": len(a), "with_other_near": hits,
                             "chance": round(len(a) * len(b) * 2 * COINCIDE_S / seconds, 1)}
    return out


def _near(sorted_ts: list[float], t: float) -> bool:
    i = bisect.bisect_left(sorted_ts, t - COINCIDE_S)
    return i < len(sorted_ts) and sorted_ts[i] <= t + COINCIDE_S


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench cpu", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--json", action="store_true", help="print one JSON document")
    ap.add_argument("--probe-cpu", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--probe-out", type=Path, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv or [])
    if args.probe_out is not None:
        _probe_run(args.probe_cpu or 0, args.seconds, args.probe_out)
        return
    from flightcore.fast import available
    if not available():
        print("bench cpu needs numba (the unit must be compiled: a Python loop allocates)")
        return
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [0]
    with tempfile.TemporaryDirectory() as tmp:
        paths = [Path(tmp) / f"cpu{c}.json" for c in cpus]
        procs = [subprocess.Popen([sys.executable, "-m", "bench.bench_cpu", "--seconds",
                                   str(args.seconds), "--probe-cpu", str(c), "--probe-out",
                                   str(p)], cwd=REPO) for c, p in zip(cpus, paths, strict=True)]
        for proc in procs:
            proc.wait(args.seconds + 120)
        docs = [json.loads(p.read_text()) for p in paths if p.is_file()]
    out = summarize(docs, args.seconds)
    out["load_avg_1_5_15"] = list(os.getloadavg())
    if args.json:
        print(json.dumps(out, indent=1))
        return
    print(f"  load {out['load_avg_1_5_15']}; a fixed compiled unit every ~{SLEEP_S * 1e6:.0f} us"
          f" on each CPU for {args.seconds:g} s")
    for cpu, c in out["cpus"].items():
        print(f"  CPU {cpu}: {c['units']} units, median {c['median_us']} us, p99.9 "
              f"{c['p999_us']} us, max {c['max_us']} us ({c['max_over_median']}x); "
              f"{c['slow_units']} units {SLOW_FACTOR:g}x slow in {c['stretches']} stretches "
              f"(p50 {c['stretch_ms_p50']} ms, longest {c['stretch_ms_max']} ms)")
    if "coincident" in out:
        co = out["coincident"]
        print(f"  slow on CPU {co['cpus'][0]} with CPU {co['cpus'][1]} slow within "
              f"{COINCIDE_S * 1e3:g} ms: {co['with_other_near']} of {co['slow_units']} "
              f"(chance: {co['chance']})")


if __name__ == "__main__":
    main(sys.argv[1:])
