"""Rotor loss: Monte-Carlo recovery figures, false detections, and the INDI-style pulse numbers.

``python -m bench rotorloss [--flights N] [--nominal M] [--seed S] [--no-pulse] [--json]``

* N failure flights: rotor 1..4, trajectory hover / paper helix / 5 m/s line, fault time drawn
  in the flight, plant mass, inertia and rotor constant each drawn in [0.9, 1.1], light
  turbulence with a mean wind up to 2 m/s, IMU seed: success rate (lands upright within 1 m of
  the point at <= 2 m/s, detected within 0.2 s), detection delay p50 / p95 / max; the same cases
  flown by the nominal cascade alone beside it (its success rate and exit statuses).
* M flights without a fault (half of them with 10 N x 50 ms pulses on each axis): false
  detections.
* The paper's disturbance case with ``default`` and ``default-indi`` (pulse peaks), beside the
  smallest horizontal peak any controller can reach on this airframe (``pulse_bound_mm``).

* ``--sweep N [--workers W]``: instead, the shipped sweep spec ``rotor-loss`` with N flights
  (``flightcore sweep rotor-loss``: the same figures through the sweep's recovery hook, on W
  Dask workers or in this process with 0).

Goals (issue): success >= 95 %, detection p95 <= 0.2 s, false detections 0.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections import Counter
from dataclasses import replace

import numpy as np

from flightcore.config import load_controller
from flightcore.params import VehicleParams, load_vehicle
from sitl.disturbances import Kind, Profile, RotorFailure, Shape
from sitl.recovery import FAST_LINE, RecoveryResult, fly
from sitl.runner import run
from sitl.scenario import Scenario, load_scenario

# trajectory -> (scenario file, fault window [s], trajectory override)
CASES = (("hover", "rotor-loss-hover", (1.0, 4.0), None),
         ("helix", "rotor-loss-helix", (3.0, 10.0), None),
         ("line", "rotor-loss-line", (4.0, 11.0), FAST_LINE))


def _draw(rng: np.random.Generator, i: int, fault: bool) -> tuple[str, Scenario, object, int]:
    name, sc_name, (t0, t1), traj = CASES[i % len(CASES)]
    sc = load_scenario(sc_name)
    unc = tuple((k, float(rng.uniform(0.9, 1.1))) for k in ("inertia", "mass", "thrust_coeff"))
    ang = rng.uniform(0.0, 2.0 * np.pi)
    speed = rng.uniform(0.0, 2.0)
    wind = (float(speed * np.cos(ang)), float(speed * np.sin(ang)), 0.0)
    rotor = int(rng.integers(1, 5))
    fails = (RotorFailure(rotor, float(rng.uniform(t0, t1))),) if fault else ()
    pulses: tuple[Profile, ...] = ()
    if not fault and i % 2:
        pulses = tuple(Profile(Kind.FORCE, a, Shape.PULSE, t0 + 1.0 + a, 10.0, 0.05)
                       for a in range(3))
    sc = replace(sc, uncertainty=unc, wind_mean_ned_m_s=wind, seed=int(rng.integers(1 << 30)),
                 rotor_failures=fails, disturbances=pulses)
    return name, sc, traj, int(rng.integers(1 << 30))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench rotorloss")
    ap.add_argument("--flights", type=int, default=24)
    ap.add_argument("--nominal", type=int, default=6)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-pulse", action="store_true", help="skip the paper-disturbance pair")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--sweep", type=int, default=0, metavar="N",
                    help="run the rotor-loss sweep spec with N flights instead")
    ap.add_argument("--workers", type=int, default=2, help="Dask workers for --sweep (0: here)")
    a = ap.parse_args(argv or [])
    if a.sweep:
        _sweep(a.sweep, a.workers, a.json)
        return
    V, C = load_vehicle(), load_controller("default")
    rng = np.random.default_rng(a.seed)
    wall0 = time.perf_counter()
    rec: list[RecoveryResult] = []
    nom: list[RecoveryResult] = []
    for i in range(a.flights):
        name, sc, traj, seed = _draw(rng, i, True)
        r = fly(sc, C, V, trajectory=traj, seed=seed, max_s=45.0)
        n = fly(sc, C, V, trajectory=traj, seed=seed, recover=False, max_s=20.0)
        rec.append(r)
        nom.append(n)
        if not a.json:
            print(f"  {i:3d} {name:5s} rotor {r.failed_rotor} at {sc.rotor_failures[0].t_s:5.2f} s"
                  f"  detect {_ms(r.detect_delay_s)}  land err {r.landing_error_m:5.2f} m"
                  f"  vz {r.touchdown_speed_m_s:4.2f} m/s  {r.status:12s} "
                  f"{'ok' if r.success else 'FAIL'}  | nominal: {n.status}", flush=True)
    false = 0
    for i in range(a.nominal):
        _, sc, traj, seed = _draw(rng, i, False)
        r = fly(sc, C, V, trajectory=traj, seed=seed, max_s=12.0)
        false += r.detected_rotor != 0
    delays = np.array([r.detect_delay_s for r in rec if r.detect_delay_s is not None])
    out: dict[str, object] = {
        "flights": a.flights, "seed": a.seed,
        "success_rate": sum(r.success for r in rec) / max(1, len(rec)),
        "detect_p50_s": float(np.percentile(delays, 50)) if delays.size else None,
        "detect_p95_s": float(np.percentile(delays, 95)) if delays.size else None,
        "detect_max_s": float(delays.max()) if delays.size else None,
        "missed_detections": sum(r.detect_delay_s is None for r in rec),
        "nominal_flights": a.nominal, "false_detections": false,
        "nominal_cascade_success_rate": sum(r.success for r in nom) / max(1, len(nom)),
        "nominal_cascade_exits": dict(Counter(r.status for r in nom)),
        "landing_error_max_m": max((r.landing_error_m for r in rec if r.landed), default=None),
        "touchdown_speed_max_m_s": max((r.touchdown_speed_m_s for r in rec if r.landed),
                                       default=None),
    }
    if not a.no_pulse:
        sc = load_scenario("paper-disturbance")
        for ctl in ("default", "default-indi"):
            m = run(sc, load_controller(ctl), V).metrics
            out[f"pulse_peaks_mm_{ctl}"] = [round(p[1] * 1e3, 1) for p in m.pulses]
            out[f"helix_rmse_mm_{ctl}"] = round(m.rmse_m * 1e3, 2)
        peak, tilt = pulse_bound_mm(V)
        out["pulse_bound_mm_xy"] = round(peak, 1)
        out["pulse_bound_tilt_deg"] = tilt
    out["wall_s"] = time.perf_counter() - wall0
    out["load_1min"] = os.getloadavg()[0]
    if a.json:
        print(json.dumps(out))
        return
    for k, v in out.items():
        print(f"{k:32s} {v}")


def pulse_bound_mm(params: VehicleParams, force_n: float = 10.0, duration_s: float = 0.05,
                   ) -> tuple[float, float]:
    """Smallest peak displacement [mm] any controller can reach against a horizontal force
    pulse, and the tilt [deg] it uses: it sees the pulse at once, tilts against it at the
    airframe's largest roll acceleration (one rotor at full speed, its opposite stopped) to a
    held tilt, with thrust m g / cos(tilt) capped at four rotors at full speed; no motor lag."""
    P = params
    m, g = P.mass_kg, P.gravity_m_s2
    f_rotor = P.thrust_coeff_n_s2 * P.omega_max_rad_s ** 2
    alpha = P.arm_length_m * f_rotor / P.ixx_kg_m2
    best = (math.inf, 0.0)
    dt = 1e-4
    for tilt_deg in range(10, 86, 2):
        th_max = math.radians(tilt_deg)
        x = v = th = om = t = peak = 0.0
        tilting = True
        while t < 1.5 and v >= 0.0:
            if tilting:
                om = om + alpha * dt if th < th_max - om * om / (2 * alpha) else \
                    max(0.0, om - alpha * dt)
                tilting = om > 0.0
            th += om * dt
            thrust = min(m * g / math.cos(th), 4 * f_rotor)
            v += ((force_n if t < duration_s else 0.0) - thrust * math.sin(th)) / m * dt
            x += v * dt
            t += dt
            peak = max(peak, x)
        best = min(best, (peak * 1e3, float(tilt_deg)))
    return best


def _ms(v: float | None) -> str:
    return "  none" if v is None else f"{v * 1e3:4.0f} ms"


if __name__ == "__main__":
    main()


def _sweep(vehicles: int, workers: int, as_json: bool) -> None:
    """The ``rotor-loss`` sweep spec through ``flightcore sweep``'s campaign and hook."""
    from sitl.sweep.aggregate import summarize
    from sitl.sweep.campaign import run_sweep
    from sitl.sweep.recovery_hook import format_summary
    from sitl.sweep.spec import load_spec

    spec = replace(load_spec("rotor-loss"), vehicles=vehicles)
    run = run_sweep(spec, workers=workers)
    s = summarize(run.results, spec.controllers, 0)[0]
    assert s.recovery is not None
    out = {"spec": spec.name, "vehicles": vehicles, "seed": spec.seed, "workers": workers,
           **s.recovery.to_json(), "wall_s": run.wall_s, "load_1min": os.getloadavg()[0]}
    if as_json:
        print(json.dumps(out))
        return
    print("\n".join(format_summary(s.recovery, s.controller)))
    print(f"wall {run.wall_s:.0f} s on {workers} worker(s), load {out['load_1min']:.1f}")
