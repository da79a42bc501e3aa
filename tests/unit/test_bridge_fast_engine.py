"""The vehicle on the compiled plant + cascade (``flightcore sitl --engine fast``) flies the
same flight as on the reference engine: arm, take off, offboard square, land, crash reset."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("numba")

from bridge.lockstep import Lockstep
from bridge.modes import FlightMode
from bridge.topics import VehicleSetup
from flightcore.config import load_controller
from flightcore.fast.cascade import FastCascade
from flightcore.params import load_vehicle
from sitl.fast.realtime import FastPlant

ARM, TAKEOFF, LAND, SET_MODE = 400, 22, 21, 176
NAN = math.nan


def fly(engine: str) -> tuple[Lockstep, list[tuple[float, ...]]]:
    sim = Lockstep(VehicleSetup(load_controller("default"), load_vehicle(), engine=engine))
    trace = []
    assert sim.command(ARM, 1) == 0
    assert sim.command(TAKEOFF, *[NAN] * 7) == 0
    assert sim.run_until(lambda v: v.mode is FlightMode.HOLD, 15.0)
    sim.position_target(pos=(0.0, 0.0, -2.5))
    assert sim.command(SET_MODE, 1, 6, 0) == 0
    for n, e in ((1.0, 0.0), (1.0, 1.0), (0.0, 0.0)):
        for _ in range(40):
            sim.position_target(pos=(n, e, -2.5))
            sim.run(0.05)
            est = sim.vehicle.est
            trace.append((*est.pos_ned_m, *est.euler_rad, *est.rotor_speed_rad_s))
    assert sim.command(LAND, *[NAN] * 7) == 0
    assert sim.run_until(lambda v: not v.armed, 30.0)
    trace.append(sim.vehicle.est.pos_ned_m)
    return sim, trace


@pytest.mark.slow
def test_fast_vehicle_flies_the_reference_flight():
    fast, fast_trace = fly("fast")
    ref, ref_trace = fly("reference")
    assert isinstance(fast.vehicle.sim.plant, FastPlant)
    assert isinstance(fast.vehicle.control.cascade, FastCascade)
    assert fast_trace == ref_trace                    # bit-identical
    assert fast.vehicle.k == ref.vehicle.k
