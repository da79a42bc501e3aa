"""Tracking-error statistics, clock alignment, cross-track distance, mission geo-conversion."""

from __future__ import annotations

import math

import pytest

from tools.fly.link import PosSample
from tools.fly.mission import GeoRef, build_items
from tools.fly.px4 import Cmd, Px4Mode
from tools.fly.tracking import EMPTY, errors, path_distance, sample_times, stats


def _samples(n: int, jitter: list[float], rate: float = 1.0) -> list[PosSample]:
    return [PosSample(100.0 + i * 0.02 + jitter[i % len(jitter)], i * 0.02 * rate,
                      (i * 0.02, 0.0, 0.0), (1.0, 0.0, 0.0)) for i in range(n)]


def test_vehicle_clock_removes_receive_jitter() -> None:
    s = _samples(200, [0.001, 0.004, 0.010, 0.002])
    times, clock = sample_times(s)
    assert clock == "vehicle"
    assert times[5] == pytest.approx(100.0 + 5 * 0.02 + 0.001)
    ts, errs, _ = errors(s, lambda t: (t - 0.001, 0.0, 0.0), 100.0, 200.0)
    st = stats(ts, errs, clock)
    assert st.max_error_m < 1e-9 and st.samples == 200
    assert st.rate_hz == pytest.approx(50.0)


def test_fast_vehicle_clock_falls_back_to_receipt_times() -> None:
    _, clock = sample_times(_samples(200, [0.0], rate=3.0))
    assert clock == "receipt"


def test_stats_values() -> None:
    st = stats([0.0, 1.0, 2.0], [3.0, 4.0, 0.0], "vehicle")
    assert st.rmse_m == pytest.approx(math.sqrt(25 / 3))
    assert st.max_error_m == 4.0
    assert stats([], [], "none") == EMPTY


def test_path_distance() -> None:
    line = [(0.0, 0.0, 0.0), (10.0, 0.0, 0.0), (10.0, 10.0, 0.0)]
    assert path_distance((5.0, 1.0, 0.0), line) == pytest.approx(1.0)
    assert path_distance((11.0, 5.0, 0.0), line) == pytest.approx(1.0)
    assert path_distance((-3.0, 4.0, 0.0), line) == pytest.approx(5.0)


def test_mission_items_geo_and_speeds() -> None:
    ref = GeoRef((0.0, 0.0, -2.0), 47.397742, 8.545594, 2.0)
    pts = ((0.0, (0.0, 0.0, -2.0)), (10.0, (100.0, 0.0, -4.0)), (20.0, (100.0, 50.0, -4.0)))
    items = build_items(pts, ref, (0.0, 0.0, -2.0))
    kinds = [it.command for it in items]
    assert kinds == [Cmd.NAV_WAYPOINT, Cmd.DO_CHANGE_SPEED, Cmd.NAV_WAYPOINT,
                     Cmd.DO_CHANGE_SPEED, Cmd.NAV_WAYPOINT]
    assert items[1].params[1] == pytest.approx(10.0, rel=1e-3)
    assert items[3].params[1] == pytest.approx(5.0)
    wp1 = items[2]
    assert (wp1.lat_e7 / 1e7 - 47.397742) * math.pi / 180 * 6378137 == pytest.approx(100, 0.01)
    assert wp1.alt_m == pytest.approx(4.0)
    east = (items[4].lon_e7 / 1e7 - 8.545594) * math.pi / 180 * 6378137 * math.cos(
        math.radians(47.397742))
    assert east == pytest.approx(50.0, rel=1e-3)


def test_px4_custom_modes() -> None:
    assert Px4Mode.OFFBOARD.custom_mode == 6 << 16
    assert Px4Mode.HOLD.custom_mode == (3 << 24) | (4 << 16)
    for m in Px4Mode:
        assert Px4Mode.from_custom(m.custom_mode) is m
    assert Px4Mode.from_custom(0) is None


def test_vehicle_clock_drift_is_followed() -> None:
    # vehicle clock slips 80 ms over 20 s against ours (0.4 %); jitter on top
    s = [PosSample(100.0 + i * 0.02 + (0.004 if i % 3 else 0.0), i * 0.02 * 0.996,
                   (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) for i in range(1000)]
    times, clock = sample_times(s)
    assert clock == "vehicle"
    for i in (10, 500, 990):
        assert times[i] == pytest.approx(100.0 + i * 0.02, abs=0.0025)   # drift x window


def test_timesync_offset_maps_the_vehicle_clock() -> None:
    from tools.fly.link import ClockSample
    # vehicle clock = ours - 99.9 s; its streams leave 5 ms after their time stamp
    s = [PosSample(100.0 + i * 0.02 + 0.005, 0.1 + i * 0.02, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
         for i in range(500)]
    clock = [ClockSample(100.0 + k, 0.0004, -99.9 + 0.0001) for k in range(10)]
    clock.append(ClockSample(103.0, 0.05, -99.0))          # slow round trip: not used
    times, kind = sample_times(s, clock=clock)
    assert kind == "timesync"
    assert times[100] == pytest.approx(100.0 + 100 * 0.02, abs=2e-4)
    times2, kind2 = sample_times(s)
    assert kind2 == "vehicle" and times2[100] == pytest.approx(100.0 + 100 * 0.02 + 0.005)


def test_json_summary_prints_metres_unrounded() -> None:
    """A 0.4 mm RMSE must not print as 0.0 (``fly --json`` and ``companion --json``)."""
    from tools.fly.commander import FlightResult
    from tools.fly.report import to_json
    from tools.fly.tracking import ErrorStats
    r = FlightResult(True, "completed", "circle", "offboard", (("track", 5.0),),
                     ErrorStats(0.00041234567, 0.0012345678, 250, 5.0, "timesync"), 12.0, True,
                     None, 300, {"target_rmse_m": 0.00012345678})
    doc = to_json(r)
    assert doc["rmse_m"] == 0.00041234567 and doc["max_error_m"] == 0.0012345678
    assert doc["target_rmse_m"] == 0.00012345678
