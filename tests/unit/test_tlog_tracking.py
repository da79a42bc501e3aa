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
    te = tracking_error(flight[0])           # a path works too (the demo passes its tlog)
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


def test_global_navigation_target_error(tmp_path: Path) -> None:
    """ArduPilot-style POSITION_TARGET_GLOBAL_INT vs GLOBAL_POSITION_INT: a target 10 m north
    and 5 m above the vehicle gives north error −10 m and down error +5 m (held target)."""
    from tools.logs.synth import TlogWriter

    lat0, lon0 = -35.3632608, 149.1652351
    dlat = 10.0 / 6_378_137.0 * 180 / np.pi
    path = tmp_path / "global.tlog"
    with TlogWriter(path) as w:
        for i in range(200):
            t, ms = 1_700_000_000_000_000 + i * 100_000, 1000 + i * 100
            w.write(t, 1, 1, "HEARTBEAT", type=1, autopilot=3, base_mode=1, custom_mode=15,
                    system_status=4, mavlink_version=3)
            w.write(t, 1, 1, "GLOBAL_POSITION_INT", time_boot_ms=ms, lat=round(lat0 * 1e7),
                    lon=round(lon0 * 1e7), alt=584_000, relative_alt=50_000, vx=0, vy=0, vz=0,
                    hdg=0)
            if i % 4 == 0:
                w.write(t + 10, 1, 1, "POSITION_TARGET_GLOBAL_INT", time_boot_ms=ms + 5,
                        coordinate_frame=5, type_mask=0xFFF8, lat_int=round((lat0 + dlat) * 1e7),
                        lon_int=round(lon0 * 1e7), alt=589.0, vx=0, vy=0, vz=0, afx=0, afy=0,
                        afz=0, yaw=0, yaw_rate=0)
    te = tracking_error(read_tlog(path))
    g = te.global_position
    assert te.position is None and g is not None and g.quantity is Quantity.GLOBAL_POSITION
    assert g.stats("north").mean == pytest.approx(-10.0, abs=0.02)
    assert g.stats("down").mean == pytest.approx(5.0, abs=1e-3)
    assert g.stats("east").max_abs < 1e-6
    assert [m.mode for m in g.by_mode] == ["GUIDED"]


def test_real_vtol_log_has_a_navigation_target_view(realdata_dir: Path) -> None:
    te = tracking_error(read_tlog(realdata_dir / "ardupilot_vtol.tlog"))
    g = te.global_position
    assert g is not None and g.stats("norm").n > 700
    assert {"QLOITER", "CIRCLE", "GUIDED", "QLAND"} <= {m.mode for m in g.by_mode}
