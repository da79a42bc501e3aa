"""The runner's sense -> estimate seam: ``ideal`` is bit-identical to the true-state path every
earlier number was flown on; the scenario's ``[sensors]`` section; a short flight on each
preset stays near its reference."""

from __future__ import annotations

import hashlib
from dataclasses import replace

import pytest

from flightcore.config import load_controller
from flightcore.errors import ConfigError
from flightcore.params import load_vehicle
from sitl.runner import run
from sitl.scenario import load_scenario, parse_scenario
from sitl.sensors import load_suite

# sha256 of RunResult.log for 25 s of each case, measured on the runner before the sensor seam
# existed (commit 1c464f9). The ideal path must reproduce them bit for bit.
GOLDEN = {
    ("paper-nominal", "default"):
        "bcc3d432f31d288356f3b70c0fb9ef2d954d54a6a2bc66562a6b00274ba064f4",
    ("paper-nominal", "paper"):
        "abf9fdbb11c36d34df4921da174a531c57dadae90936fbd67d6076e332013df2",
    ("paper-disturbance", "default"):
        "6265baf41731eb3ae88cca30c3296541a9a59fb5736a48d1498070058d0ad9de",
}


@pytest.mark.parametrize(("case", "controller"), sorted(GOLDEN))
def test_ideal_is_bit_identical_to_the_true_state_path(case, controller):
    sc = replace(load_scenario(case), duration_s=25.0)
    for sensors in (None, load_suite("ideal")):
        r = run(sc, load_controller(controller), load_vehicle(), sensors=sensors)
        assert hashlib.sha256(r.log.tobytes()).hexdigest() == GOLDEN[(case, controller)]
        assert r.estimation is None and r.sensors == "ideal"


@pytest.mark.parametrize(("suite", "rmse_m", "est_m"), [("mocap", 0.005, 0.002),
                                                        ("gps", 0.10, 0.08)])
def test_short_flight_on_each_preset(suite, rmse_m, est_m):
    sc = replace(load_scenario("paper-nominal"), duration_s=15.0)
    r = run(sc, load_controller("default"), load_vehicle(), sensors=load_suite(suite))
    assert r.metrics.exit_status == "ok"
    assert r.metrics.rmse_m < rmse_m
    assert r.estimation is not None and r.estimation.pos_rmse_m < est_m
    assert r.to_json()["sensors"] == suite and r.est_log is not None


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
