"""The compiled plant and cascade objects for a real-time loop against Plant and Cascade."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("numba")

from flightcore.cascade import Cascade
from flightcore.config import load_controller
from flightcore.errors import ConfigError
from flightcore.fast.cascade import FastCascade
from flightcore.frames import euler_to_quat
from flightcore.params import load_vehicle
from flightcore.stages import AttitudeTarget, PositionTarget
from sitl.dynamics import NO_EXO, hover_rotors, rest_state
from sitl.fast.realtime import FastPlant
from sitl.integrators import Integrator
from sitl.plant import ExitStatus, Plant
from sitl.runner import estimate

VEHICLE = load_vehicle()
DT = 1e-3


def test_plant_steps_take_off_fly_and_land_identically():
    """From the ground: spin up, lift off, fly with a force and wind, cut the rotors, land."""
    ref, fast = Plant(VEHICLE, rest_state()), FastPlant(VEHICLE, rest_state())
    rng = np.random.default_rng(4)
    wh = VEHICLE.hover_omega_rad_s
    seen = 0
    for k in range(3000):
        level = 1.1 if k < 1500 else 0.0
        cmd = tuple(float(v) for v in wh * level + rng.normal(0.0, 5.0, 4))
        w = NO_EXO if k % 3 else (0.5, -0.2, 0.0, 1e-3, 0.0, 0.0, 2.0, 0.0, 0.0, 1, 1, 1, 1)
        assert fast.step(cmd, w, DT) is ref.step(cmd, w, DT)
        assert fast.x == ref.x and fast.omega == ref.omega and fast.landed == ref.landed
        assert fast.specific_force_frd(w) == ref.specific_force_frd(w)
        assert fast.accel_frd(w) == ref.accel_frd(w) and fast.rate_frd() == ref.rate_frd()
        seen += ref.contact_accel_ned != (0.0, 0.0, 0.0)
    assert ref.landed and ref.status is ExitStatus.GROUND_CRASH      # it fell from the sky
    assert seen > 0                        # the ground's push on the IMU is compared too


def test_advance_is_n_steps():
    x0 = rest_state(pos_ned_m=(0.0, 0.0, -3.0))
    ref, fast = Plant(VEHICLE, x0, hover_rotors(VEHICLE)), FastPlant(VEHICLE, x0,
                                                                     hover_rotors(VEHICLE))
    cmd = (400.0, 420.0, 400.0, 380.0)
    for _ in range(4):
        ref.step(cmd, NO_EXO, DT)
    assert fast.advance(cmd, NO_EXO, DT, 4) == (ExitStatus.OK, 4)
    assert fast.x == ref.x and fast.omega == ref.omega


def test_advance_stops_at_a_failure():
    fast = FastPlant(VEHICLE, (0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, math.nan))
    status, steps = fast.advance((0.0,) * 4, NO_EXO, DT, 10)
    assert status is ExitStatus.NAN and steps == 1


def test_plant_rk4_only():
    with pytest.raises(ConfigError, match="RK4"):
        FastPlant(VEHICLE, integrator=Integrator.EULER)


TARGETS = [
    PositionTarget((1.0, -0.5, -2.0), (0.3, 0.0, -0.1), (0.0, 0.2, 0.0), (0.0, 0.0, 0.1), 0.3,
                   0.05),
    PositionTarget((1.0, -0.5, -2.0)),                                   # position only
    PositionTarget(None, (0.5, 0.5, 0.0), yaw_rate_rad_s=0.2),          # velocity only
    PositionTarget((30.0, 0.0, -2.0), yaw_rad=1.0),                     # large error, clamps
    PositionTarget(None, None, (0.0, 0.0, 0.0)),                        # acceleration only
]


@pytest.mark.parametrize("controller", ["default", "paper"])
def test_cascade_steps_identically(controller: str):
    cfg = load_controller(controller)
    ref, fast = Cascade(cfg, VEHICLE), FastCascade(cfg, VEHICLE)
    x0 = rest_state(pos_ned_m=(0.0, 0.0, -2.0))
    plant = Plant(VEHICLE, x0, hover_rotors(VEHICLE))
    t = 0.0
    for k in range(1500):
        t = k * DT
        if k % 2 == 0:
            est = estimate(plant.x, plant.omega, plant.specific_force_frd())
            if k % 10 == 0:
                target = TARGETS[(k // 300) % len(TARGETS)]
                dt = None if k % 30 else 0.013
                assert fast.position_step(target, est, t, dt) == \
                    ref.position_step(target, est, t, dt)
                assert fast.memory == ref.memory
            if k == 700:
                att = AttitudeTarget(euler_to_quat(0.1, -0.1, 0.2), (0.1, 0.0, 0.0), 8.0, t)
                ref.set_attitude_target(att)
                fast.set_attitude_target(att)
            if k == 900:
                att = AttitudeTarget(None, (0.0, 0.3, 0.0), 7.0, t)           # rates only
                ref.set_attitude_target(att)
                fast.set_attitude_target(att)
            if k == 1100:
                ref.reset()
                fast.reset()
            if k == 1200:
                new = cfg.with_values(kp_roll=cfg.kp_roll * 1.5)
                ref.redesign(new)
                fast.redesign(new)
            assert fast.attitude_step(est, t) == ref.attitude_step(est, t)
            assert fast.saturated == ref.saturated
            assert fast.att_target == ref.att_target
        plant.step(ref.rotor_cmd, NO_EXO, DT)
    assert fast.config == ref.config
