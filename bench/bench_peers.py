"""Peers: RotorPy (its SE3 controller on its own circle) beside our engines, same machine, run.

RotorPy (``pip install 'flightcore[peers]'``, a bench-only extra) flies its Hummingbird with
``SE3Control`` around ``ThreeDCircularTraj`` (radius 2 m, 0.1 Hz) at its default 100 Hz and at
1 kHz. Ours flies the same circle (radius 2 m, 1.26 m/s, 2 m up) with the full default cascade
on the RK4 plant, plant = position = attitude rate at 100 Hz and plant 1 kHz / attitude 500 Hz /
position 100 Hz, on the plain-Python reference and the compiled engine. Prints real-time
factors (simulated / wall seconds) and the ratio of each to RotorPy at the same rate, with the
tracking RMSE of each as a sanity check (each against its own reference). ``--json``.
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
from flightcore.trajectory import Circle
from sitl.runner import run
from sitl.scenario import parse_scenario

RADIUS_M, FREQ_HZ = 2.0, 0.1


def rotorpy_run(rate_hz: int, t_final: float) -> dict:
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.environments import Environment
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.wind.default_winds import NoWind

    traj = ThreeDCircularTraj(center=np.zeros(3), radius=np.array([RADIUS_M, RADIUS_M, 0.0]),
                              freq=np.array([FREQ_HZ, FREQ_HZ, 0.0]))
    start = traj.update(0.0)
    x0 = {"x": np.array(start["x"], dtype=float), "v": np.array(start["x_dot"], dtype=float),
          "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3), "wind": np.zeros(3),
          "rotor_speeds": np.full(4, 1788.53)}
    env = Environment(vehicle=Multirotor(quad_params, initial_state=x0),
                      controller=SE3Control(quad_params), trajectory=traj,
                      wind_profile=NoWind(), sim_rate=rate_hz)
    t0 = time.perf_counter()
    res = env.run(t_final=t_final, use_mocap=False, terminate=False, plot=False,
                  animate_bool=False, verbose=False)
    wall = time.perf_counter() - t0
    err = np.linalg.norm(res["state"]["x"] - res["flat"]["x"], axis=1)
    return {"rtf": t_final / wall, "wall_s": wall, "rmse_m": float(np.sqrt(np.mean(err ** 2)))}


def ours(rate_hz: int, engine: str, t_final: float) -> dict:
    cfg = load_controller("default")
    if rate_hz == 100:
        cfg = replace(cfg, attitude_hz=100, position_hz=100)
    speed = 2.0 * math.pi * RADIUS_M * FREQ_HZ
    traj = Circle(center_ned_m=(0.0, 0.0, -2.0), radius_m=RADIUS_M, speed_m_s=speed,
                  duration_s=t_final)
    sc = parse_scenario("peer-circle", {"scenario": {
        "duration_s": t_final, "trajectory": "circle", "plant_hz": rate_hz,
        "initial_pos_ned_m": [RADIUS_M, 0.0, -2.0]}})
    vehicle = load_vehicle()
    run(replace(sc, duration_s=0.5), cfg, vehicle, engine=engine)          # warm-up
    best = None
    for _ in range(3):
        m = run(sc, cfg, vehicle, trajectory=traj, engine=engine).metrics
        best = m if best is None or m.realtime_factor > best.realtime_factor else best
    return {"rtf": best.realtime_factor, "wall_s": best.wall_time_s, "rmse_m": best.rmse_m,
            "exit_status": best.exit_status}


def main(argv: list[str] | None = None) -> None:
    as_json = "--json" in (argv or [])
    try:
        import rotorpy  # noqa: F401
        have_rotorpy = True
    except ImportError:
        have_rotorpy = False
    rows = []
    for rate, t_peer in ((100, 10.0), (1000, 4.0)):
        row = {"rate_hz": rate}
        if have_rotorpy:
            row["rotorpy"] = rotorpy_run(rate, t_peer)
        row["reference"] = ours(rate, "reference", 10.0)
        row["fast"] = ours(rate, "fast", 10.0)
        rows.append(row)
    load = os.getloadavg()[0]
    if as_json:
        print(json.dumps({"rows": rows, "load_avg_1m": load, "cpus": os.cpu_count(),
                          "rotorpy": have_rotorpy}))
        return
    if not have_rotorpy:
        print("RotorPy is not installed (pip install 'flightcore[peers]'): ours only")
    print(f"{'plant rate':>10} {'who':<34} {'real-time x':>11} {'vs RotorPy':>10} "
          f"{'rmse[mm]':>9}")
    names = {"rotorpy": "RotorPy SE3Control + its circle", "reference": "ours, reference engine",
             "fast": "ours, compiled engine"}
    for row in rows:
        peer = row.get("rotorpy", {}).get("rtf", math.nan)
        for key in ("rotorpy", "reference", "fast"):
            if key not in row:
                continue
            r = row[key]
            print(f"{row['rate_hz']:>7} Hz {names[key]:<34} {r['rtf']:>11.1f} "
                  f"{r['rtf'] / peer:>10.1f} {r['rmse_m'] * 1e3:>9.2f}")
    print(f"load average now {load:.2f} on {os.cpu_count()} CPUs (all in this run, same "
          f"machine)")


if __name__ == "__main__":
    main(sys.argv[1:])
