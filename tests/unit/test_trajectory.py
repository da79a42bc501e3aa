"""Trajectories: analytic derivatives agree with numerical ones; waypoint validation."""

from __future__ import annotations

import math

import pytest

from flightcore.errors import ConfigError
from flightcore.trajectory import (
    Circle,
    FigureEight,
    Line,
    PaperHelix,
    Shifted,
    Trajectory,
    TrajectoryKind,
    builtin,
    waypoints_from_rows,
)

PAIRS = (("pos_ned_m", "vel_ned_m_s"), ("vel_ned_m_s", "acc_ned_m_s2"),
         ("acc_ned_m_s2", "jerk_ned_m_s3"), ("jerk_ned_m_s3", "snap_ned_m_s4"))
CASES = [PaperHelix(), Circle(ramp_s=3.0), FigureEight(), Line(),
         waypoints_from_rows([(0, 0, 0, -2), (3, 4, 1, -3, 0.5), (7, 0, 2, -2)]),
         Shifted(PaperHelix(), (1.0, -5.0, -2.0), 1.0)]


@pytest.mark.parametrize("traj", CASES, ids=lambda t: type(t).__name__)
def test_derivatives_are_consistent(traj: Trajectory) -> None:
    h = 1e-5
    for t in (0.4, 2.1, 4.7):
        a, b, c = traj(t - h), traj(t + h), traj(t)
        for low, high in PAIRS:
            num = [(y - x) / (2 * h) for x, y in zip(getattr(a, low), getattr(b, low),
                                                     strict=True)]
            assert num == pytest.approx(list(getattr(c, high)), abs=1e-4)


def test_paper_helix_is_eq16_in_ned() -> None:
    ref = PaperHelix()(2.0)
    assert ref.pos_ned_m == pytest.approx((10.0, 5 * math.cos(2.0), -2.0))
    assert ref.yaw_rad == 0.0


def test_builtin_names_and_errors() -> None:
    for kind in TrajectoryKind:
        assert builtin(kind.value).duration_s > 0
    with pytest.raises(ConfigError, match="unknown trajectory"):
        builtin("spiral")
    with pytest.raises(ConfigError, match="increasing"):
        waypoints_from_rows([(0, 0, 0, 0), (0, 1, 1, 1)])
    with pytest.raises(ConfigError, match="finite"):
        waypoints_from_rows([(0, 0, 0, 0), (1, math.nan, 1, 1)])
    with pytest.raises(ConfigError, match="expected"):
        waypoints_from_rows([(0, 0, 0), (1, 1, 1, 1)])
