"""The sweep's ``flight = "recovery"`` hook: sitl.recovery.fly per sampled flight, the nominal
cascade beside it, and the issue's figures (success, detection, false detections)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from flightcore.errors import ConfigError
from sitl.recovery import RecoveryResult
from sitl.sweep.aggregate import result_columns, summarize
from sitl.sweep.campaign import run_sweep
from sitl.sweep.recovery_hook import RecoveryPair, format_summary, recovery_summary
from sitl.sweep.spec import load_spec

SPEC = """[sweep]
scenarios = ["rotor-loss-hover"]
controllers = ["default"]
flight = "recovery"
vehicles = 1
seed = 5

[vary.rotor_failure]
rotor = { choice = [2] }
t_s = { uniform = [1.0, 1.5] }
"""


def result(rotor: int, delay: float | None, *, ok: bool = True, false: bool = False
           ) -> RecoveryResult:
    return RecoveryResult("ok" if ok else "over-tilt", rotor, rotor if delay else 0, delay, false,
                          ok, 0.3 if ok else math.nan, 0.8 if ok else math.nan, 50.0, 9.0)


def test_shipped_rotor_loss_spec_uses_the_recovery_hook() -> None:
    spec = load_spec("rotor-loss")
    assert spec.flight == "recovery" and spec.rotor_failure is not None
    assert {s.trajectory_name for s in spec.scenarios} == {"hover", "paper-helix", "line"}


def test_unknown_flight_hook_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "s.toml").write_text(SPEC.replace('"recovery"', '"parachute"'))
    with pytest.raises(ConfigError, match="flight must be one of run, recovery"):
        load_spec(str(tmp_path / "s.toml"))


def test_summary_counts_success_detection_and_false_detections() -> None:
    pairs = [RecoveryPair(result(1, 0.03), result(1, 0.03, ok=False)),
             RecoveryPair(result(2, 0.05), result(2, 0.05, ok=False)),
             RecoveryPair(result(3, None, ok=False), result(3, None, ok=False)),
             RecoveryPair(result(0, None, false=True), None)]              # no failure
    s = recovery_summary(pairs)
    assert (s.failure_flights, s.nominal_flights) == (3, 1)
    assert s.success_rate == pytest.approx(2 / 3)
    assert s.detect_max_s == pytest.approx(0.05) and s.missed == 1
    assert s.false_detections == 1
    assert s.nominal_success_rate == 0.0 and dict(s.nominal_exits) == {"over-tilt": 3}
    assert "66.7 % of 3 failure flights" in format_summary(s, "default")[0]
    assert s.to_json()["nominal_exits"] == {"over-tilt": 3}


@pytest.mark.slow
def test_a_recovery_sweep_flight_recovers_and_the_nominal_cascade_does_not(tmp_path: Path
                                                                            ) -> None:
    (tmp_path / "s.toml").write_text(SPEC)
    spec = load_spec(str(tmp_path / "s.toml"))
    run = run_sweep(spec, workers=0, engine="reference")
    (s,) = summarize(run.results, spec.controllers, 1)
    assert s.recovery is not None
    assert s.recovery.failure_flights == 1 and s.recovery.success_rate == 1.0
    assert s.recovery.detect_p95_s <= 0.2 and s.recovery.false_detections == 0
    assert s.recovery.nominal_success_rate == 0.0
    cols = result_columns(run.results)
    assert cols["recovered"] == [True] and cols["detected_rotor"] == [2]
    assert cols["nominal_status"][0] in ("over-tilt", "ground-crash")
