"""Every shipped scenario x both controllers at full length: the compiled engine gives the
reference's trajectory (to 1e-9; bit-identical in practice) and the same metrics, and the
batch runner gives the single-vehicle runner's results."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from flightcore.config import load_controller
from flightcore.params import load_vehicle
from sitl.batch import run_batch
from sitl.runner import run
from sitl.scenario import load_scenario, shipped_names
from tests.unit.test_fast_engine import assert_same_run

pytestmark = pytest.mark.slow
VEHICLE = load_vehicle()


@pytest.mark.parametrize("controller", ["default", "paper"])
@pytest.mark.parametrize("name", shipped_names())
def test_fast_equals_reference(name: str, controller: str):
    sc, cfg = load_scenario(name), load_controller(controller)
    ref = run(sc, cfg, VEHICLE)
    fast = run(sc, cfg, VEHICLE, engine="fast")
    assert_same_run(fast, ref)
    assert np.array_equal(fast.log, ref.log, equal_nan=True)


@pytest.mark.parametrize("controller", ["default", "paper"])
def test_batch_of_all_scenarios(controller: str):
    cfg = load_controller(controller)
    scs = [load_scenario(n) for n in shipped_names()]
    for sc, m in zip(scs, run_batch(scs, cfg, VEHICLE), strict=True):
        one = run(sc, cfg, VEHICLE, engine="fast")
        assert_same_run(type(one)(one.scenario, one.controller, one.log, m), one)


def _sensed_cases() -> list[tuple[str, str]]:
    """Every shipped scenario that flies on sensor models, plus the paper helix on each preset."""
    from sitl.sensors import PRESETS

    own = [(n, "") for n in shipped_names() if not load_scenario(n).sensors.is_ideal]
    return own + [("paper-nominal", s) for s in PRESETS if s != "ideal"]


@pytest.mark.parametrize(("name", "suite"), _sensed_cases())
def test_fast_equals_reference_on_sensor_models(name: str, suite: str):
    """Full length: the compiled sensor rig + estimator fly the reference's trajectory."""
    from sitl.sensors import load_suite
    from tests.unit.test_fast_sensors import assert_same_estimation

    sc, cfg = load_scenario(name), load_controller("default")
    sensors = load_suite(suite) if suite else None
    ref = run(sc, cfg, VEHICLE, sensors=sensors)
    fast = run(sc, cfg, VEHICLE, sensors=sensors, engine="fast")
    assert_same_run(fast, ref)
    assert_same_estimation(fast, ref)
