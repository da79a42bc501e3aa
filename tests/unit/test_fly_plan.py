"""Trajectory building for ``flightcore fly``: square, time warp, anchoring, files, yaw."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from flightcore.errors import ConfigError
from flightcore.trajectory import PaperHelix
from tests.conftest import REPO
from tools.fly.plan import (
    BUILTIN_NAMES,
    Anchor,
    SetpointSource,
    TrajectorySpec,
    YawMode,
    anchor,
    resolve,
    sample_points,
)
from tools.fly.shapes import Warped, square
from tools.fly.wpfile import load_waypoints

DATA = REPO / "tests" / "data"


def _num_derivative(f, t: float, h: float = 1e-5):
    a, b = f(t - h), f(t + h)
    return tuple((y - x) / (2 * h) for x, y in zip(a, b, strict=True))


def test_square_corners_and_rest() -> None:
    sq = square(side_m=4.0, duration_s=16.0)
    assert sq.duration_s == 16.0
    corners = [sq(t).pos_ned_m for t in (0.0, 4.0, 8.0, 12.0, 16.0)]
    assert corners == [(0, 0, 0), (4, 0, 0), (4, 4, 0), (0, 4, 0), (0, 0, 0)]
    for t in (0.0, 4.0, 8.0, 16.0):
        assert max(map(abs, sq(t).vel_ned_m_s)) < 1e-9


def test_warp_starts_and_ends_at_rest_and_keeps_the_path() -> None:
    helix = PaperHelix(duration_s=10.0)
    w = Warped(helix, scale=1.0, ramp_s=3.0)
    assert w.duration_s == pytest.approx(13.0)
    for t in (0.0, w.duration_s):
        assert max(map(abs, w(t).vel_ned_m_s)) < 1e-9
        assert max(map(abs, w(t).acc_ned_m_s2)) < 1e-9
    assert w(w.duration_s).pos_ned_m == pytest.approx(helix(10.0).pos_ned_m)
    # cruise section equals the inner trajectory shifted in time by ramp/2
    assert w(6.5).pos_ned_m == pytest.approx(helix(5.0).pos_ned_m)
    assert w(6.5).vel_ned_m_s == pytest.approx(helix(5.0).vel_ned_m_s)


@pytest.mark.parametrize("t", [0.7, 2.2, 5.0, 11.1, 12.6])
def test_warp_derivatives_match_finite_differences(t: float) -> None:
    w = Warped(PaperHelix(duration_s=10.0), scale=1.5, ramp_s=3.0)
    assert w(t).vel_ned_m_s == pytest.approx(_num_derivative(lambda s: w(s).pos_ned_m, t),
                                             abs=1e-4)
    assert w(t).acc_ned_m_s2 == pytest.approx(_num_derivative(lambda s: w(s).vel_ned_m_s, t),
                                              abs=1e-4)
    assert w(t).jerk_ned_m_s3 == pytest.approx(_num_derivative(lambda s: w(s).acc_ned_m_s2, t),
                                               abs=1e-3)


def test_speed_scale_shortens_rest_to_rest_shapes_exactly() -> None:
    shape = resolve(TrajectorySpec("square", duration_s=8.0, speed_scale=2.0))
    assert shape.traj.duration_s == pytest.approx(4.0)
    assert shape.waypoint_times_s == pytest.approx((0.0, 1.0, 2.0, 3.0, 4.0))


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_every_builtin_starts_at_hover_point_at_rest(name: str) -> None:
    shape = resolve(TrajectorySpec(name, duration_s=6.0))
    assert shape.anchor is Anchor.START
    hover = (1.0, -2.0, -2.5)
    plan = anchor(shape, hover, (1.0, -2.0, 0.0), YawMode.HOLD)
    assert plan.transit_s == 0.0
    f0 = plan.traj(0.0)
    assert f0.pos_ned_m == pytest.approx(hover)
    assert max(map(abs, f0.vel_ned_m_s)) < 1e-9
    fend = plan.traj(plan.duration_s)
    assert max(map(abs, fend.vel_ned_m_s)) < 1e-9


def test_unknown_name_and_bad_values() -> None:
    with pytest.raises(ConfigError, match="unknown trajectory 'spiral'"):
        resolve(TrajectorySpec("spiral"))
    with pytest.raises(ConfigError, match="duration"):
        resolve(TrajectorySpec("circle", duration_s=-1.0))
    with pytest.raises(ConfigError, match="speed scale"):
        resolve(TrajectorySpec("circle", speed_scale=0.0))


@pytest.mark.parametrize("name", ["waypoints.csv", "waypoints.json"])
def test_waypoint_files_load(name: str) -> None:
    traj = load_waypoints(DATA / name)
    assert len(traj.waypoints) >= 3
    assert traj.waypoints[1].pos_ned_m[2] < 0


def test_csv_yaw_degrees_and_anchor_to_ground() -> None:
    shape = resolve(TrajectorySpec(str(DATA / "waypoints.csv")))
    assert shape.anchor is Anchor.GROUND
    assert shape.traj(6.0).yaw_rad == pytest.approx(math.pi / 2)
    ground, hover = (10.0, 0.0, 0.0), (10.0, 0.0, -2.5)
    plan = anchor(shape, hover, ground, YawMode.PATH)
    assert plan.transit_s == 0.0                       # first waypoint is the hover point
    assert plan.traj(3.0).pos_ned_m == pytest.approx((12.0, 0.0, -3.0))
    # a different hover altitude needs a transit leg to the first waypoint
    plan2 = anchor(shape, (10.0, 0.0, -1.0), ground, YawMode.PATH)
    assert plan2.transit_s >= 2.0
    assert plan2.traj(plan2.transit_s + 3.0).pos_ned_m == pytest.approx((12.0, 0.0, -3.0))
    assert plan2.waypoint_times_s[0] == pytest.approx(plan2.transit_s)


@pytest.mark.parametrize(("text", "suffix", "needle"), [
    ("t,north,east,down\n0,0,0,-2\n", ".csv", "at least two"),
    ("t,north,east,down\n0,0,0,-2\n1,0,x,-2\n", ".csv", "not a number"),
    ("t,north,east\n0,0,0\n1,0,1\n", ".csv", "missing d"),
    ("t,north,east,down,speed\n0,0,0,-2,1\n1,0,1,-2,1\n", ".csv", "unknown key 'speed'"),
    ("0,0,0,-2\n0,1,0,-2\n", ".csv", "strictly increasing"),
    ("0,0,0,-2\n1,0,0,3\n", ".csv", "below the takeoff point"),
    ("0,0,0,-2\n1,100,0,-2\n", ".csv", "peak speed"),
    ("0,0,0,-2\n1,nan,0,-2\n", ".csv", "finite"),
    ('{"points": []}', ".json", "waypoints"),
    ("[[0, 0, 0, -2], [1, 0", ".json", "invalid JSON at line 1"),
    ('[[0, 0, 0, -2], "x"]', ".json", "expected a list or an object"),
    ("", ".csv", "no waypoints"),
])
def test_bad_waypoint_files_give_one_clear_error(tmp_path: Path, text: str, suffix: str,
                                                 needle: str) -> None:
    p = tmp_path / f"bad{suffix}"
    p.write_text(text)
    with pytest.raises(ConfigError, match=needle) as info:
        resolve(TrajectorySpec(str(p)))
    msg = str(info.value)
    assert msg.startswith(f"waypoint file {p}") and "\n" not in msg


def test_missing_file_and_duration_on_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="No such file"):
        resolve(TrajectorySpec(str(tmp_path / "none.csv")))
    with pytest.raises(ConfigError, match="--duration applies to built-in"):
        resolve(TrajectorySpec(str(DATA / "waypoints.csv"), duration_s=5.0))


def test_yaw_modes() -> None:
    shape = resolve(TrajectorySpec("circle", duration_s=8.0))
    plan_hold = anchor(shape, (0, 0, -2), (0, 0, 0), YawMode.HOLD)
    assert SetpointSource(plan_hold, 0.3)(4.0).yaw_rad == 0.3
    plan_vel = anchor(shape, (0, 0, -2), (0, 0, 0), YawMode.VELOCITY)
    src = SetpointSource(plan_vel, 0.3)
    assert src(0.0).yaw_rad == 0.3                     # at rest: hold the initial heading
    sp = src(5.0)
    assert sp.yaw_rad == pytest.approx(math.atan2(sp.vel_ned_m_s[1], sp.vel_ned_m_s[0]))
    assert sp.yaw_rate_rad_s == pytest.approx(0.5, rel=0.05)    # 1 m/s on a 2 m circle


def test_mission_points_from_waypoints_and_samples() -> None:
    shape = resolve(TrajectorySpec(str(DATA / "waypoints.json")))
    plan = anchor(shape, (0, 0, -2.5), (0, 0, 0), YawMode.HOLD)
    pts = sample_points(plan)
    assert [p for _, p in pts] == [(0, 0, -2.5), (2, 1, -3.0), (0, 0, -2.5)]
    helix = anchor(resolve(TrajectorySpec("paper-helix", duration_s=6.0)), (0, 0, -2), (0, 0, 0),
                   YawMode.HOLD)
    pts = sample_points(helix, step_s=2.0)
    assert len(pts) >= 5 and pts[0][1] == pytest.approx((0, 0, -2))


def test_json_file_is_valid_json() -> None:
    json.loads((DATA / "waypoints.json").read_text())
