"""bridge.land_detector (PX4 MulticopterLandDetector) and bridge.failure_detector (PX4
FailureDetector::updateAttitudeStatus), and the hysteresis both use (systemlib::Hysteresis)."""

from __future__ import annotations

import math

from bridge import hysteresis
from bridge.failure_detector import FailureDetectorParams, FailureStatus, update_attitude
from bridge.land_detector import LandDetectorParams, LandInput, LandState, update

P = LandDetectorParams(mpc_thr_hover=0.2)
G = (0.0, 0.0, -9.81)


def run(state: LandState, inp: LandInput, seconds: float, dt: float = 0.02
        ) -> tuple[LandState, float]:
    t = inp.t_s
    for _ in range(round(seconds / dt)):
        t += dt
        state = update(state, inp._replace(t_s=t), P)
    return state, t


def test_hysteresis_needs_the_request_held():
    h = hysteresis.initial(False)
    h = hysteresis.step(h, True, 0.0, 0.0, 0.5)
    assert not h.state
    h = hysteresis.step(h, False, 0.3, 0.0, 0.5)       # flips back: timer restarts
    h = hysteresis.step(h, True, 0.4, 0.0, 0.5)
    assert not hysteresis.step(h, True, 0.8, 0.0, 0.5).state
    assert hysteresis.step(h, True, 0.9, 0.0, 0.5).state


def test_disarmed_is_landed():
    """_get_landed_state / _get_maybe_landed_state: not armed -> landed."""
    s, _ = run(LandState(), LandInput(0.0, False, (0, 0, 0), (0, 0, 0), G, 0.0), 0.1)
    assert s.landed and s.maybe_landed and s.ground_contact


def test_takeoff_then_landing_goes_through_three_states():
    """ground_contact -> maybe_landed -> landed, each LNDMC_TRIG_TIME/3."""
    fly = LandInput(0.0, True, (0.0, 0.0, -1.0), (0, 0, 0), G, 0.3, True, -1.0)
    s, t = run(LandState(), fly, 0.5)
    assert not s.landed and not s.ground_contact
    down = LandInput(t, True, (0.0, 0.0, 0.0), (0, 0, 0), G, 0.05, True, 0.7)
    s, t2 = run(s, down, 0.4)
    assert s.ground_contact and not s.maybe_landed
    s, t3 = run(s, down._replace(t_s=t2), 0.4)
    assert s.maybe_landed and not s.landed
    s, _ = run(s, down._replace(t_s=t3), 0.4)
    assert s.landed


def test_no_contact_without_commanded_descent_or_while_moving():
    """_get_ground_contact_state: climb-rate modes need a descent setpoint; no vertical motion."""
    s, t = run(LandState(), LandInput(0.0, True, (0, 0, -1.0), (0, 0, 0), G, 0.3, True, -1.0),
               0.5)
    hover_low = LandInput(t, True, (0, 0, 0), (0, 0, 0), G, 0.05, True, 0.0)
    assert not run(s, hover_low, 2.0)[0].landed
    sinking = LandInput(t, True, (0, 0, 0.6), (0, 0, 0), G, 0.05, True, 0.7)
    assert not run(s, sinking, 2.0)[0].landed
    spinning = LandInput(t, True, (0, 0, 0), (1.0, 0, 0), G, 0.05, True, 0.7)
    assert not run(s, spinning, 2.0)[0].maybe_landed


def test_freefall():
    """_get_freefall_state: |specific force| < 2 m/s^2 for 0.3 s."""
    s, _ = run(LandState(), LandInput(0.0, True, (0, 0, 3.0), (0, 0, 0), (0, 0, -0.5), 0.0),
               0.4)
    assert s.freefall and not s.maybe_landed


def test_attitude_failure_after_ttri():
    """FailureDetector::updateAttitudeStatus: |roll| > FD_FAIL_R for FD_FAIL_R_TTRI."""
    p = FailureDetectorParams()
    st = FailureStatus()
    big = math.radians(70.0)
    st = update_attitude(st, big, 0.0, 0.0, p)
    st = update_attitude(st, big, 0.0, 0.29, p)
    assert not st.attitude_failure
    st = update_attitude(st, big, 0.0, 0.31, p)
    assert st.roll and st.attitude_failure and not st.pitch
    st = update_attitude(st, 0.0, 0.0, 0.32, p)
    assert not st.attitude_failure                         # clears at once
    st = update_attitude(FailureStatus(), 0.0, -big, 0.0, p)
    assert update_attitude(st, 0.0, -big, 0.4, p).pitch
    off = FailureDetectorParams(fd_fail_r_deg=0.0)
    assert not update_attitude(update_attitude(FailureStatus(), big, 0, 0, off), big, 0, 1,
                               off).roll
    assert not update_attitude(st, 0.0, -big, 0.4, p, attitude_control=False).pitch
