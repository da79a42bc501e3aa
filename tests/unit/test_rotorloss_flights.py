"""Lockstep flights with a rotor lost: hover, the paper helix and a 5 m/s line, each rotor, with
the +-10 % plant and light wind of the rotor-loss scenarios. Detected from the IMU within
0.2 s, the vehicle lands upright within 1 m of the point at <= 2 m/s; the nominal cascade alone
loses it. No detection in nominal flight or under the paper's 10 N pulse."""

from __future__ import annotations

from dataclasses import replace

import pytest

from flightcore.config import load_controller
from flightcore.params import load_vehicle
from sitl.disturbances import Kind, Profile, RotorFailure, Shape
from sitl.recovery import FAST_LINE, LandAt, fly
from sitl.scenario import load_scenario

V = load_vehicle()
C = load_controller("default")
# (scenario, fault time [s], trajectory override)
CASES = {"hover": ("rotor-loss-hover", 2.0, None), "helix": ("rotor-loss-helix", 6.0, None),
         "line": ("rotor-loss-line", 7.5, FAST_LINE)}


def _case(name: str, rotor: int, t_fault: float | None = None):
    sc_name, t_s, traj = CASES[name]
    sc = load_scenario(sc_name)
    return replace(sc, rotor_failures=(RotorFailure(rotor, t_fault or t_s),)), traj


@pytest.mark.slow
@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
@pytest.mark.parametrize("name", ["hover", "helix", "line"])
def test_detected_recovered_and_landed(name: str, rotor: int) -> None:
    sc, traj = _case(name, rotor)
    r = fly(sc, C, V, trajectory=traj, seed=rotor, max_s=40.0)
    assert r.detected_rotor == rotor and not r.false_detection
    assert r.detect_delay_s is not None and r.detect_delay_s <= 0.2
    assert r.status == "ok" and r.landed
    assert r.landing_error_m <= 1.0 and r.touchdown_speed_m_s <= 2.0
    assert r.success


@pytest.mark.slow
def test_lands_at_home_or_an_offboard_point() -> None:
    sc, _ = _case("hover", 1)
    home = fly(sc, C, V, land_at=LandAt.HOME, seed=1)
    point = fly(sc, C, V, land_at=LandAt.POINT, land_point_ne_m=(2.0, -1.0), seed=1, max_s=40.0)
    assert home.success and point.success


@pytest.mark.slow
@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
def test_nominal_cascade_alone_loses_the_vehicle(rotor: int) -> None:
    sc, _ = _case("hover", rotor)
    r = fly(sc, C, V, recover=False, seed=rotor, max_s=8.0)
    assert r.detected_rotor == rotor                 # it is seen, but nothing is done
    assert r.status in ("over-tilt", "ground-crash") and not r.landed


@pytest.mark.slow
def test_no_detection_in_nominal_flight_or_under_a_force_pulse() -> None:
    helix = replace(load_scenario("rotor-loss-helix"), rotor_failures=())
    assert fly(helix, C, V, max_s=12.0).detected_rotor == 0
    pulses = tuple(Profile(Kind.FORCE, axis, Shape.PULSE, 3.0 + axis, 10.0, 0.05)
                   for axis in range(3))
    hover = replace(load_scenario("rotor-loss-hover"), rotor_failures=(), disturbances=pulses)
    assert fly(hover, C, V, max_s=7.0).detected_rotor == 0
