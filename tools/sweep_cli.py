"""``flightcore sweep``: a Monte-Carlo campaign from a spec, locally or on Dask."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import TextIO

from flightcore.errors import ConfigError

ENGINES = ("fast", "reference")          # sitl.runner.Engine values (not imported: --help fast)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep", help="Monte-Carlo sweep of sampled flights (locally or on Dask)",
        description="Sample flights from a sweep spec (shipped name or TOML path), fly each with "
                    "every controller of the spec, report error distributions, failure rates and "
                    "the worst cases (each as a scenario file and the flightcore sim command "
                    "that replays it), and write Parquet results and plots.")
    p.add_argument("spec", help="shipped spec name (paper-pm10, wind-gusts, rotor-failure) or "
                                "a path to a sweep TOML")
    p.add_argument("--vehicles", type=int, default=None,
                   help="number of sampled flights (default: the spec's)")
    p.add_argument("--seed", type=int, default=None, help="sweep seed (default: the spec's)")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default: out/sweep/<spec name>)")
    p.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="a running Dask scheduler, tcp://HOST:PORT (default: an embedded "
                        "LocalCluster)")
    p.add_argument("--workers", type=int, default=None,
                   help="LocalCluster worker processes (default: the CPU count; unused with "
                        "--scheduler); 0 flies "
                        "everything in this process without Dask")
    p.add_argument("--worker-wait", type=float, default=120.0, metavar="S",
                   help="fail when the cluster has had no worker this long: none at the start, "
                        "or all died (default %(default)g s)")
    p.add_argument("--chunk-size", type=int, default=None,
                   help="flights per task (default: the spec's; results never depend on it)")
    p.add_argument("--engine", choices=ENGINES, default="fast",
                   help="fast (compiled, the default) or reference (plain Python); the same "
                        "trajectories")
    p.add_argument("--sensors", default=None, metavar="ideal|mocap|gps|FILE.toml",
                   help="fly every flight on these sensor models and the estimator (default: "
                        "each base scenario's [sensors], else ideal = the true state); the "
                        "sensor noise is seeded by the flight's seed")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=cmd_sweep)


class Progress:
    """A one-line progress bar on stderr (a line per 10 % when stderr is not a terminal)."""

    def __init__(self, total: int, stream: TextIO = sys.stderr, width: int = 30) -> None:
        self.total, self.stream, self.width = total, stream, width
        self.done, self.t0, self.tty = 0, time.monotonic(), stream.isatty()
        self._last_tenth = -1

    def __call__(self, n: int) -> None:
        self.done += n
        frac = self.done / self.total if self.total else 1.0
        elapsed = time.monotonic() - self.t0
        eta = elapsed * (1.0 - frac) / frac if frac > 0 else float("nan")
        bar = "#" * round(frac * self.width)
        line = (f"[{bar:<{self.width}}] {self.done}/{self.total} flights, {elapsed:.0f} s, "
                f"ETA {eta:.0f} s")
        if self.tty:
            self.stream.write("\r" + line + ("\n" if self.done >= self.total else ""))
        elif int(frac * 10) > self._last_tenth:
            self._last_tenth = int(frac * 10)
            self.stream.write(line + "\n")
        self.stream.flush()


def cmd_sweep(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from sitl.sweep.aggregate import result_columns, scenario_columns, summarize
    from sitl.sweep.campaign import run_sweep
    from sitl.sweep.spec import load_spec
    from tools import sweep_report as report

    spec = load_spec(args.spec)
    for name in ("vehicles", "seed", "chunk_size"):
        value = getattr(args, name)
        if value is not None:
            if value < (0 if name == "seed" else 1) or (name == "seed" and value >= 2**32):
                raise ConfigError(f"--{name.replace('_', '-')} out of range: {value}")
            spec = replace(spec, **{name: value})
    if args.sensors is not None:
        from sitl.sensors import load_suite
        suite = load_suite(args.sensors)
        spec = replace(spec, scenarios=tuple(replace(sc, sensors=suite)
                                             for sc in spec.scenarios))
    if args.workers is not None and args.workers < 0:
        raise ConfigError(f"--workers must be >= 0, got {args.workers}")
    if not 1.0 <= args.worker_wait <= 86_400.0:
        raise ConfigError(f"--worker-wait must be 1..86400 s, got {args.worker_wait:g}")
    workers = (os.cpu_count() or 1) if args.workers is None else args.workers
    total = spec.vehicles * len(spec.controllers)
    progress = None if args.no_progress else Progress(total)
    run = run_sweep(spec, workers=workers, scheduler=args.scheduler, engine=args.engine,
                    on_done=progress, worker_wait_s=args.worker_wait)
    summaries = summarize(run.results, spec.controllers, spec.worst)
    out = args.out if args.out is not None else Path("out") / "sweep" / spec.name
    out.mkdir(parents=True, exist_ok=True)
    columns = result_columns(run.results)
    report.write_parquet(columns, out / "results.parquet")
    worst = report.write_worst(spec, summaries, out / "worst", args.engine)
    numeric = [k for k, v in scenario_columns(run.results[0].scenario).items()
               if not isinstance(v, str)]
    varied = [k for k in numeric if len(set(columns[k])) > 1]
    plots = report.plot(columns, varied, out)
    extra = {"wall_s": run.wall_s, "flights_per_s": total / run.wall_s if run.wall_s else None,
             "workers": None if args.scheduler else workers, "scheduler": args.scheduler,
             "engine": args.engine, "chunk_size": spec.chunk_size, "chunks": run.chunks,
             "sensors": sorted({sc.sensors.name for sc in spec.scenarios}),
             "out": str(out), "results": str(out / "results.parquet"),
             "plots": [str(p) for p in plots]}
    summary = report.summary_json(spec, summaries, worst, extra)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if args.json:
        print(json.dumps(summary))
        return 0
    print(report.format_report(spec, summaries, worst))
    where = f"scheduler {args.scheduler}" if args.scheduler else (
        f"{workers} LocalCluster worker(s)" if workers else "this process")
    print(f"\n{total} flights in {run.wall_s:.1f} s on {where} ({args.engine} engine); "
          f"results, plots and summary.json in {out}")
    return 0
