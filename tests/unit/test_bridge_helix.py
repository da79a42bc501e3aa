"""The paper helix flown through MAVLink setpoints (50 Hz, position + velocity + acceleration
feed-forward) in lockstep tracks like the offline loop: the vehicle extrapolates between
setpoints and estimates the jerk from successive accelerations."""

from __future__ import annotations

import dataclasses
import math

import pytest

from bridge.lockstep import Lockstep
from bridge.vehicle import VehicleSetup
from flightcore.config import load_controller
from flightcore.params import load_vehicle
from flightcore.trajectory import Shifted, builtin
from sitl.runner import run
from sitl.scenario import load_scenario

DURATION_S = 25.0
FROM_S = 5.0


@pytest.mark.slow
def test_helix_over_mavlink_within_twice_offline() -> None:
    nominal = load_vehicle()
    cfg = load_controller("default")
    sc = dataclasses.replace(load_scenario("paper-nominal"), duration_s=DURATION_S)
    offline = run(sc, cfg, nominal).metrics.rmse_m

    sim = Lockstep(VehicleSetup(cfg, sc.vehicle(nominal), plant=sc.plant_params(nominal)))
    v = sim.vehicle
    sim.position_target(pos=(0.0, 0.0, -2.0))
    sim.command(176, 1, 6, 0)
    sim.command(400, 1)
    for _ in range(100):
        sim.position_target(pos=(0.0, 0.0, -2.0))
        sim.run(0.05)
    helix = builtin("paper-helix")
    p0 = helix(0.0).pos_ned_m
    traj = Shifted(helix, (-p0[0], -p0[1], -2.0 - p0[2]), 0.0)
    t0 = v.t
    sq: list[float] = []
    ticks = round(0.02 * v.config.attitude_hz)
    for i in range(round(DURATION_S * 50)):
        r = traj(i * 0.02)
        sim.position_target(pos=r.pos_ned_m, vel=r.vel_ned_m_s, acc=r.acc_ned_m_s2,
                            yaw=r.yaw_rad, type_mask=0x0800)
        for _ in range(ticks):
            v.tick()
            te = v.t - t0
            if te >= FROM_S:
                x = v.plant.x
                sq.append(math.dist((x[0], x[2], x[4]), traj(te).pos_ned_m) ** 2)
        v.outbox.clear()
    rmse = math.sqrt(sum(sq) / len(sq))
    assert v.mode.name == "OFFBOARD"
    print(f"helix over MAVLink (lockstep): {rmse * 1e3:.2f} mm, offline {offline * 1e3:.2f} mm")
    assert rmse <= 2.0 * offline, (rmse, offline)
