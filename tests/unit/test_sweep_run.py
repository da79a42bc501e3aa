"""Sweeps flown in this process: chunking never changes a result; aggregation and worst cases."""

from __future__ import annotations

import io
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sitl.results import Metrics
from sitl.scenario import load_scenario
from sitl.sweep.aggregate import (
    METRIC_COLUMNS,
    WALL_CLOCK_FIELDS,
    Distribution,
    result_columns,
    summarize,
)
from sitl.sweep.campaign import run_sweep
from sitl.sweep.chunks import FlightResult, make_chunks, run_chunk
from sitl.sweep.spec import load_spec
from tools.sweep_cli import Progress

SHORT = """[scenario]
duration_s = 2.0
trajectory = "hover"
metrics_from_s = 0.5
initial_pos_ned_m = [0.0, 0.0, -2.0]
"""
SPEC = """[sweep]
scenarios = ["short.toml"]
controllers = ["default", "paper"]
vehicles = 5
seed = 11
chunk_size = 2

[vary.uncertainty]
mass = { uniform = [0.9, 1.1] }

[vary.wind]
speed_m_s = { uniform = [0.0, 3.0] }
heading_deg = { uniform = [0.0, 360.0] }
turbulence = "light"

[[vary.disturbance]]
axis = { choice = ["x", "y"] }
shape = "pulse"
start_s = { uniform = [0.6, 1.2] }
duration_s = 0.05
magnitude = { uniform = [-8.0, 8.0] }
"""


def _spec(tmp_path: Path):
    (tmp_path / "short.toml").write_text(SHORT)
    (tmp_path / "tiny.toml").write_text(SPEC)
    return load_spec(str(tmp_path / "tiny.toml"))


def deterministic(results: tuple[FlightResult, ...] | list[FlightResult]) -> list[tuple]:
    """Everything but the wall clock, floats as their bytes (NaN compares equal to NaN)."""
    rows = []
    for r in results:
        m = r.metrics
        vals = [getattr(m, k) for k in METRIC_COLUMNS if k != "exit_status"]
        rows.append((r.index, r.seed, r.controller, r.scenario, m.exit_status,
                     np.array(vals, dtype=float).tobytes(), m.pulses))
    return rows


def test_base_scenario_path_is_relative_to_the_spec(tmp_path: Path) -> None:
    spec = _spec(tmp_path)
    assert spec.scenarios[0] == load_scenario(str(tmp_path / "short.toml"))


@pytest.mark.slow
def test_every_flight_once_in_order_whatever_the_chunk_size(tmp_path: Path) -> None:
    spec = _spec(tmp_path)
    a = run_sweep(spec, workers=0, engine="reference")
    b = run_sweep(replace(spec, chunk_size=5), workers=0, engine="reference")
    assert a.chunks == 6 and b.chunks == 2
    assert [(r.controller, r.index) for r in a.results] == [
        (c, i) for c in ("default", "paper") for i in range(5)]
    assert deterministic(a.results) == deterministic(b.results)
    assert all(r.metrics.sim_time_s > 0 for r in a.results)


def test_a_chunk_is_pure(tmp_path: Path) -> None:
    from flightcore.config import load_controller
    from flightcore.params import load_vehicle
    from sitl.sweep.sample import sample_flights

    spec = _spec(tmp_path)
    chunks = make_chunks(sample_flights(spec), ["default"], {"default": load_controller()},
                         load_vehicle(), chunk_size=3, engine="reference")
    assert [len(c.flights) for c in chunks] == [3, 2]
    assert deterministic(run_chunk(chunks[1])) == deterministic(run_chunk(chunks[1]))


def _result(i: int, controller: str, status: str, max_err: float) -> FlightResult:
    m = Metrics(rmse_m=max_err / 3, max_error_m=max_err, rmse_all_m=max_err / 2,
                max_tilt_deg=5.0, saturation_s=0.0, sim_time_s=1.0, wall_time_s=0.1,
                realtime_factor=10.0, exit_status=status, pulses=((1.0, 0.2, 0.5),))
    return FlightResult(i, 100 + i, "base", controller, load_scenario("paper-nominal"), m)


def test_summary_distributions_failures_and_worst() -> None:
    rs = [_result(i, "default", "ok", 0.001 * (i + 1)) for i in range(100)]
    rs += [_result(100, "default", "over-tilt", 0.5), _result(101, "default", "nan", math.nan)]
    (s,) = summarize(rs, ["default"], worst=3)
    assert s.flights == 102 and dict(s.exit_status) == {"ok": 100, "over-tilt": 1, "nan": 1}
    assert s.failure_rate == 2 / 102
    assert s.max_error_m.n == 100 and s.max_error_m.max == 0.1
    assert s.max_error_m.p50 == np.percentile(np.arange(1, 101) * 0.001, 50)
    assert s.max_error_m.p95 <= s.max_error_m.p99 <= s.max_error_m.max
    assert [r.index for r in s.worst] == [101, 100, 99]       # failures first, then max error


def test_distribution_of_nothing_is_nan() -> None:
    d = Distribution.of(np.array([math.nan]))
    assert d.n == 0 and math.isnan(d.p50) and math.isnan(d.max)


def test_result_columns_leave_out_the_wall_clock() -> None:
    cols = result_columns([_result(0, "paper", "ok", 0.01)])
    assert not (WALL_CLOCK_FIELDS & set(cols))
    assert {"flight", "seed", "controller", "scenario", "mass", "rmse_m", "max_error_m",
            "exit_status", "pulse_peak_max_m"} <= set(cols)
    assert cols["pulse_peak_max_m"] == [0.2] and cols["mass"] == [1.0]


def test_progress_bar_without_a_terminal() -> None:
    out = io.StringIO()
    bar = Progress(20, stream=out)
    for _ in range(10):
        bar(2)
    lines = out.getvalue().splitlines()
    assert len(lines) == 10 and lines[-1].startswith("[" + "#" * 30 + "] 20/20 flights")
