"""Leading the autopilot's P attitude loop, and the vehicle clock from TIMESYNC or stamps."""

from __future__ import annotations

import math

import pytest

from bridge.companion import estimate as est
from bridge.companion import inner
from flightcore.frames import quat_to_euler


def test_gains_from_px4_and_from_flightcore_pd() -> None:
    px4 = inner.from_px4(6.5, 6.5)
    assert px4 is not None and px4.source is inner.GainSource.PX4
    fc = inner.from_pd(1000.0, 50.0, 1000.0, 50.0)
    assert fc is not None and fc.p_roll_1_s == pytest.approx(20.0)
    assert inner.from_px4(math.nan, 6.5) is None
    assert inner.from_px4(0.0, 6.5) is None
    assert inner.from_pd(1000.0, 0.0, 1000.0, 50.0) is None


def test_lead_is_half_the_hold_plus_one_over_p_and_none_on_yaw() -> None:
    gains = inner.InnerLoop(20.0, 10.0, inner.GainSource.MODEL)
    lead = inner.lead_for(gains, 0.02)
    assert lead == pytest.approx((0.01 + 0.05, 0.01 + 0.1, 0.01))


def test_lead_turns_the_target_by_the_rate_over_the_lead() -> None:
    lead = (0.06, 0.06, 0.01)
    q = inner.lead_attitude((1.0, 0.0, 0.0, 0.0), (0.5, 0.0, 0.0), lead)
    roll, pitch, _yaw = quat_to_euler(q)
    assert roll == pytest.approx(0.5 * 0.06) and pitch == pytest.approx(0.0, abs=1e-12)
    assert inner.lead_attitude((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), lead) == (1.0, 0.0, 0.0, 0.0)


def test_vehicle_clock_is_the_stamps_corrected_by_the_quickest_timesync_bias() -> None:
    # stamps that run 2 ms ahead of the vehicle's clock (a simulator stamping the state it
    # has just computed, for the end of its step): TIMESYNC measures that bias
    slow = est.stamp_bias(est.TimesyncSample(9.0, 0.004, 5.0003), 5.002)
    quick = est.stamp_bias(est.TimesyncSample(9.5, 0.0006, 5.0001), 5.002)
    assert quick.bias_s == pytest.approx(-0.0019)
    vc = est.vehicle_clock(5.002, [slow, quick], 0.0003, 10.1)
    assert vc.source == "timesync"
    assert vc.offset_s == pytest.approx(5.0001) and vc.one_way_s == pytest.approx(0.0003)
    # the vehicle clock paused 2 s since: the stamps follow it, the bias still applies
    assert est.vehicle_clock(3.002, [quick], 0.0003, 12.1).offset_s == pytest.approx(3.0001)
    # too old, or an implausible bias: the stamps plus the one-way delay
    vc = est.vehicle_clock(5.002, [quick], 0.0003, 30.0)
    assert vc.source == "stamps" and vc.offset_s == pytest.approx(5.0023)
    odd = est.stamp_bias(est.TimesyncSample(9.5, 0.0006, 5.5), 5.002)
    assert est.vehicle_clock(5.002, [odd], 0.0, 10.0).source == "stamps"
