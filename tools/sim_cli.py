"""``flightcore sim`` (one scenario) and ``flightcore paper`` (the paper's four cases)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from flightcore.config import ControllerKind
from flightcore.errors import FlightcoreError

if TYPE_CHECKING:
    from sitl.results import RunResult

PAPER_CASES = ("paper-nominal", "paper-disturbance", "paper-plus10", "paper-minus10")
CONTROLLERS = tuple(k.value for k in ControllerKind)
ENGINES = ("fast", "reference")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="simulate one scenario offline (lockstep, as fast as possible)",
                       description="Fly a scenario (shipped name or TOML path) in lockstep and "
                                   "report the tracking error against its reference.")
    p.add_argument("scenario", help="shipped scenario name (see --list) or a path to a .toml")
    p.add_argument("--controller", default="default",
                   help=f"controller name: {' | '.join(CONTROLLERS)} (default: default)")
    p.add_argument("--controllers-file", type=Path, default=None,
                   help="TOML with controller tables (default: the shipped controllers.toml)")
    p.add_argument("--vehicle", type=Path, default=None,
                   help="vehicle parameter TOML (default: the shipped Hummingbird)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", type=Path, default=None,
                   help="write the time series and PNG plots into this folder")
    p.add_argument("--format", choices=("csv", "parquet"), default="csv",
                   help="time-series file format for --out (parquet needs pyarrow)")
    _sensors_arg(p)
    _engine_option(p)
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("paper", help="the paper's four cases x both controllers: table + figures")
    p.add_argument("--out", type=Path, default=None, help="write figures 2-4 (PNG) here")
    p.add_argument("--json", action="store_true", help="print a JSON list of the runs")
    _sensors_arg(p)
    _engine_option(p)
    p.set_defaults(func=cmd_paper)

    p = sub.add_parser("scenarios", help="list the shipped scenarios")
    p.set_defaults(func=cmd_list)


def _sensors_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sensors", default=None, metavar="ideal|mocap|gps|FILE.toml",
                   help="fly on sensor models + the estimator (default: the scenario's "
                        "[sensors], else ideal = the true state)")


def _engine_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--engine", choices=ENGINES, default="fast",
                   help="fast: compiled kernels (numba; the first run compiles them once), "
                        "sensor models and estimator included; reference: the plain-Python "
                        "loop (same trajectory)")


def _run(scenario: str, controller: str, vehicle: Path | None = None,
         controllers_file: Path | None = None, sensors: str | None = None,
         engine: str = "reference") -> RunResult:
    from flightcore.config import load_controller
    from flightcore.params import load_vehicle
    from sitl.runner import run
    from sitl.scenario import load_scenario
    from sitl.sensors import load_suite

    sc = load_scenario(scenario)
    cfg = load_controller(controller, controllers_file)
    suite = None if sensors is None else load_suite(sensors)
    return run(sc, cfg, load_vehicle(vehicle), controller_name=controller, sensors=suite,
               engine=engine)


def _run_pair(args: tuple[str, str, str | None, str]) -> RunResult:
    scenario, controller, sensors, engine = args
    return _run(scenario, controller, sensors=sensors, engine=engine)


def _paper_runs(engine: str, sensors: str | None) -> list[RunResult]:
    """The paper's cases x both controllers: one batch per controller on the fast engine, else
    two processes over ``_run``."""
    from sitl.runner import Engine, resolve_engine

    if resolve_engine(engine) is Engine.FAST:
        from dataclasses import replace

        from flightcore.config import load_controller
        from flightcore.params import load_vehicle
        from sitl.batch import run_batch_logs
        from sitl.scenario import load_scenario
        from sitl.sensors import load_suite

        vehicle = load_vehicle()
        cases = [load_scenario(sc) for sc in PAPER_CASES]
        if sensors is not None:
            suite = load_suite(sensors)
            cases = [replace(sc, sensors=suite) for sc in cases]
        return [r for c in CONTROLLERS
                for r in run_batch_logs(cases, load_controller(c), vehicle)]
    from multiprocessing import get_context

    jobs = [(sc, c, sensors, engine) for c in CONTROLLERS for sc in PAPER_CASES]
    with get_context("spawn").Pool(2) as pool:
        return pool.map(_run_pair, jobs)


def format_table(rows: list[dict]) -> str:
    """A fixed-width table of run metrics (errors in mm)."""
    head = (f"{'scenario':<18} {'controller':<10} {'rmse[mm]':>10} {'max[mm]':>10} "
            f"{'rmse_all[mm]':>12} {'tilt[deg]':>9} {'sat[s]':>7} {'rt-factor':>9}  status")
    estimated = any(r.get("estimator") for r in rows)
    if estimated:
        head = head.replace("  status", f" {'sensors':>8} {'est[mm]':>8} {'nees':>5}  status")
    lines = [head, "-" * len(head)]
    for r in rows:
        est = ""
        if estimated:
            e = r.get("estimator") or {}
            est = (f" {r.get('sensors', 'ideal'):>8} {e.get('pos_rmse_m', 0.0) * 1e3:>8.2f} "
                   f"{e.get('nees_mean', float('nan')):>5.2f}")
        lines.append(f"{r['scenario']:<18} {r['controller']:<10} {r['rmse_m'] * 1e3:>10.2f} "
                     f"{r['max_error_m'] * 1e3:>10.2f} {r['rmse_all_m'] * 1e3:>12.2f} "
                     f"{r['max_tilt_deg']:>9.1f} {r['saturation_s']:>7.2f} "
                     f"{r['realtime_factor']:>9.1f}{est}  {r['exit_status']}")
        for p in r.get("pulses", []):
            lines.append(f"{'':<18}   pulse at {p['start_s']:>5.1f} s: peak "
                         f"{p['peak_error_m'] * 1e3:8.1f} mm, back under 1 cm after "
                         f"{p['recovery_s']:.2f} s")
    return "\n".join(lines)


def cmd_sim(args: argparse.Namespace) -> int:
    result = _run(args.scenario, args.controller, args.vehicle, args.controllers_file,
                  args.sensors, args.engine)
    row = result.to_json()
    if args.out is not None:
        from tools.plots import error_figure, paper_figures

        args.out.mkdir(parents=True, exist_ok=True)
        _write_series(result, args.out / f"{result.scenario}_{result.controller}", args.format)
        paper_figures([result], args.out, f"{result.scenario}_{result.controller}")
        error_figure(result, args.out)
    if args.json:
        print(json.dumps(row))
    else:
        print(format_table([row]))
        if args.out is not None:
            print(f"wrote time series and plots to {args.out}")
    return 0 if row["exit_status"] == "ok" else 1


def cmd_paper(args: argparse.Namespace) -> int:
    if args.sensors is not None:
        from sitl.sensors import load_suite

        load_suite(args.sensors)                    # a bad name fails here, not in a worker
    results = _paper_runs(args.engine, args.sensors)
    rows = [r.to_json() for r in results]
    if args.out is not None:
        from tools.plots import error_figure, paper_figures

        for c in CONTROLLERS:
            paper_figures([r for r in results if r.controller == c], args.out, c)
        for r in results:
            error_figure(r, args.out)
    if args.json:
        print(json.dumps(rows))
        return 0
    print("Paper helix (eq. 16), errors are 3-D position error vs the reference at the same "
          "instant; rmse/max over t >= 5 s.")
    if args.sensors not in (None, "ideal"):
        print(f"Flown on the '{args.sensors}' sensor models through the estimator; est = "
              "estimator position error RMSE, nees = mean NEES (6 dof, pos+vel).")
    print(format_table(rows))
    print("The paper claims < 3 cm in all four cases; 'paper' is its controller as published.")
    if args.out is not None:
        print(f"wrote figures 2-4 and error plots to {args.out}")
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    from sitl.scenario import load_scenario, shipped_names

    for name in shipped_names():
        print(f"{name:<20} {load_scenario(name).description}")
    return 0


def _write_series(result: RunResult, stem: Path, fmt: str) -> Path:
    """The run's log as ``stem.csv`` or ``stem.parquet`` (columns as ``LOG_COLUMNS``, SI)."""
    from sitl.results import LOG_COLUMNS

    if fmt == "parquet":
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise FlightcoreError("--format parquet needs pyarrow "
                                  "(pip install 'flightcore[parquet]')") from None
        path = stem.with_suffix(".parquet")
        table = pa.table({name: result.log[:, i] for i, name in enumerate(LOG_COLUMNS)})
        pq.write_table(table, path)
        return path
    import numpy as np

    path = stem.with_suffix(".csv")
    np.savetxt(path, result.log, delimiter=",", header=",".join(LOG_COLUMNS), comments="",
               fmt="%.9g")
    return path

