"""Lockstep speed: full cascade on the 1 kHz plant, plain floats vs a tiny-numpy plant.

Prints the real-time factor of ``flightcore sim paper-nominal`` (default controller, position
100 Hz, attitude 500 Hz, plant RK4 1000 Hz), the cost of one plant RK4 step with plain floats,
the same step written on tiny numpy arrays (the baseline, measured in the same run), and the
ratio. Target (issue 2): >= 50x real time on the plain-float path. Then the same flight on the
compiled engine (``rtf_fast``, target >= 300x) beside the plain path (``rtf_reference``), and
the warm start (a fresh process loading the cached kernels, target < 1 s). ``--json``: one
JSON object.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np

from flightcore.config import load_controller
from flightcore.params import VehicleParams, load_vehicle
from sitl.dynamics import NO_EXO, hover_rotors, hover_state, make_derivative
from sitl.integrators import rk4_step
from sitl.runner import Engine, resolve_engine, run
from sitl.scenario import load_scenario


def f_numpy(x: np.ndarray, u: np.ndarray, P: VehicleParams) -> np.ndarray:
    """The same rigid-body model as ``sitl.dynamics.f`` on numpy arrays (baseline only)."""
    roll, pitch, yaw = x[6], x[8], x[10]
    p, q, r = x[7], x[9], x[11]
    s = u * u
    thrust = P.thrust_coeff_n_s2 * s.sum()
    tau = np.array([P.arm_length_m * P.thrust_coeff_n_s2 * (s[3] - s[1]),
                    P.arm_length_m * P.thrust_coeff_n_s2 * (s[2] - s[0]),
                    P.drag_coeff_nm_s2 * (-s[0] + s[1] - s[2] + s[3])])
    cf, sf, ct, st = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    cp, sp = np.cos(yaw), np.sin(yaw)
    zb = np.array([cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct])
    vel = x[[1, 3, 5]]
    acc = -zb * thrust / P.mass_kg - P.linear_drag_n_s_m * vel / P.mass_kg
    acc[2] += P.gravity_m_s2
    inertia = np.array([P.ixx_kg_m2, P.iyy_kg_m2, P.izz_kg_m2])
    w = np.array([p, q, r])
    big = u[1] + u[3] - u[0] - u[2]
    h = np.array([0.0, 0.0, -P.rotor_inertia_kg_m2 * big])
    dw = (tau - np.cross(w, inertia * w + h)) / inertia
    euler_dot = np.array([p + (q * sf + r * cf) * st / ct, q * cf - r * sf, (q * sf + r * cf) / ct])
    out = np.empty(12)
    out[[0, 2, 4]] = vel
    out[[1, 3, 5]] = acc
    out[[6, 8, 10]] = euler_dot
    out[[7, 9, 11]] = dw
    return out


def rk4_numpy(x: np.ndarray, u: np.ndarray, dt: float, P: VehicleParams) -> np.ndarray:
    k1 = f_numpy(x, u, P)
    k2 = f_numpy(x + 0.5 * dt * k1, u, P)
    k3 = f_numpy(x + 0.5 * dt * k2, u, P)
    k4 = f_numpy(x + dt * k3, u, P)
    return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def _per_step(fn: Callable[[], object], n: int) -> float:
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def warm_start_s() -> tuple[float, float]:
    """Wall and CPU seconds a fresh process adds to the reference's start for the compiled
    engine: importing numba and loading the cached kernels (after what both engines import)."""
    code = ("import sitl.runner, sitl.scenario, flightcore.design, time; t = time.perf_counter(); "
            "c = time.process_time(); from sitl.fast import engine; engine.warm(); "
            "print(time.perf_counter() - t, time.process_time() - c)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=600)
    wall, cpu = out.stdout.split()[-2:]
    return float(wall), float(cpu)


def main(argv: list[str] | None = None) -> None:
    as_json = "--json" in (argv or [])
    P = load_vehicle()
    x = hover_state(P, pos_ned_m=(0.0, 0.0, -5.0))
    u = hover_rotors(P)
    zero = (0.0, 0.0, 0.0, 0.0)
    deriv = make_derivative(P)
    float_step = _per_step(lambda: rk4_step(deriv, x, u, u, u, zero, NO_EXO, 1e-3), 20000)
    xa, ua = np.array(x, dtype=float), np.array(u, dtype=float)
    numpy_step = _per_step(lambda: rk4_numpy(xa, ua, 1e-3, P), 5000)
    assert np.allclose(rk4_numpy(xa, ua, 1e-3, P), rk4_step(deriv, x, u, u, u, zero, NO_EXO, 1e-3))

    sc, cfg = load_scenario("paper-nominal"), load_controller("default")
    fast_available = resolve_engine("fast") is Engine.FAST
    run(sc, cfg, P)                                     # warm-up (imports, gain design)
    if fast_available:
        run(sc, cfg, P, engine="fast")                  # compiles once, or loads the cache
    factors, cpu_factors, fast_factors = [], [], []
    for _ in range(5):
        cpu0 = time.process_time()
        m = run(sc, cfg, P).metrics
        cpu_factors.append(m.sim_time_s / (time.process_time() - cpu0))
        factors.append(m.realtime_factor)
        if fast_available:
            fast_factors.append(max(run(sc, cfg, P, engine="fast").metrics.realtime_factor
                                    for _ in range(3)))
    rtf, rtf_fast = max(factors), max(fast_factors, default=math.nan)
    warm, warm_cpu = warm_start_s() if fast_available else (math.nan, math.nan)
    load = os.getloadavg()[0]
    if as_json:
        print(json.dumps({
            "rtf_fast": rtf_fast, "rtf_reference": rtf, "fast_over_reference": rtf_fast / rtf,
            "rtf_reference_cpu": max(cpu_factors), "warm_start_s": warm,
            "warm_start_cpu_s": warm_cpu,
            "rk4_step_floats_us": float_step * 1e6, "rk4_step_numpy_us": numpy_step * 1e6,
            "target_rtf_fast": 300.0, "load_avg_1m": load, "cpus": os.cpu_count()}))
        return
    print(f"plant RK4 step, plain floats : {float_step * 1e6:7.2f} us")
    print(f"plant RK4 step, tiny numpy   : {numpy_step * 1e6:7.2f} us   (baseline, same run)")
    print(f"ratio numpy / floats         : {numpy_step / float_step:7.1f} x")
    print(f"full cascade lockstep (paper-nominal, default, 1 kHz plant): real-time factor "
          f"{rtf:.1f}x wall clock (runs: {', '.join(f'{v:.1f}' for v in factors)}; "
          f"target >= 50x)")
    print(f"  same runs on process CPU time (what other load cannot inflate): "
          f"{max(cpu_factors):.1f}x ({', '.join(f'{v:.1f}' for v in cpu_factors)}); "
          f"load average now {load:.2f}")
    budget_numpy = 1.0 / (1.0 / rtf - float_step * 1000 + numpy_step * 1000)
    print(f"same loop with the numpy plant (estimated from the step costs): {budget_numpy:.1f}x")
    print(f"compiled engine (--engine fast, same flight, bit-identical): real-time factor "
          f"{rtf_fast:.0f}x = {rtf_fast / rtf:.1f}x the reference (runs: "
          f"{', '.join(f'{v:.0f}' for v in fast_factors)}; target >= 300x); warm start "
          f"(import numba + load the cached kernels) {warm:.2f} s wall, {warm_cpu:.2f} s CPU")


if __name__ == "__main__":
    main(sys.argv[1:])
