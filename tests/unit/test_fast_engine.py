"""The compiled engine against the plain-Python reference, on short flights.

The kernels repeat the reference operation for operation and call the same libm functions, so
the logs are expected bit-identical; the contract checked is 1e-9. The full shipped scenarios
at their full length are in tests/integration/test_fast_scenarios.py.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("numba")

from flightcore.config import load_controller
from flightcore.errors import ConfigError
from flightcore.fast.kernels import pyhypot, pysquare
from flightcore.params import load_vehicle
from sitl import batch
from sitl.fast import engine as fast_engine
from sitl.runner import resolve_engine, run
from sitl.scenario import load_scenario, parse_scenario, shipped_names

CONTROLLERS = ("default", "paper")
VEHICLE = load_vehicle()

# Everything the exogenous input can hold, early enough for a short flight: force pulses on two
# axes (the pulse metrics), a torque step and a force ramp, turbulence with its seed, and a
# rotor failure at the end.
BUSY = parse_scenario("busy", {
    "scenario": {"duration_s": 3.0, "trajectory": "circle", "metrics_from_s": 0.5,
                 "initial_pos_ned_m": [2.0, 0.0, -2.0]},
    "disturbance": [
        {"kind": "force", "axis": "x", "shape": "pulse", "start_s": 0.5, "duration_s": 0.05,
         "magnitude": 10.0},
        {"kind": "force", "axis": "z", "shape": "pulse", "start_s": 1.2, "duration_s": 0.05,
         "magnitude": -8.0},
        {"kind": "torque", "axis": "y", "shape": "step", "start_s": 1.0, "magnitude": 0.01},
        {"kind": "force", "axis": "y", "shape": "ramp", "start_s": 0.2, "duration_s": 1.0,
         "magnitude": 1.5},
    ],
    "wind": {"mean_ned_m_s": [2.0, -1.0, 0.0], "turbulence": "moderate", "seed": 11},
    "rotor_failure": [{"rotor": 3, "t_s": 2.6}],
})


def short(name: str, seconds: float = 3.0):
    sc = load_scenario(name)
    return replace(sc, duration_s=min(seconds, sc.duration_s))


def assert_same_run(fast, ref) -> None:
    assert fast.log.shape == ref.log.shape
    np.testing.assert_allclose(fast.log, ref.log, rtol=0.0, atol=1e-9)
    fm, rm = fast.metrics, ref.metrics
    assert fm.exit_status == rm.exit_status
    assert fm.sim_time_s == rm.sim_time_s
    assert fm.saturation_s == pytest.approx(rm.saturation_s, abs=1e-12)
    for a, b in ((fm.rmse_m, rm.rmse_m), (fm.max_error_m, rm.max_error_m),
                 (fm.rmse_all_m, rm.rmse_all_m), (fm.max_tilt_deg, rm.max_tilt_deg)):
        assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-12, abs=1e-12)
    assert len(fm.pulses) == len(rm.pulses)
    for p, q in zip(fm.pulses, rm.pulses, strict=True):
        assert p == pytest.approx(q, rel=1e-12, abs=1e-12)


def test_hypot_matches_cpython():
    """stages._default_position uses math.hypot (CPython's own correctly rounded vector_norm)."""
    rng = np.random.default_rng(0)
    xy = rng.normal(size=(20000, 2)) * np.exp(rng.uniform(-40, 40, (20000, 1)))
    for x, y in xy:
        assert pyhypot(x, y) == math.hypot(x, y)
    for x, y in ((0.0, 0.0), (3.0, 4.0), (1e-310, 3e-310), (math.inf, 1.0), (-2.0, 0.0)):
        assert pyhypot(x, y) == math.hypot(x, y)
    assert math.isnan(pyhypot(math.nan, 1.0))


def test_square_matches_cpython_pow():
    for x in np.random.default_rng(1).normal(size=20000) * 700.0:
        assert pysquare(x, 2.0) == x ** 2


@pytest.mark.slow
@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("name", shipped_names())
def test_shipped_scenarios_short(name: str, controller: str):
    sc, cfg = short(name), load_controller(controller)
    assert_same_run(run(sc, cfg, VEHICLE, engine="fast"), run(sc, cfg, VEHICLE))


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_every_exogenous_input(controller: str):
    cfg = load_controller(controller)
    ref = run(BUSY, cfg, VEHICLE)
    assert_same_run(run(BUSY, cfg, VEHICLE, engine="fast"), ref)


def test_turbulence_chunks_do_not_change_the_flight(monkeypatch):
    """Noise is drawn chunk by chunk; a chunk of 7 ticks gives the same flight as one of 2000."""
    cfg = load_controller("default")
    whole = run(BUSY, cfg, VEHICLE, engine="fast")
    monkeypatch.setattr(fast_engine, "CHUNK_STEPS", 7)
    chunked = run(BUSY, cfg, VEHICLE, engine="fast")
    assert np.array_equal(whole.log, chunked.log)


def test_fly_away_and_trajectory_override():
    from flightcore.trajectory import Hover
    from sitl.plant import SafetyLimits

    sc, cfg = short("paper-nominal", 2.0), load_controller("default")
    far = Hover(pos_ned_m=(30.0, 0.0, -2.0), duration_s=2.0)
    limits = SafetyLimits(max_error_m=20.0)
    ref = run(sc, cfg, VEHICLE, trajectory=far, limits=limits)
    assert ref.metrics.exit_status == "fly-away"
    assert_same_run(run(sc, cfg, VEHICLE, trajectory=far, limits=limits, engine="fast"), ref)


def test_batch_equals_single_runs():
    """Per-flight results of one batch equal the single-vehicle runner's for the same inputs."""
    cfg = load_controller("default")
    scs = [short(n, 2.0) for n in shipped_names()]
    scs += [replace(BUSY, seed=s, uncertainty=(("mass", 1.0 + 0.02 * s),)) for s in range(3)]
    metrics = batch.run_batch(scs, cfg, VEHICLE)
    logs = batch.run_batch_logs(scs, cfg, VEHICLE)
    singles = [run(sc, cfg, VEHICLE, engine="fast") for sc in scs]
    assert len({r.log.tobytes() for r in logs[-3:]}) == 3          # seeds and masses differ
    for m, lg, one in zip(metrics, logs, singles, strict=True):
        assert np.array_equal(lg.log, one.log, equal_nan=True)
        assert_same_run(lg, one)
        assert_same_run(type(one)(one.scenario, one.controller, one.log, m), one)


def test_batch_reference_engine_and_empty():
    cfg = load_controller("paper")
    scs = [short("paper-nominal", 1.0)]
    ref = batch.run_batch(scs, cfg, VEHICLE, engine="reference")[0]
    fast = batch.run_batch(scs, cfg, VEHICLE)[0]
    assert fast.rmse_all_m == pytest.approx(ref.rmse_all_m, rel=1e-12)
    assert batch.run_batch([], cfg, VEHICLE) == []


def test_engine_names():
    with pytest.raises(ConfigError, match="engine"):
        resolve_engine("turbo")
    assert resolve_engine("reference").value == "reference"


def test_without_numba_the_reference_runs_with_one_warning(monkeypatch):
    import sys

    import flightcore.fast as fast

    monkeypatch.setattr(fast, "_TRIED", False)
    monkeypatch.setattr(fast, "_NUMBA", None)
    monkeypatch.setitem(sys.modules, "numba", None)          # import numba -> ImportError
    with pytest.warns(RuntimeWarning, match="reference engine"):
        assert resolve_engine("fast").value == "reference"
    sc, cfg = short("paper-nominal", 0.5), load_controller("paper")
    assert np.array_equal(run(sc, cfg, VEHICLE, engine="fast").log, run(sc, cfg, VEHICLE).log)


def test_sensor_models_fly_the_compiled_loop():
    """Sensor models + estimator run compiled too (tests/unit/test_fast_sensors.py); a batch
    mixing ideal and sensed flights gives each its single-vehicle result."""
    from sitl.sensors import load_suite

    cfg = load_controller("default")
    ideal = short("wind-hover", 1.0)
    sensed = replace(ideal, sensors=load_suite("mocap"))
    metrics = batch.run_batch([ideal, sensed], cfg, VEHICLE)
    ref = run(sensed, cfg, VEHICLE)
    assert metrics[1].rmse_all_m == pytest.approx(ref.metrics.rmse_all_m, rel=1e-12)
    assert run(sensed, cfg, VEHICLE, engine="fast").sensors == ref.sensors == "mocap"
    assert metrics[0].rmse_all_m == pytest.approx(run(ideal, cfg, VEHICLE).metrics.rmse_all_m,
                                                  rel=1e-12)
