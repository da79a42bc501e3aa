"""The measured-acceleration (INDI-style) outer loop, ``accel_feedback_tau_s``: off by default,
and with it a 10 N x 50 ms vertical pulse in hover moves the vehicle much less."""

from __future__ import annotations

from dataclasses import replace

import pytest

from flightcore.config import load_controller
from flightcore.params import load_vehicle
from sitl.disturbances import Kind, Profile, Shape
from sitl.runner import run
from sitl.scenario import load_scenario

V = load_vehicle()


def _peak(controller: str) -> float:
    sc = replace(load_scenario("wind-hover"), duration_s=4.0, wind_mean_ned_m_s=(0.0, 0.0, 0.0),
                 disturbances=(Profile(Kind.FORCE, 2, Shape.PULSE, 2.0, 10.0, 0.05),))
    return run(sc, load_controller(controller), V).metrics.pulses[0][1]


def test_off_by_default_on_in_default_indi() -> None:
    assert load_controller("default").accel_feedback_tau_s == 0.0
    assert load_controller("default-indi").accel_feedback_tau_s > 0.0


@pytest.mark.slow
def test_vertical_pulse_peak_cut_by_the_measured_acceleration() -> None:
    plain, indi = _peak("default"), _peak("default-indi")
    assert indi < 0.5 * plain, (plain, indi)
