"""Sweep specs: strict parsing, seeded sampling, and scenario files that read back exactly."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from flightcore.errors import ConfigError
from sitl.disturbances import Turbulence
from sitl.scenario import load_scenario, parse_scenario, scenario_to_toml
from sitl.sweep.dists import POSITIVE, Choice, Const, Normal, Uniform, parse_dist
from sitl.sweep.sample import flight_seed, sample_flight, sample_flights
from sitl.sweep.spec import load_spec, shipped_specs

SPEC = """
[sweep]
scenarios = ["wind-hover", "paper-nominal"]
controllers = ["default", "paper"]
vehicles = 40
seed = 5

[vary.uncertainty]
mass = { uniform = [0.9, 1.1] }
inertia = { same_as = "mass" }
thrust_coeff = { normal = [1.0, 0.05], clip = [0.95, 1.05] }

[vary.wind]
speed_m_s = { uniform = [1.0, 4.0] }
heading_deg = { uniform = [0.0, 360.0] }
turbulence = { choice = ["light", "moderate"] }

[[vary.disturbance]]
probability = 0.5
axis = { choice = ["x", "y", "z"] }
shape = "pulse"
start_s = { uniform = [5.0, 9.0] }
duration_s = 0.05
magnitude = { uniform = [-10.0, 10.0] }

[vary.rotor_failure]
probability = 0.25
rotor = { choice = [2, 3] }
t_s = { uniform = [2.0, 4.0] }
"""


def _spec(tmp_path: Path, text: str = SPEC, name: str = "s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return load_spec(str(path))


def test_shipped_specs_parse_and_sample() -> None:
    assert {"paper-pm10", "wind-gusts", "rotor-failure"} <= set(shipped_specs())
    for name in shipped_specs():
        spec = load_spec(name)
        assert spec.vehicles >= 1 and spec.controllers
        sample_flight(spec, 0)


def test_paper_pm10_is_the_papers_case_as_a_distribution() -> None:
    spec = load_spec("paper-pm10")
    assert [s.name for s in spec.scenarios] == ["paper-nominal"]
    factors = np.array([dict(f.scenario.uncertainty)["mass"] for f in sample_flights(spec)])
    for f in sample_flights(spec)[:20]:
        unc = dict(f.scenario.uncertainty)
        assert unc["inertia"] == unc["mass"]                  # one factor, as in the paper
    assert factors.min() >= 0.9 and factors.max() <= 1.1
    assert factors.min() < 0.92 and factors.max() > 1.08      # spans the paper's two cases


def test_sampling_is_seeded_per_flight(tmp_path: Path) -> None:
    spec = _spec(tmp_path)
    flights = sample_flights(spec)
    assert [f.index for f in flights] == list(range(40))
    # A flight depends on (seed, index) only: sampled alone or in any order, it is the same.
    assert sample_flight(spec, 17) == flights[17]
    assert len({f.seed for f in flights}) == 40
    assert all(0 <= f.seed < 2**63 and f.scenario.seed == f.seed for f in flights)
    assert flight_seed(5, 17) == flights[17].seed != flight_seed(6, 17)


def test_sampled_values_stay_in_their_distributions(tmp_path: Path) -> None:
    flights = sample_flights(_spec(tmp_path))
    bases = {f.base for f in flights}
    assert bases == {"wind-hover", "paper-nominal"}
    for f in flights:
        sc, unc = f.scenario, dict(f.scenario.uncertainty)
        assert 0.9 <= unc["mass"] <= 1.1 and unc["inertia"] == unc["mass"]
        assert 0.95 <= unc["thrust_coeff"] <= 1.05
        speed = float(np.hypot(*sc.wind_mean_ned_m_s[:2]))
        assert 1.0 - 1e-12 <= speed <= 4.0 + 1e-12 and sc.wind_mean_ned_m_s[2] == 0.0
        assert sc.turbulence in (Turbulence.LIGHT, Turbulence.MODERATE)
        base_pulses = len(load_scenario(f.base).disturbances)
        assert len(sc.disturbances) - base_pulses in (0, 1)
        for fail in sc.rotor_failures:
            assert fail.rotor in (2, 3) and 2.0 <= fail.t_s <= 4.0
    extra = [len(f.scenario.rotor_failures) for f in flights]
    assert 0 < sum(extra) < 40                                # probability 0.25 of 40


def test_sampled_scenarios_read_back_exactly(tmp_path: Path) -> None:
    specs = [_spec(tmp_path)] + [load_spec(n) for n in shipped_specs()]
    for spec in specs:
        for f in sample_flights(spec)[:10]:
            text = scenario_to_toml(f.scenario)
            assert parse_scenario(f.scenario.name, tomllib.loads(text)) == f.scenario
    # and through a file, as flightcore sim reads it
    f = sample_flights(specs[0])[3]
    path = tmp_path / f"{f.scenario.name}.toml"
    path.write_text(scenario_to_toml(f.scenario))
    assert load_scenario(str(path)) == f.scenario


def test_distribution_forms() -> None:
    rng = np.random.default_rng(1)
    assert parse_dist(1.5, "k", POSITIVE) == Const(1.5)
    assert parse_dist({"uniform": [1, 2]}, "k", POSITIVE) == Uniform(1.0, 2.0)
    n = parse_dist({"normal": [1.0, 10.0], "clip": [0.5, 1.5]}, "k", POSITIVE)
    assert isinstance(n, Normal)
    assert all(0.5 <= n.draw(rng) <= 1.5 for _ in range(200))
    c = parse_dist({"choice": [1, 2]}, "k", POSITIVE)
    assert isinstance(c, Choice) and {c.draw(rng) for _ in range(50)} == {1.0, 2.0}


@pytest.mark.parametrize(("raw", "message"), [
    ({"uniform": [0.0, 1.1]}, "must lie in a number > 0"),
    ({"uniform": [1.2, 1.1]}, "low <= high"),
    ({"normal": [1.0, 0.1]}, "needs clip"),
    ({"normal": [1.0, -0.1], "clip": [0.5, 1.5]}, "sd >= 0"),
    ({"gamma": [1.0, 2.0]}, "unknown distribution 'gamma'"),
    ({"uniform": [1.0]}, "list of 2 finite numbers"),
    ({"choice": []}, "non-empty list"),
    ("heavy", "is not a number > 0"),
    (float("nan"), "is not a number > 0"),
])
def test_bad_distributions_name_the_key(raw: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as exc:
        parse_dist(raw, "f.toml: [vary.uncertainty] mass", POSITIVE)
    assert "f.toml: [vary.uncertainty] mass" in str(exc.value)


@pytest.mark.parametrize(("edit", "message"), [
    (("vehicles = 40", "vehicles = 0"), r"\[sweep\] vehicles must be an integer >= 1"),
    (("seed = 5", "seed = -1"), r"\[sweep\] seed must be an integer in"),
    (("vehicles = 40", "vehicles = 40\nvehicels = 3"), r"\[sweep\]: unknown key\(s\): vehicels"),
    (('"wind-hover", ', '"no-such", '), r"\[sweep\] scenarios: unknown scenario 'no-such'"),
    (('controllers = ["default", "paper"]', 'controllers = ["default", "default"]'),
     "listed twice"),
    (('inertia = { same_as = "mass" }', 'inertia = { same_as = "drag" }'),
     r"\[vary.uncertainty\] inertia: same_as"),
    (("thrust_coeff =", "thrust ="), r"\[vary.uncertainty\]: unknown key\(s\): thrust"),
    (("duration_s = 0.05", "duration_s = 0.0"), "a pulse needs duration_s > 0"),
    (("probability = 0.25", "probability = 1.5"),
     r"\[vary.rotor_failure\] probability must be a probability"),
    (("rotor = { choice = [2, 3] }", "rotor = { choice = [2, 5] }"),
     r"\[vary.rotor_failure\] rotor: choice option\(s\) \[5\]"),
    (('shape = "pulse"', 'shape = "sine"'), r"\[\[vary.disturbance\]\] #1 shape: 'sine'"),
    (("speed_m_s = { uniform = [1.0, 4.0] }", "down_m_s = 1.0"),
     r"\[vary.wind\]: heading_deg and down_m_s need speed_m_s"),
    (("[vary.wind]", "[vary.wnd]"), r"\[vary\]: unknown key\(s\): wnd"),
])
def test_bad_specs_name_file_and_key(tmp_path: Path, edit: tuple[str, str], message: str) -> None:
    assert edit[0] in SPEC
    with pytest.raises(ConfigError, match=message) as exc:
        _spec(tmp_path, SPEC.replace(edit[0], edit[1], 1), name="bad.toml")
    assert "bad.toml" in str(exc.value)


def test_missing_sweep_table_and_unknown_spec(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"missing \[sweep\] table"):
        _spec(tmp_path, "[vary]\n")
    with pytest.raises(ConfigError, match=r"unknown sweep spec 'nope'.*paper-pm10"):
        load_spec("nope")


def test_scenario_file_round_trip_of_every_field() -> None:
    from dataclasses import replace

    from sitl.disturbances import Kind, Profile, RotorFailure, Shape

    base = load_scenario("wind-hover")
    sc = replace(base, description='quotes " and \\ and\nnewline, ünïcode',
                 linear_drag_n_s_m=0.1 + 0.2, uncertainty=(("drag_coeff", 1e-3),
                                                           ("mass", 1.0000000000000002)),
                 disturbances=(Profile(Kind.TORQUE, 2, Shape.STEP, 3.0, -0.05),
                               Profile(Kind.FORCE, 0, Shape.RAMP, 1.5, 2.5, 0.7),
                               Profile(Kind.FORCE, 1, Shape.PULSE, 2.0, 1e-17, 0.05)),
                 rotor_failures=(RotorFailure(4, 7.25),), seed=2**63 - 1,
                 wind_mean_ned_m_s=(-0.0, 1e300, 3.3333333333333335))
    assert parse_scenario(sc.name, tomllib.loads(scenario_to_toml(sc))) == sc


def test_scenario_file_keeps_the_sensor_suite() -> None:
    from dataclasses import replace

    from sitl.sensors.params import load_suite

    for name in ("mocap", "gps"):
        sc = replace(load_scenario("wind-hover"), sensors=load_suite(name))
        assert parse_scenario(sc.name, tomllib.loads(scenario_to_toml(sc))) == sc
