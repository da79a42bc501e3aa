"""What one control tick of the vehicle core costs, by kind of tick, and the detector's sample.

A lockstep vehicle (``bridge.lockstep.Lockstep``, the fast engine, default rates 500/100 Hz)
takes off and flies a 2 m circle in OFFBOARD with 50 Hz position setpoints; each attitude tick
is timed (thread CPU time and wall time) with a ``--sleep-us`` pause between ticks, as the
real-time loop sleeps between them (cold caches: a tight loop of ticks reads 1.5x faster).
Ticks are split by what ran in them: the position controller, the position-rate supervision
(land detector, failsafe), or neither; they never share a tick. Then the rotor-failure
detector per IMU sample: the compiled step against ``detect_step`` (the baseline, same run).

    .venv/bin/python -m bench tick                   # 10 s of flight
    .venv/bin/python -m bench tick --json --seconds 30 --sleep-us 0
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from typing import Any

from bridge.lockstep import Lockstep
from bridge.modes import FlightMode
from bridge.topics import VehicleSetup
from flightcore.config import load_controller
from flightcore.estimator.measurements import ImuSample
from flightcore.faultdetect import DetectorConfig, DetectorMemory, detect_step
from flightcore.params import load_vehicle
from flightcore.rotorloss import YAW_DAMPING_NM_S_RAD

ARM, TAKEOFF, SET_MODE = 400, 22, 176


def _pct(vals: list[float], q: float) -> float:
    s = sorted(vals)
    return s[min(len(s) - 1, max(0, math.ceil(q * len(s)) - 1))] if s else math.nan


def _stats_us(vals: list[float]) -> dict[str, float]:
    return {"n": len(vals), "p50_us": round(_pct(vals, 0.5) * 1e6, 1),
            "p99_us": round(_pct(vals, 0.99) * 1e6, 1),
            "max_us": round(max(vals) * 1e6, 1) if vals else math.nan}


def tick_costs(seconds: float, sleep_s: float) -> dict[str, Any]:
    """CPU time of each attitude tick of an OFFBOARD circle, by kind of tick."""
    airframe = replace(load_vehicle(), yaw_damping_nm_s_rad=YAW_DAMPING_NM_S_RAD)
    sim = Lockstep(VehicleSetup(load_controller("default"), airframe, engine="fast"))
    v = sim.vehicle
    if sim.command(ARM, 1) != 0 or sim.command(TAKEOFF, *[math.nan] * 7) != 0:
        raise RuntimeError("the vehicle refused to arm or take off")
    if not sim.run_until(lambda v: v.mode is FlightMode.HOLD, 20.0):
        raise RuntimeError("no HOLD after the takeoff")
    kinds: dict[str, list[float]] = {"position": [], "supervision": [], "attitude only": []}
    ran: list[str] = []
    sup, ctl = v._supervise, v._position_control

    def supervise(*args: Any) -> None:
        ran.append("supervision")
        sup(*args)

    def position(*args: Any) -> None:
        ran.append("position")
        ctl(*args)
    v._supervise, v._position_control = supervise, position          # type: ignore[method-assign]

    def setpoint() -> None:
        ang = 0.5 * v.t
        sim.position_target(pos=(2.0 * math.cos(ang) - 2.0, 2.0 * math.sin(ang), -2.5))
    setpoint()
    if sim.command(SET_MODE, 1, 6, 0) != 0:
        raise RuntimeError("OFFBOARD refused")
    wall_all, shared = [], 0
    every = v.config.attitude_hz // 50
    for k in range(int(seconds * v.config.attitude_hz)):
        if k % every == 0:
            setpoint()
        ran.clear()
        w0, c0 = time.perf_counter(), time.thread_time()
        v.tick()
        cpu, wall = time.thread_time() - c0, time.perf_counter() - w0
        if v.outbox:
            sim._collect()
        shared += len(ran) > 1
        kinds[ran[0] if ran else "attitude only"].append(cpu)
        wall_all.append(wall)
        if sleep_s > 0:
            time.sleep(sleep_s)
    everything = [c for vals in kinds.values() for c in vals]
    return {"mode": v.mode.name, "ticks": len(everything), "sleep_us": sleep_s * 1e6,
            "cpu": _stats_us(everything), "wall": _stats_us(wall_all),
            "by_kind_cpu": {k: _stats_us(vals) for k, vals in kinds.items()},
            "ticks_with_supervision_and_position": shared}


def detector_costs(samples: int = 20000) -> dict[str, float]:
    """One IMU sample of the rotor-failure detector: compiled vs ``detect_step`` [us]."""
    from flightcore.fast.faultdetect import FastDetector

    P, cfg = load_vehicle(), DetectorConfig()
    h = P.hover_omega_rad_s
    cmd = (h, h, h, h)
    imu = [ImuSample(k * 2e-3, (0.01, 0.02, 0.0), (0.0, 0.0, -P.gravity_m_s2))
           for k in range(samples)]
    fast = FastDetector(cfg, P)
    t = time.perf_counter()
    for s in imu:
        fast.step(s, cmd)
    fast_us = (time.perf_counter() - t) / samples * 1e6
    mem = DetectorMemory()
    t = time.perf_counter()
    for s in imu:
        mem = detect_step(s, cmd, mem, cfg, P)
    ref_us = (time.perf_counter() - t) / samples * 1e6
    return {"compiled_us": round(fast_us, 2), "reference_us": round(ref_us, 2),
            "speedup": round(ref_us / fast_us, 1)}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench tick", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="flight timed [s]")
    ap.add_argument("--sleep-us", type=float, default=1800.0,
                    help="pause between ticks [us] (0: back to back, hot caches)")
    ap.add_argument("--json", action="store_true", help="print one JSON document")
    args = ap.parse_args(argv or [])
    out = {"tick": tick_costs(args.seconds, args.sleep_us * 1e-6),
           "detector": detector_costs()}
    if args.json:
        print(json.dumps(out, indent=1))
        return
    t, d = out["tick"], out["detector"]
    print(f"  {t['ticks']} ticks in {t['mode']}, {t['sleep_us']:.0f} us between ticks: CPU "
          f"p50 {t['cpu']['p50_us']} us, p99 {t['cpu']['p99_us']} us, max {t['cpu']['max_us']} us")
    for kind, s in t["by_kind_cpu"].items():
        print(f"    {kind:>13}: {s['n']} ticks, CPU p50 {s['p50_us']} p99 {s['p99_us']} "
              f"max {s['max_us']} us")
    print(f"    ticks running supervision and the position controller together: "
          f"{t['ticks_with_supervision_and_position']}")
    print(f"  rotor-failure detector per sample: compiled {d['compiled_us']} us, detect_step "
          f"{d['reference_us']} us (baseline): {d['speedup']}x")
