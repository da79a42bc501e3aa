"""Flying on measured data: the paper helix (default cascade, 50 s) on each sensor preset.

Prints, per preset: tracking RMSE / max (t >= 5 s), the estimator's position error RMSE / max,
velocity and attitude error, the filter's NEES (6 dof, position + velocity, at its fusion
horizon) with the 95 % chi-square bounds for its mean over samples 1 s apart and the share of
samples inside the per-sample 95 % bounds; then the real-time factor of the compiled engine
(``fast``, sensor rig and estimator compiled) and of the plain-Python reference, both measured
in this run, their ratio, the ratio of each to ``ideal`` on the same engine and the largest
trajectory difference between the two engines. Then the spread over seeds 0-5 (the sensor noise
draws), flown as one batch per preset on the fast engine. Targets (issue 14): mocap <= 5 mm /
2 cm, gps <= 10 cm RMSE, NEES inside its 95 % bounds.

``python -m bench sensors --json`` prints one JSON object (per preset: rtf_fast,
rtf_reference, speedup, max_traj_diff_m, the metrics) and nothing else.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import replace

import numpy as np

from flightcore.config import load_controller
from flightcore.params import load_vehicle
from sitl.runner import run
from sitl.scenario import load_scenario
from sitl.sensors import PRESETS, load_suite


def _warm(sc, cfg, vehicle) -> None:
    """Compile or load every kernel first: no compile time inside a measured flight."""
    short = replace(sc, duration_s=0.01)
    for name in PRESETS:
        run(short, cfg, vehicle, sensors=load_suite(name), engine="fast")


def main(argv: list[str] | None = None) -> None:
    as_json = "--json" in (argv or [])
    say = (lambda *a, **k: None) if as_json else print
    load = os.getloadavg()
    say(f"load average: {' '.join(f'{v:.2f}' for v in load)}")
    sc = load_scenario("paper-nominal")
    cfg, vehicle = load_controller("default"), load_vehicle()
    _warm(sc, cfg, vehicle)
    head = (f"{'sensors':<8} {'rmse[mm]':>9} {'max[mm]':>8} {'est[mm]':>8} {'estmax[mm]':>10} "
            f"{'vel[mm/s]':>9} {'att[deg]':>8} {'nees':>5} {'bounds':>11} {'in95':>5} "
            f"{'rt fast':>8} {'rt ref':>7} {'fast/ref':>8} {'vs ideal f/r':>13} {'diff[m]':>8}")
    say(head)
    say("-" * len(head))
    base: dict[str, float] = {}
    report: dict[str, object] = {"load_average": list(load), "presets": {}}
    for name in PRESETS:
        suite = load_suite(name)
        f = run(sc, cfg, vehicle, sensors=suite, engine="fast")
        r = run(sc, cfg, vehicle, sensors=suite, engine="reference")
        diff = float(np.nanmax(np.abs(f.log - r.log))) if f.log.shape == r.log.shape \
            else float("inf")
        m, e = r.metrics, r.estimation
        rf, rr = f.metrics.realtime_factor, m.realtime_factor
        base.setdefault("fast", rf)
        base.setdefault("ref", rr)
        line = f"{name:<8} {m.rmse_m * 1e3:>9.2f} {m.max_error_m * 1e3:>8.2f}"
        if e is None:
            line += f" {'-':>8} {'-':>10} {'-':>9} {'-':>8} {'-':>5} {'-':>11} {'-':>5}"
        else:
            line += (f" {e.pos_rmse_m * 1e3:>8.2f} {e.pos_max_m * 1e3:>10.2f} "
                     f"{e.vel_rmse_m_s * 1e3:>9.1f} {e.att_rmse_deg:>8.3f} {e.nees_mean:>5.2f} "
                     f"{e.nees_bounds[0]:>5.2f}-{e.nees_bounds[1]:<5.2f} "
                     f"{e.nees_in_bounds:>5.2f}")
        vs_ideal = f"{rf / base['fast']:.2f}/{rr / base['ref']:.2f}"
        say(f"{line} {rf:>8.1f} {rr:>7.1f} {rf / rr:>8.1f} {vs_ideal:>13} {diff:>8.1e}",
            flush=True)
        report["presets"][name] = {  # type: ignore[index]
            "rtf_fast": rf, "rtf_reference": rr, "speedup": rf / rr, "max_traj_diff_m": diff,
            **r.to_json()}
    say("\nover seeds 0-5 (one batch per preset, fast engine):")
    from sitl.batch import run_batch_logs

    for name in PRESETS[1:]:
        suite = load_suite(name)
        rows = run_batch_logs([replace(sc, seed=seed, sensors=suite) for seed in range(6)],
                              cfg, vehicle)
        rmse = [r.metrics.rmse_m * 1e3 for r in rows]
        peak = [r.metrics.max_error_m * 1e3 for r in rows]
        nees = [r.estimation.nees_mean for r in rows]
        inside = sum(r.estimation.consistent for r in rows)
        say(f"{name:<8} rmse {min(rmse):.2f}-{max(rmse):.2f} mm, max {min(peak):.1f}-"
            f"{max(peak):.1f} mm, NEES {min(nees):.2f}-{max(nees):.2f} (mean "
            f"{sum(nees) / len(nees):.2f}), inside the 95 % bounds in {inside}/6", flush=True)
    if as_json:
        json.dump(report, sys.stdout)
        print()


if __name__ == "__main__":
    main(sys.argv[1:])
