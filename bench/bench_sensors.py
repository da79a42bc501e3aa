"""Flying on measured data: the paper helix (default cascade, 50 s) on each sensor preset.

Prints, per preset: tracking RMSE / max (t >= 5 s), the estimator's position error RMSE / max,
velocity and attitude error, the filter's NEES (6 dof, position + velocity, at its fusion
horizon) with the 95 % chi-square bounds for its mean over samples 1 s apart and the share of
samples inside the per-sample 95 % bounds, and the real-time factor as a ratio to ``ideal``
measured in the same run. Then the spread over seeds 0-5 (the sensor noise draws). Targets
(issue 14): mocap <= 5 mm / 2 cm, gps <= 10 cm RMSE, NEES inside its 95 % bounds.
"""

from __future__ import annotations

import os
from dataclasses import replace

from flightcore.config import load_controller
from flightcore.params import load_vehicle
from sitl.runner import run
from sitl.scenario import load_scenario
from sitl.sensors import PRESETS, load_suite


def main() -> None:
    print(f"load average: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    sc = load_scenario("paper-nominal")
    cfg, vehicle = load_controller("default"), load_vehicle()
    head = (f"{'sensors':<8} {'rmse[mm]':>9} {'max[mm]':>8} {'est[mm]':>8} {'estmax[mm]':>10} "
            f"{'vel[mm/s]':>9} {'att[deg]':>8} {'nees':>5} {'bounds':>11} {'in95':>5} "
            f"{'rt-x':>6} {'vs ideal':>8}")
    print(head)
    print("-" * len(head))
    base_rt = None
    for name in PRESETS:
        r = run(sc, cfg, vehicle, sensors=load_suite(name))
        m, e = r.metrics, r.estimation
        base_rt = base_rt or m.realtime_factor
        line = f"{name:<8} {m.rmse_m * 1e3:>9.2f} {m.max_error_m * 1e3:>8.2f}"
        if e is None:
            line += f" {'-':>8} {'-':>10} {'-':>9} {'-':>8} {'-':>5} {'-':>11} {'-':>5}"
        else:
            line += (f" {e.pos_rmse_m * 1e3:>8.2f} {e.pos_max_m * 1e3:>10.2f} "
                     f"{e.vel_rmse_m_s * 1e3:>9.1f} {e.att_rmse_deg:>8.3f} {e.nees_mean:>5.2f} "
                     f"{e.nees_bounds[0]:>5.2f}-{e.nees_bounds[1]:<5.2f} "
                     f"{e.nees_in_bounds:>5.2f}")
        print(f"{line} {m.realtime_factor:>6.1f} {m.realtime_factor / base_rt:>8.2f}",
              flush=True)
    print("\nover seeds 0-5:")
    for name in PRESETS[1:]:
        rows = [run(replace(sc, seed=seed), cfg, vehicle, sensors=load_suite(name))
                for seed in range(6)]
        rmse = [r.metrics.rmse_m * 1e3 for r in rows]
        peak = [r.metrics.max_error_m * 1e3 for r in rows]
        nees = [r.estimation.nees_mean for r in rows]
        inside = sum(r.estimation.consistent for r in rows)
        print(f"{name:<8} rmse {min(rmse):.2f}-{max(rmse):.2f} mm, max {min(peak):.1f}-"
              f"{max(peak):.1f} mm, NEES {min(nees):.2f}-{max(nees):.2f} (mean "
              f"{sum(nees) / len(nees):.2f}), inside the 95 % bounds in {inside}/6", flush=True)


if __name__ == "__main__":
    main()
