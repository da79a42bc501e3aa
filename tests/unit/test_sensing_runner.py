"""The runner's sense -> estimate seam: ``ideal`` is bit-identical to the true-state path every
earlier number was flown on; the scenario's ``[sensors]`` section; a short flight on each
preset stays near its reference."""

from __future__ import annotations

from dataclasses import replace

import pytest

from flightcore.config import load_controller
from flightcore.errors import ConfigError
from flightcore.params import load_vehicle
from sitl.runner import run
from sitl.scenario import load_scenario, parse_scenario
from sitl.sensors import load_suite

# The ideal path must reproduce the true-state path bit for bit, compared within one run. (Stored
# sha256 digests of the logs, recorded when the sensor seam landed, stopped matching on a machine
# with a newer numpy: the last bits of its transcendental functions differ between releases, so a
# digest pins the platform as much as the code.)
CASES = [("paper-disturbance", "default"), ("paper-nominal", "default"),
         ("paper-nominal", "paper")]


@pytest.mark.slow
@pytest.mark.parametrize(("case", "controller"), CASES)
def test_ideal_is_bit_identical_to_the_true_state_path(case, controller):
    sc = replace(load_scenario(case), duration_s=25.0)
    true_state = run(sc, load_controller(controller), load_vehicle(), sensors=None)
    ideal = run(sc, load_controller(controller), load_vehicle(), sensors=load_suite("ideal"))
    assert true_state.log.tobytes() == ideal.log.tobytes()
    for r in (true_state, ideal):
        assert r.estimation is None and r.sensors == "ideal"


@pytest.mark.slow
@pytest.mark.parametrize(("suite", "rmse_m", "est_m"), [("mocap", 0.005, 0.002),
                                                        ("gps", 0.10, 0.08)])
def test_short_flight_on_each_preset(suite, rmse_m, est_m):
    sc = replace(load_scenario("paper-nominal"), duration_s=15.0)
    r = run(sc, load_controller("default"), load_vehicle(), sensors=load_suite(suite))
    assert r.metrics.exit_status == "ok"
    assert r.metrics.rmse_m < rmse_m
    assert r.estimation is not None and r.estimation.pos_rmse_m < est_m
    assert r.to_json()["sensors"] == suite and r.est_log is not None


@pytest.mark.slow
def test_same_seed_same_flight():
    sc = replace(load_scenario("paper-nominal"), duration_s=3.0)
    a = run(sc, load_controller("default"), load_vehicle(), sensors=load_suite("gps"))
    b = run(sc, load_controller("default"), load_vehicle(), sensors=load_suite("gps"))
    assert (a.log == b.log).all()
    c = run(replace(sc, seed=9), load_controller("default"), load_vehicle(),
            sensors=load_suite("gps"))
    assert not (a.log == c.log).all()


def test_scenario_sensors_section_with_overrides():
    sc = parse_scenario("s", {"scenario": {"duration_s": 5.0},
                              "sensors": {"suite": "gps", "gps": {"outages_s": [[1, 2]]}}})
    assert sc.sensors.name == "gps" and sc.sensors.gps.outages_s == ((1.0, 2.0),)
    assert parse_scenario("s", {"scenario": {"duration_s": 5.0}}).sensors.is_ideal
    with pytest.raises(ConfigError, match="sensors"):
        parse_scenario("s", {"scenario": {"duration_s": 5.0}, "sensors": {"suite": "radar"}})
    with pytest.raises(ConfigError, match="unknown key"):
        parse_scenario("s", {"scenario": {"duration_s": 5.0}, "sensors": {"bogus": 1}})


@pytest.mark.slow
@pytest.mark.parametrize("suite", ["mocap", "gps"])
def test_nees_consistent_over_the_50_s_helix(suite):
    # The filter's position+velocity NEES (6 dof) over the paper helix: its mean inside the
    # two-sided 95 % chi-square bounds (samples 1 s apart), ~95 % of samples inside the
    # per-sample bounds; and the tracking targets of the issue.
    r = run(load_scenario("paper-nominal"), load_controller("default"), load_vehicle(),
            sensors=load_suite(suite))
    e = r.estimation
    assert e is not None and e.consistent, e
    assert 0.85 < e.nees_in_bounds <= 1.0
    if suite == "mocap":
        assert r.metrics.rmse_m <= 0.005 and r.metrics.max_error_m <= 0.02
    else:
        assert r.metrics.rmse_m <= 0.10
