"""The compiled sensor rig and estimator (``sitl.fast.sensed``): on short flights the fast
engine gives the reference loop's trajectory and estimation log (to 1e-9; bit-identical
trajectories in practice), alone and in a batch, on every sensor model and estimator branch
(delayed fusion horizon, GPS outage, vibration, scale errors, baro drift, mocap latency)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("numba")

from flightcore.config import load_controller
from flightcore.params import load_vehicle
from sitl import batch
from sitl.runner import run
from sitl.scenario import load_scenario
from sitl.sensors import load_suite
from tests.unit.test_fast_engine import assert_same_run

VEHICLE = load_vehicle()
ROUGH = {"gps": {"outages_s": [[0.6, 1.4]]},
         "imu": {"vibration_accel_m_s2": 0.3, "vibration_gyro_rad_s": 0.01,
                 "gyro_scale_error": 0.01, "accel_scale_error": 0.01},
         "baro": {"drift_rw_pa_rts": 0.5}}


def short(name: str, seconds: float, **kw):
    return replace(load_scenario(name), duration_s=seconds, **kw)


def assert_same_estimation(fast, ref) -> None:
    assert fast.sensors == ref.sensors
    assert fast.est_log.shape == ref.est_log.shape
    np.testing.assert_allclose(fast.est_log, ref.est_log, rtol=1e-9, atol=1e-9)
    for f in ("pos_rmse_m", "pos_max_m", "vel_rmse_m_s", "att_rmse_deg", "nees_mean",
              "nees_in_bounds", "pos_valid_frac"):
        a, b = getattr(fast.estimation, f), getattr(ref.estimation, f)
        assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-9, abs=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize(("suite", "overrides"), [("mocap", None), ("gps", None),
                                                   ("gps", ROUGH),
                                                   ("mocap", {"mocap": {"latency_s": 0.012}})])
def test_fast_equals_reference_on_sensor_models(suite: str, overrides):
    sc = short("paper-nominal", 2.0, metrics_from_s=0.5)
    sensors = load_suite(suite, overrides)
    cfg = load_controller("default")
    ref = run(sc, cfg, VEHICLE, sensors=sensors)
    fast = run(sc, cfg, VEHICLE, sensors=sensors, engine="fast")
    assert_same_run(fast, ref)
    assert_same_estimation(fast, ref)


def test_paper_cascade_on_gps_with_wind():
    sc = short("wind-hover", 1.5, sensors=load_suite("gps"), metrics_from_s=0.5)
    cfg = load_controller("paper")
    ref, fast = run(sc, cfg, VEHICLE), run(sc, cfg, VEHICLE, engine="fast")
    assert_same_run(fast, ref)
    assert_same_estimation(fast, ref)


def test_batch_on_sensor_models_equals_single_runs():
    cfg = load_controller("default")
    base = short("paper-nominal", 1.0, metrics_from_s=0.2)
    scs = [base, replace(base, sensors=load_suite("mocap")),
           replace(base, sensors=load_suite("gps"), seed=7),
           replace(base, sensors=load_suite("gps", ROUGH), uncertainty=(("mass", 1.1),))]
    ones = [run(sc, cfg, VEHICLE, engine="fast") for sc in scs]
    for m, one in zip(batch.run_batch(scs, cfg, VEHICLE), ones, strict=True):
        assert m.exit_status == one.metrics.exit_status
        assert m.rmse_all_m == pytest.approx(one.metrics.rmse_all_m, rel=1e-12)
        assert m.max_error_m == pytest.approx(one.metrics.max_error_m, rel=1e-12)
    for r, one in zip(batch.run_batch_logs(scs, cfg, VEHICLE), ones, strict=True):
        assert np.array_equal(r.log, one.log, equal_nan=True)
        assert r.sensors == one.sensors
        if one.est_log is not None:
            assert np.array_equal(r.est_log, one.est_log, equal_nan=True)
