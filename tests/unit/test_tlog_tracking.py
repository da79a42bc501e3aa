"""Tracking error against a synthetic flight with a known, injected error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tools.logs import read_tlog
from tools.logs.synth import DEFAULT_SEGMENTS, FlightTruth, write_synthetic_flight
from tools.logs.tracking import Quantity, euler_to_quat, quat_to_euler, tracking_error


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, FlightTruth]:
    path = tmp_path_factory.mktemp("tracking") / "flight.tlog"
    return path, write_synthetic_flight(path)


def _truth_at(truth_t: np.ndarray, truth_e: np.ndarray, boot_s: np.ndarray) -> np.ndarray:
    idx = np.searchsorted(truth_t, boot_s)
    assert np.allclose(truth_t[idx], boot_s)
    return truth_e[idx]


def test_position_rmse_equals_injected_per_axis_and_mode(flight: tuple[Path, FlightTruth]) -> None:
    path, truth = flight
    log = read_tlog(path)
    te = tracking_error(log)
    assert te is not None and te.sysid == 1
    pos = te.position
    assert pos is not None and pos.quantity is Quantity.POSITION
    boot = (log["LOCAL_POSITION_NED"]["time_boot_ms"].astype(np.int64) - 10_000) / 1000
    injected = _truth_at(truth.pos_t_s, truth.pos_error, boot)
    ok = np.all(np.isfinite(pos.error), axis=1)
    assert ok.sum() >= len(boot) - 1          # only a sample before the first setpoint is lost
    assert np.max(np.abs(pos.error[ok] - injected[ok])) < 1e-4
    for k, axis in enumerate(pos.axes):
        want = np.sqrt(np.mean(injected[ok, k] ** 2))
        assert pos.stats(axis).rmse == pytest.approx(want, abs=2e-5)
        assert pos.stats(axis).max_abs == pytest.approx(np.max(np.abs(injected[ok, k])), abs=1e-4)
    modes = [m.mode for m in pos.by_mode]
    assert modes == ["POSCTL", "AUTO.TAKEOFF", "OFFBOARD", "AUTO.LAND"]
    seg = next(s for s in DEFAULT_SEGMENTS if s.mode == "OFFBOARD")
    sel = (boot >= seg.start_s) & (boot < seg.end_s) & ok
    for k, axis in enumerate(pos.axes):
        want = np.sqrt(np.mean(injected[sel, k] ** 2))
        assert pos.stats(axis, "OFFBOARD").rmse == pytest.approx(want, abs=2e-5)
        # the bias dominates the mean
        assert pos.stats(axis, "OFFBOARD").mean == pytest.approx(seg.bias_m[k], abs=2e-3)


def test_attitude_error_equals_injected(flight: tuple[Path, FlightTruth]) -> None:
    path, truth = flight
    log = read_tlog(path)
    att = tracking_error(log).attitude
    assert att is not None
    boot = (log["ATTITUDE"]["time_boot_ms"].astype(np.int64) - 10_000) / 1000
    injected = _truth_at(truth.att_t_s, truth.att_error, boot)
    ok = np.all(np.isfinite(att.error), axis=1)
    assert np.max(np.abs(att.error[ok] - injected[ok])) < 1e-5
    assert att.stats("yaw").rmse == pytest.approx(np.sqrt(np.mean(injected[ok, 2] ** 2)),
                                                  abs=1e-6)


def test_ignored_axes_are_not_compared(flight: tuple[Path, FlightTruth]) -> None:
    te = tracking_error(read_tlog(flight[0]))
    assert te.rates is None                  # the synthetic ATTITUDE_TARGET ignores body rates
    assert te.velocity is not None and te.velocity.stats("vn").n > 0


def test_no_targets_means_no_tracking(tmp_path: Path) -> None:
    from tools.logs.synth import TlogWriter

    path = tmp_path / "plain.tlog"
    with TlogWriter(path) as w:
        for i in range(10):
            w.write(1_700_000_000_000_000 + i * 100_000, 1, 1, "ATTITUDE", time_boot_ms=i * 100,
                    roll=0, pitch=0, yaw=0, rollspeed=0, pitchspeed=0, yawspeed=0)
    assert tracking_error(read_tlog(path)) is None


def test_quaternion_round_trip() -> None:
    rng = np.random.default_rng(1)
    e = rng.uniform([-3, -1.5, -3], [3, 1.5, 3], (200, 3))
    assert np.allclose(quat_to_euler(euler_to_quat(e)), e, atol=1e-9)
