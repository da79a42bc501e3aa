"""Lockstep flights of the vehicle core: arm, takeoff, offboard, land, RTL, auto-disarm."""

from __future__ import annotations

import itertools
import math
from typing import Any

import pytest

from bridge.lockstep import Lockstep
from bridge.modes import FlightMode, LandedState

ARM, TAKEOFF, LAND, RTL, SET_MODE = 400, 22, 21, 20, 176
NAN = math.nan


@pytest.fixture(scope="module")
def flying() -> Lockstep:
    """One vehicle armed and hovering at 2.5 m in HOLD (shared by the read-only checks)."""
    sim = Lockstep()
    assert sim.command(ARM, 1) == 0
    assert sim.command(TAKEOFF, *[NAN] * 7) == 0
    assert sim.run_until(lambda v: v.mode is FlightMode.HOLD, 15.0)
    sim.run(2.0)
    return sim


def test_takeoff_reaches_mis_takeoff_alt_then_hold(flying: Lockstep) -> None:
    v = flying.vehicle
    assert v.armed
    assert v.landed is LandedState.IN_AIR
    assert abs(-v.est.pos_ned_m[2] - 2.5) < 0.05
    assert math.hypot(v.est.pos_ned_m[0], v.est.pos_ned_m[1]) < 0.05


@pytest.mark.slow
def test_offboard_square_corners() -> None:
    sim = Lockstep()
    sim.position_target(pos=(0.0, 0.0, -2.0))
    assert sim.command(SET_MODE, 1, 6, 0) == 0
    assert sim.command(ARM, 1) == 0
    corners = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0)]
    for n, e in corners:
        for _ in range(100):                  # 20 Hz for 5 s
            sim.position_target(pos=(n, e, -2.0))
            sim.run(0.05)
        p = sim.vehicle.est.pos_ned_m
        assert math.dist(p, (n, e, -2.0)) < 0.1, (n, e, p)
    assert sim.vehicle.mode is FlightMode.OFFBOARD


def test_offboard_without_stream_selectable_disarmed_refused_armed() -> None:
    """PX4: OFFBOARD may be selected disarmed (UserModeIntention::change), arming in it
    needs the setpoint stream, and armed the switch needs it (mode_req_offboard_signal)."""
    sim = Lockstep()
    assert sim.command(SET_MODE, 1, 6, 0) == 0      # ACCEPTED disarmed
    assert sim.vehicle.mode is FlightMode.OFFBOARD
    assert sim.command(ARM, 1) == 1                 # no stream: arming refused
    sim.run(1.0)
    assert sim.vehicle.mode is FlightMode.OFFBOARD  # disarmed: no failsafe switch
    assert sim.command(SET_MODE, 1, 4, 3) == 0
    assert sim.command(ARM, 1) == 0
    assert sim.command(SET_MODE, 1, 6, 0) == 1      # armed, no stream: TEMPORARILY_REJECTED
    assert sim.vehicle.mode is FlightMode.HOLD


def test_offboard_loss_without_rc_returns() -> None:
    """PX4 Failsafe::checkModeFallback: COM_OBL_RC_ACT 0 (Position mode) without manual control
    becomes NAV_RCL_ACT's action, Return (the old vehicle held)."""
    sim = Lockstep()
    sim.position_target(pos=(0.0, 0.0, -2.0))
    sim.command(SET_MODE, 1, 6, 0)
    sim.command(ARM, 1)
    for _ in range(80):
        sim.position_target(pos=(0.0, 0.0, -2.0))
        sim.run(0.05)
    sim.run(1.2)                                    # > COM_OF_LOSS_T without setpoints
    v = sim.vehicle
    assert v.mode is FlightMode.RTL
    assert v.stats["offboard_loss"] == 1
    sim.position_target(pos=(0.0, 0.0, -2.0))       # setpoints back: the fallback clears
    sim.run(0.2)
    assert v.mode is FlightMode.OFFBOARD


@pytest.mark.slow
def test_land_detect_and_auto_disarm() -> None:
    sim = Lockstep()
    sim.command(ARM, 1)
    sim.command(TAKEOFF, *[NAN] * 7)
    assert sim.run_until(lambda v: v.mode is FlightMode.HOLD, 15.0)
    assert sim.command(LAND, *[NAN] * 7) == 0
    assert sim.run_until(lambda v: v.landed is LandedState.ON_GROUND, 10.0)
    assert sim.vehicle.armed
    assert sim.run_until(lambda v: not v.armed, 3.0)


@pytest.mark.slow
def test_auto_disarm_without_takeoff() -> None:
    sim = Lockstep()
    sim.command(ARM, 1)
    sim.run(9.0)
    assert sim.vehicle.armed
    sim.run(1.5)
    assert not sim.vehicle.armed


@pytest.mark.slow
def test_disarm_refused_in_air_unless_forced() -> None:
    sim = Lockstep()
    sim.command(ARM, 1)
    sim.command(TAKEOFF, *[NAN] * 7)
    sim.run(3.0)
    assert sim.command(ARM, 0) == 1
    assert sim.vehicle.armed
    assert sim.command(ARM, 0, 21196) == 0
    assert not sim.vehicle.armed


@pytest.mark.slow
def test_rtl_returns_home_and_lands() -> None:
    sim = Lockstep()
    v = sim.vehicle
    sim.position_target(pos=(0.0, 0.0, -3.0))
    sim.command(SET_MODE, 1, 6, 0)
    sim.command(ARM, 1)
    for _ in range(120):
        sim.position_target(pos=(6.0, 3.0, -3.0))
        sim.run(0.05)
    v.params.set(v.params.index["RTL_RETURN_ALT"], 5.0)
    assert sim.command(RTL, *[NAN] * 7) == 0
    assert v.mode is FlightMode.RTL
    assert sim.run_until(lambda v: not v.armed, 40.0)
    p = v.est.pos_ned_m
    assert math.hypot(p[0], p[1]) < 0.2
    assert v.mode is FlightMode.HOLD


@pytest.mark.slow
@pytest.mark.parametrize(("action", "mode"), [(4, FlightMode.LAND), (3, FlightMode.RTL),
                                              (5, FlightMode.HOLD)])
def test_offboard_loss_action_param(action: int, mode: FlightMode) -> None:
    sim = Lockstep()
    v = sim.vehicle
    v.params.set(v.params.index["COM_OBL_RC_ACT"], action)
    v.params.set(v.params.index["COM_OF_LOSS_T"], 0.5)
    sim.position_target(pos=(0.0, 0.0, -2.0))
    sim.command(SET_MODE, 1, 6, 0)
    sim.command(ARM, 1)
    for _ in range(60):
        sim.position_target(pos=(0.0, 0.0, -2.0))
        sim.run(0.05)
    sim.run(0.4)
    assert v.mode is FlightMode.OFFBOARD
    sim.run(0.3)
    assert v.mode is mode
    texts = [m.text for m in sim.messages("STATUSTEXT")]
    assert "Failsafe activated" in texts            # PX4 FailsafeBase::notifyUser


def test_supervision_and_position_control_never_share_a_tick() -> None:
    """Flying, the position-rate supervision (land detector, failsafe) and the position
    controller each run at the position rate, never in the same attitude tick, also while
    fresh offboard setpoints rephase the position step."""
    sim = Lockstep()
    v = sim.vehicle
    assert sim.command(ARM, 1) == 0
    assert sim.command(TAKEOFF, *[NAN] * 7) == 0
    assert sim.run_until(lambda v: v.mode is FlightMode.HOLD, 15.0)
    calls: list[tuple[str, int]] = []
    sup, ctl = v._supervise, v._position_control
    v._supervise = lambda est, t: (calls.append(("sup", v.k)), sup(est, t))[1]  # type: ignore[method-assign]
    v._position_control = lambda est, t: (calls.append(("pos", v.k)), ctl(est, t))[1]  # type: ignore[method-assign]
    sim.run(1.0)                                        # HOLD: the navigator's setpoints
    sim.position_target(pos=(0.0, 0.0, -2.5))
    assert sim.command(SET_MODE, 1, 6, 0) == 0         # OFFBOARD
    for i in range(150):                               # setpoints at 50 Hz for 3 s
        sim.position_target(pos=(0.01 * i, 0.0, -2.5))
        sim.run(0.02)
    assert v.mode is FlightMode.OFFBOARD
    sups = [k for what, k in calls if what == "sup"]
    poss = [k for what, k in calls if what == "pos"]
    assert not set(sups) & set(poss)
    seconds = 4.0
    hz = v.config.position_hz
    assert len(sups) >= 0.7 * hz * seconds            # deferred at most half a period
    assert len(poss) >= hz * seconds                  # rate plus the fresh setpoints
    gaps = [(b - a) * v.dt for a, b in itertools.pairwise(sups)]
    assert max(gaps) <= 1.5 / hz + 1e-9


def test_each_flying_tick_times_its_parts_and_a_rest_tick_none(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """``Vehicle.phase_s`` (a late wake-up's record in the loop health) puts the supervision
    and the position step in their own parts, on a fake clock given to ``tick`` that only the
    patched steps advance (1 s a supervision, 2 s a position step); all zero at rest and
    without a clock."""
    from bridge.vehicle import TICK_PHASES
    sim = Lockstep()
    v = sim.vehicle
    sim.run(0.1)
    assert v.at_rest() and v.phase_s == [0.0] * len(TICK_PHASES)
    assert sim.command(ARM, 1) == 0
    assert sim.command(TAKEOFF, *[NAN] * 7) == 0
    assert sim.run_until(lambda v: v.mode is FlightMode.HOLD, 15.0)
    clock = [0.0]
    v.tick()
    assert v.phase_s == [0.0] * len(TICK_PHASES)          # lockstep: no clock, no timing
    sup, ctl = v._supervise, v._position_control

    def supervise(est: Any, t: float) -> None:
        clock[0] += 1.0
        sup(est, t)

    def position(est: Any, t: float) -> None:
        clock[0] += 2.0
        ctl(est, t)
    monkeypatch.setattr(v, "_supervise", supervise)
    monkeypatch.setattr(v, "_position_control", position)
    phases = []
    for _ in range(4 * v.rates.position_every // v.rates.attitude_every):
        before = clock[0]
        v.tick(lambda: clock[0])
        phases.append(list(v.phase_s))
        assert sum(v.phase_s) == clock[0] - before       # every part of the tick, once
    sups = sum(p[0] == 1.0 for p in phases)
    poss = sum(p[1] == 2.0 for p in phases)
    assert sups >= 3 and poss >= 4                       # both at the position rate
    assert all(p[2:] == [0.0] * 4 for p in phases)       # nothing else moved the clock
